"""The shards of a many-robot dataset: which robot instance, which sampler seed, how many samples each.

A shard is one (instance seed, part) pair; its sampler seed is derived from (base seed, instance seed, part),
so a shard renders the same samples whichever process runs it, and its place in the merged dataset is its index.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from tools.sampling import SamplerConfig, SamplerError

_RANGE_RE = re.compile(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?")
MAX_INSTANCES = 100_000


@dataclass(frozen=True)
class Shard:
    index: int  # its place in the merged dataset
    instance_seed: int
    part: int  # which of the instance's shards
    seed: int  # the sampler's seed (reference points, poses, noise)
    config: SamplerConfig  # samples, reference points and seed of this shard

    @property
    def name(self) -> str:
        return f"shard-{self.index:05d}"

    def to_dict(self) -> dict:
        return {"shard": self.index, "instance_seed": self.instance_seed, "part": self.part, "seed": self.seed,
                "sampler": self.config.to_dict()}


def parse_seed_spec(text: str) -> tuple[int, ...]:
    """Instance seeds from ``0-99`` or ``1,5,7-9`` (inclusive ranges, no repeats); SamplerError on bad text."""
    seeds: list[int] = []
    for item in text.split(","):
        m = _RANGE_RE.fullmatch(item)
        if not m:
            raise SamplerError(f"instance seeds: {item.strip()!r} is not a seed or a range like 0-99")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise SamplerError(f"instance seeds: range {lo}-{hi} is empty")
        if len(seeds) + hi - lo + 1 > MAX_INSTANCES:
            raise SamplerError(f"instance seeds: more than {MAX_INSTANCES} instances")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        dup = sorted({s for s in seeds if seeds.count(s) > 1})[:5]
        raise SamplerError(f"instance seeds: {dup} given more than once")
    return tuple(seeds)


def draw_instance_seeds(n: int, seed: int) -> tuple[int, ...]:
    """``n`` distinct instance seeds drawn from ``seed`` (each names one robot of the perturbation distribution)."""
    if not 1 <= n <= MAX_INSTANCES:
        raise SamplerError(f"instances must be in 1..{MAX_INSTANCES} (got {n})")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1257A9]))
    out: list[int] = []
    seen: set[int] = set()
    while len(out) < n:
        for s in rng.integers(0, 2**31 - 1, size=n).tolist():
            if s not in seen and len(out) < n:
                seen.add(s)
                out.append(int(s))
    return tuple(out)


def shard_seed(seed: int, instance_seed: int, part: int) -> int:
    """The sampler seed of one shard: every shard draws its own reference points, poses and noise."""
    return int(np.random.SeedSequence([int(seed), int(instance_seed), int(part)]).generate_state(1)[0])


def _split(total: int, parts: int) -> list[int]:
    return [total // parts + (1 if i < total % parts else 0) for i in range(parts)]


def plan_shards(config: SamplerConfig, instance_seeds: Sequence[int], shards_per_instance: int = 1) -> list[Shard]:
    """The shards of a dataset of ``config.samples`` samples and ``config.rps`` reference points per instance,
    each instance split in ``shards_per_instance`` shards (samples and reference points shared out evenly)."""
    if not instance_seeds:
        raise SamplerError("no instance seeds")
    if any(s < 0 for s in instance_seeds) or config.seed < 0:
        raise SamplerError("seeds must be >= 0")
    if shards_per_instance < 1:
        raise SamplerError(f"shards per instance must be >= 1 (got {shards_per_instance})")
    if config.rps < shards_per_instance:
        raise SamplerError(f"{config.rps} reference points cannot be shared out over {shards_per_instance} shards "
                           "per instance (need at least one each)")
    samples = _split(config.samples, shards_per_instance)
    rps = _split(config.rps, shards_per_instance)
    shards: list[Shard] = []
    for inst in instance_seeds:
        rp_lo = 0
        for part in range(shards_per_instance):
            seed = shard_seed(config.seed, inst, part)
            points = None
            if config.reference_points_m is not None:
                points = config.reference_points_m[rp_lo:rp_lo + rps[part]]
            rp_lo += rps[part]
            cfg = replace(config, samples=samples[part], rps=rps[part], seed=seed, reference_points_m=points)
            shards.append(Shard(len(shards), int(inst), part, seed, cfg))
    return shards
