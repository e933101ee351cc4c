"""A dataset across many robot instances: plan the shards, run them, keep each part once, merge in shard order.

Each finished shard is put in ``OUT/.shards/shard-NNNNN`` by an atomic rename, so a shard that died leaves nothing,
a rerun command keeps the parts already done, and the merge (the same whichever executor ran the shards) takes
every shard exactly once. The merged folder is one dataset with an ``instance_seed`` and a ``shard`` column.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from calibrationless.dataset.merge import DatasetPart, merge_parts
from calibrationless.files import write_atomic
from sim_devices.instance import RobotInstance
from tools.sampling import INSTANCE_FILE, TRUTH_FILE, SamplerConfig, SamplerError
from tools.sharding.executors import ShardExecutor
from tools.sharding.plan import Shard, plan_shards
from tools.sharding.render import ShardPart

log = logging.getLogger(__name__)

PARTS_DIR = ".shards"
INSTANCES_DIR = "instances"
SHARD_FILE = "shard.json"
INSTANCE_COLUMN = "instance_seed"
SHARD_COLUMN = "shard"
# the same in every part of one dataset (else the parts are not one dataset)
COMMON_META = ("frame", "label_frame", "label_from", "placer_target_columns", "units", "scaling", "renderer",
               "encoder_ticks_per_deg", "truth_file", "software_version")
# per shard, kept in meta.json's "shards" list (no timings: the merged files are the same on every run)
SHARD_META = ("seed", "instance_seed", "samples", "reference_points", "reference_points_root_m", "attempts",
              "rejections", "rejections_by_eye", "rps_replaced", "registration")


@dataclass
class ShardedReport:
    folder: Path
    instances: int
    shards: int
    samples: int
    shards_reused: int  # finished by an earlier run of the same command
    shards_rerun: int  # started again after their worker died
    executor: str
    render_ms_mean: float
    elapsed_s: float


def instance_file(seed: int) -> str:
    return f"{INSTANCES_DIR}/instance-{seed}.json"


def _job_token(out_dir: Path) -> str:
    return hashlib.sha256(str(out_dir.resolve()).encode()).hexdigest()[:12]


def _write_part(parts_dir: Path, shard: Shard, part: ShardPart) -> None:
    """Put a rendered part in place whole: files in a temporary folder, renamed to the shard's name."""
    tmp = parts_dir / f"{shard.name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for name, data in part.files.items():
        write_atomic(tmp / name, data, fsync=True)
    write_atomic(tmp / SHARD_FILE, json.dumps(shard.to_dict(), sort_keys=True), fsync=True)
    os.replace(tmp, parts_dir / shard.name)


def _finished_parts(parts_dir: Path, shards: Sequence[Shard]) -> set[int]:
    """Shards an earlier run of this command finished; a part rendered with other settings is an error."""
    done: set[int] = set()
    for stale in parts_dir.glob("*.tmp"):
        shutil.rmtree(stale, ignore_errors=True)
    for shard in shards:
        spec = parts_dir / shard.name / SHARD_FILE
        if not spec.is_file():
            continue
        try:
            kept = json.loads(spec.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise SamplerError(f"{spec}: unreadable ({exc}); remove {parts_dir} to start again") from None
        if kept != json.loads(json.dumps(shard.to_dict())):
            raise SamplerError(f"{spec}: rendered with other settings than this run; use the same options, or "
                               f"remove {parts_dir} to start again")
        done.add(shard.index)
    return done


def _merged_meta(shards: Sequence[Shard], parts_dir: Path, config: SamplerConfig, instance_seeds: Sequence[int],
                 shards_per_instance: int) -> dict:
    metas = [json.loads((parts_dir / s.name / "meta.json").read_text(encoding="utf-8")) for s in shards]
    first = metas[0]
    for shard, m in zip(shards, metas, strict=True):
        for key in COMMON_META:
            if m.get(key) != first.get(key):
                raise SamplerError(f"{parts_dir / shard.name / 'meta.json'}: '{key}' differs from the first shard's")
    meta = {key: first[key] for key in COMMON_META if key in first}
    regs = [m.get("registration") for m in metas]
    if all(r == regs[0] for r in regs):
        meta["registration"] = regs[0]
    sampler = config.to_dict()
    sampler.pop("seed")
    sampler.pop("reference_points_m")
    meta.update(
        source="sim-dataset (direct sampler, many robot instances)",
        seed=int(config.seed),
        samples_per_instance=int(config.samples),
        rps_per_instance=int(config.rps),
        shards_per_instance=int(shards_per_instance),
        instance_column=INSTANCE_COLUMN,
        instance_seeds=[int(s) for s in instance_seeds],
        robot_instances={"column": INSTANCE_COLUMN, "files": {str(s): instance_file(s) for s in instance_seeds}},
        sampler=sampler,
        samples=sum(int(m.get("samples", 0)) for m in metas),
        reference_points=sum(int(m.get("reference_points", 0)) for m in metas),
        attempts=sum(int(m.get("attempts", 0)) for m in metas),
        rejections={k: sum(int(m.get("rejections", {}).get(k, 0)) for m in metas) for k in first.get("rejections", {})},
        rps_replaced=sum(int(m.get("rps_replaced", 0)) for m in metas),
        shards=[{"shard": s.index, "part": s.part, **{k: m[k] for k in SHARD_META if k in m}}
                for s, m in zip(shards, metas, strict=True)],
    )
    return meta


def run_sharded(
    config: SamplerConfig,
    instance_seeds: Sequence[int],
    out_dir: str | os.PathLike,
    executor: ShardExecutor,
    shards_per_instance: int = 1,
    kill_first_attempt: Collection[int] = (),
    progress: bool = True,
) -> ShardedReport:
    """Render ``config.samples`` samples on every robot instance of ``instance_seeds`` into one dataset folder.

    ``kill_first_attempt``: shard indices whose first attempt ends its worker process half way (fault injection).
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    target = out_dir / "samples.csv"
    if target.exists() and target.stat().st_size > 0:
        raise SamplerError(f"{target}: already holds samples (choose another output folder)")
    shards = plan_shards(config, instance_seeds, shards_per_instance)
    layout = RobotInstance.sample(shards[0].instance_seed).layout
    for shard in shards:
        shard.config.validate(layout)
    bad = sorted(set(kill_first_attempt) - {s.index for s in shards})
    if bad:
        raise SamplerError(f"shards to kill {bad} are not in this run (shards 0..{len(shards) - 1})")
    parts_dir = out_dir / PARTS_DIR
    parts_dir.mkdir(parents=True, exist_ok=True)
    done = _finished_parts(parts_dir, shards)
    if done:
        log.info("%d of %d shards finished by an earlier run: kept", len(done), len(shards))
    todo = [s for s in shards if s.index not in done]
    log.info("%d shards (%d instances x %d) on %s", len(todo), len(instance_seeds), shards_per_instance,
             executor.description)
    by_index = {s.index: s for s in shards}
    render_ms: list[float] = []
    with tqdm(total=len(todo), desc="sim-dataset shards", unit="shard", disable=not progress) as bar:
        for part in executor.run(todo, _job_token(out_dir), kill_first_attempt):
            _write_part(parts_dir, by_index[part.shard], part)
            render_ms.append(part.render_ms_mean)
            bar.update(1)
    attempts = getattr(executor, "attempts", {}) or {}
    rerun = sum(1 for n in attempts.values() if n > 1)
    (out_dir / INSTANCES_DIR).mkdir(exist_ok=True)
    for shard in shards:
        if shard.part == 0:
            shutil.copyfile(parts_dir / shard.name / INSTANCE_FILE, out_dir / instance_file(shard.instance_seed))
    meta = _merged_meta(shards, parts_dir, config, instance_seeds, shards_per_instance)
    parts = [DatasetPart(parts_dir / s.name, {INSTANCE_COLUMN: s.instance_seed, SHARD_COLUMN: s.index})
             for s in shards]
    merge_parts(parts, out_dir, meta, row_files=(TRUTH_FILE,))
    shutil.rmtree(parts_dir, ignore_errors=True)
    return ShardedReport(
        folder=out_dir,
        instances=len(instance_seeds),
        shards=len(shards),
        samples=int(meta["samples"]),
        shards_reused=len(done),
        shards_rerun=rerun,
        executor=executor.description,
        render_ms_mean=sum(render_ms) / len(render_ms) if render_ms else 0.0,
        elapsed_s=time.perf_counter() - t0,
    )
