"""Render one shard in the process that runs it, and hand its files back whole.

The shard renders into a scratch folder of its own (a dead attempt's folder is removed by the next attempt) and
returns the part's files as bytes, so the caller, not the worker, puts a part in place: on one machine or a cluster.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from sim_devices.instance import RobotInstance
from tools.sampling import INSTANCE_FILE, TRUTH_FILE, run_sampler
from tools.sharding.plan import Shard

log = logging.getLogger(__name__)

PART_FILES: tuple[str, ...] = ("samples.csv", "meta.json", TRUTH_FILE, INSTANCE_FILE)
KILL_EXIT_CODE = 86  # the exit status of a worker killed on purpose (fault injection)


@dataclass(frozen=True)
class ShardPart:
    """A rendered shard: its files (name -> bytes) and how it went."""

    shard: int
    files: dict[str, bytes]
    samples: int
    render_ms_mean: float
    elapsed_s: float
    attempt: int = 1  # which attempt rendered it (1: the first)
    pid: int = 0  # the process that rendered it


def _scratch(job: str, shard: Shard) -> Path:
    base = Path(tempfile.gettempdir())
    stem = f"calibrationless-{job}-{shard.name}-"
    for stale in base.glob(stem + "*"):  # an earlier attempt of this shard that died on this machine
        shutil.rmtree(stale, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=stem, dir=base))


def render_shard(shard: Shard, job: str, attempt: int = 1, kill: bool = False) -> ShardPart:
    """Render ``shard`` on its robot instance (drawn from its seed) and return its files.

    ``job`` names the run (scratch folders of one run only are cleaned); ``kill``: end this process half way
    through the shard (``os._exit``), as a worker that dies would, to test that the shard is rerun whole.
    """
    t0 = time.perf_counter()
    instance = RobotInstance.sample(shard.instance_seed)
    scratch = _scratch(job, shard)
    half = max(1, shard.config.samples // 2)

    def maybe_die(n: int) -> None:
        if kill and n >= half:
            log.warning("%s: fault injection: this worker exits after %d samples", shard.name, n)
            os._exit(KILL_EXIT_CODE)

    try:
        out = scratch / "part"
        report = run_sampler(shard.config, instance, out, progress=False, on_sample=maybe_die)
        files = {name: (out / name).read_bytes() for name in PART_FILES}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return ShardPart(shard=shard.index, files=files, samples=report.samples, render_ms_mean=report.render_ms_mean,
                     elapsed_s=time.perf_counter() - t0, attempt=attempt, pid=os.getpid())
