"""``bench data`` section ``ray``: one many-robot ``sim-dataset`` job rendered serially and on 2 Ray workers.

Prints and returns ``speedup_2_workers`` (serial wall time over 2-worker wall time, Ray's start and shutdown
included), ``identical`` (the merged datasets' bytes equal) and ``shards_rerun`` of a run whose shard worker is killed.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import time
from pathlib import Path

from tools.sampling import TRUTH_FILE, SamplerConfig
from tools.sharding import SerialExecutor, make_executor, parse_seed_spec, ray_installed, run_sharded

log = logging.getLogger(__name__)

GOAL_SPEEDUP = 1.8
FILES = ("samples.csv", TRUTH_FILE, "meta.json")
# (instances, samples per instance): sized so that Ray's start (several seconds) is small beside the job
FULL_JOB = (16, 150)
QUICK_JOB = (8, 120)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ray-instances", type=int, default=None,
                        help=f"robot instances, one shard each (default {FULL_JOB[0]}; quick {QUICK_JOB[0]})")
    parser.add_argument("--ray-samples", type=int, default=None,
                        help=f"samples per instance (default {FULL_JOB[1]}; quick {QUICK_JOB[1]})")
    parser.add_argument("--ray-workers", type=int, default=2, help="Ray workers of the timed run (default 2)")
    parser.add_argument("--ray-seed", type=int, default=0, help="seed of the job (default 0)")


def _files(folder: Path) -> dict[str, bytes]:
    names = [*FILES, *sorted(p.relative_to(folder).as_posix() for p in (folder / "instances").glob("*.json"))]
    return {name: (folder / name).read_bytes() for name in names}


def _timed_run(config: SamplerConfig, seeds: tuple[int, ...], out: Path, workers: int, kill: tuple[int, ...] = ()):
    """Wall time of one job, from creating its executor (``ray.init``) to closing it (``ray.shutdown``)."""
    t0 = time.perf_counter()
    executor = SerialExecutor() if workers == 1 else make_executor(workers)
    try:
        report = run_sharded(config, seeds, out, executor, kill_first_attempt=kill, progress=False)
    finally:
        executor.close()
    return time.perf_counter() - t0, report


def run(args: argparse.Namespace) -> dict:
    quick = bool(getattr(args, "quick", False))
    n_inst = args.ray_instances or (QUICK_JOB if quick else FULL_JOB)[0]
    samples = args.ray_samples or (QUICK_JOB if quick else FULL_JOB)[1]
    workers = int(args.ray_workers)
    rps = max(1, samples // 10)
    seeds = parse_seed_spec(f"0-{n_inst - 1}")
    config = SamplerConfig(samples=samples, rps=rps, seed=int(args.ray_seed))
    result: dict = {"quick": quick, "instances": n_inst, "samples_per_instance": samples, "rps_per_instance": rps,
                    "shards": n_inst, "workers": workers, "cpu_count": os.cpu_count(),
                    "load_average_before": list(os.getloadavg()),
                    "timed": "wall time from the executor's creation (ray.init) to its close (ray.shutdown), "
                             "the merge included; the serial run in this process"}
    if not ray_installed():
        result["skipped"] = "Ray is not installed (the 'ray' extra)"
        print(f"bench data ray: skipped: {result['skipped']}")
        return result
    work = Path(args.out) / "data_ray"
    shutil.rmtree(work, ignore_errors=True)
    try:
        log.info("ray: %d instances x %d samples, serially", n_inst, samples)
        serial_s, serial = _timed_run(config, seeds, work / "serial", 1)
        log.info("ray: the same on %d Ray workers", workers)
        ray_s, parallel = _timed_run(config, seeds, work / f"workers{workers}", workers)
        reference = _files(work / "serial")
        identical = reference == _files(work / f"workers{workers}")
        # the kill test: the first two instances (the same shards as the job's first two), shard 1's first
        # attempt ends its worker half way; its rows must equal the serial job's first rows, byte for byte
        kill_s, killed = _timed_run(config, seeds[:2], work / "killed", 2, kill=(1,))
        got = _files(work / "killed")
        n_rows = killed.samples
        head = b"".join(reference["samples.csv"].splitlines(keepends=True)[:n_rows + 1])
        truth_head = b"".join(reference[TRUTH_FILE].splitlines(keepends=True)[:n_rows + 1])
        kill_identical = got["samples.csv"] == head and got[TRUTH_FILE] == truth_head
    finally:
        shutil.rmtree(work, ignore_errors=True)
    result.update(
        serial_s=serial_s,
        workers_s=ray_s,
        speedup_2_workers=serial_s / ray_s,
        identical=bool(identical),
        samples=serial.samples,
        render_ms_mean_serial=serial.render_ms_mean,
        render_ms_mean_workers=parallel.render_ms_mean,
        kill_test={"shards": killed.shards, "killed": [1], "shards_rerun": killed.shards_rerun, "seconds": kill_s,
                   "identical_to_serial_rows": bool(kill_identical)},
        shards_rerun=killed.shards_rerun,
        load_average_after=list(os.getloadavg()),
    )
    load = ", ".join(f"{v:.2f}" for v in result["load_average_before"])
    print(f"ray: {n_inst} instances x {samples} samples ({serial.samples} samples, {n_inst} shards), "
          f"{os.cpu_count()} CPUs, load average before {load}")
    print(f"  serial            {serial_s:8.1f} s  ({serial.render_ms_mean:.0f} ms per stereo pair)")
    print(f"  {workers} Ray workers     {ray_s:8.1f} s  ({parallel.render_ms_mean:.0f} ms per stereo pair; "
          "ray.init to ray.shutdown)")
    print(f"  speedup_2_workers {serial_s / ray_s:8.2f}    (goal >= {GOAL_SPEEDUP})")
    print(f"  identical         {identical}")
    print(f"  shards_rerun      {killed.shards_rerun}  (kill test: shard 1's worker killed half way; rows identical "
          f"to the serial job's: {kill_identical})")
    return result


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    if "skipped" in result:
        return [("data ray", "skipped", "-", result["skipped"])]
    return [
        ("data ray speedup, 2 workers vs serial (incl. Ray start)", result["speedup_2_workers"], 1.0,
         f">= {GOAL_SPEEDUP}"),
        ("data ray merged bytes identical to serial (1 = yes)", int(result["identical"]), 1, "1"),
        ("data ray shards_rerun, 1 worker killed", result["shards_rerun"], 1, "1"),
        ("data ray kill test rows identical (1 = yes)", int(result["kill_test"]["identical_to_serial_rows"]), 1, "1"),
    ]
