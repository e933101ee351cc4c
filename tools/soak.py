"""``soak``: a long simulated collection with every emulator fault on, killed with SIGKILL and resumed.

More in ``docs/modules.md`` (section ``tools.soak``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

import tomli_w

PROG = "soak"
ROOT = Path(__file__).resolve().parents[1]
TRUTH_FILE = "truth.csv"
TRUTH_COLUMNS = ("session", "rp_id", "pose_attempt", "x_m", "y_m", "z_m", "true_x_m", "true_y_m", "true_z_m")
MAX_TARGET_ERROR_M = 0.002

# Every fault every emulator of the sim profile can inject (rates per frame / byte / reply).
ALL_FAULTS: dict[str, dict] = {
    "can": {"frame_loss": 0.05, "delay_s": 0.0005, "delay_jitter_s": 0.0005, "bus_off_mean_interval_s": 150.0,
            "bus_off_duration_s": 0.3, "silent_mean_interval_s": 120.0, "silent_duration_s": 0.2},
    "katana": {"corrupt_byte_rate": 0.01, "drop_reply_rate": 0.01, "late_reply_rate": 0.002, "late_reply_s": 0.35,
               "crash_at_s": [60.0, 240.0, 600.0, 1200.0]},
    "cameras": {"drop_rate": 0.05, "stale_rate": 0.02, "skew_rate": 0.02, "skew_s": 0.012, "error_rate": 0.01},
}
DRIVER_FAULT_KEYS = ("malformed", "error_frames", "bus_off", "send_errors", "receive_errors", "poll_timeouts",
                     "done_poll_timeouts", "stale_reads", "stale_refusals", "timeouts", "crc_errors",
                     "protocol_errors", "failures", "late_bytes_dropped", "sequence_gaps", "stale_frames",
                     "error_frames", "too_skewed_left", "too_skewed_right", "stale_left", "stale_right",
                     "error_left", "error_right", "corrupt", "hardware_alerts")
RETRY_KEYS = ("poll_retries", "resent_commands", "retries")


class UsageError(ValueError):
    pass


# ---------------------------------------------------------------------------------------------
# the soak profile


def soak_profile_text(seed: int, faults: dict | None = None, base: str = "sim") -> str:
    """The built-in profile ``base`` with every emulator fault on and the given seed."""
    from drivers.profile import builtin_profiles

    raw = tomllib.loads(builtin_profiles()[base].read_text())
    raw.setdefault("profile", {})["name"] = "soak"
    raw["profile"]["description"] = f"{base} with every emulator fault switched on"
    sim = raw["sim"]
    sim["seed"] = int(seed)
    sim["faults"] = json.loads(json.dumps(faults if faults is not None else ALL_FAULTS))
    return "# written by the soak program: the built-in profile with every fault on\n" + tomli_w.dumps(raw)


# ---------------------------------------------------------------------------------------------
# the worker: collect-rp itself, plus what the simulation knows, written for scoring


def _atomic_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True, default=str))
    os.replace(tmp, path)


def _as_dict(stats) -> dict:
    if dataclasses.is_dataclass(stats):
        return dataclasses.asdict(stats)
    return {k: v for k, v in dict(stats).items() if isinstance(v, (int, float))}


def worker(status_path: Path, collect_argv: list[str]) -> int:
    """Run ``collect-rp`` with ``collect_argv`` in this process, recording the simulation's truth."""
    from tools import collect_rp
    from tools.scoring import true_contacts

    status_path.parent.mkdir(parents=True, exist_ok=True)
    truth_path = status_path.parent / TRUTH_FILE
    state: dict = {"wc": None, "last": 0.0, "scored": 0, "t0": time.perf_counter()}
    new_file = not truth_path.exists()
    truth_fh = truth_path.open("a", newline="")
    if new_file:
        truth_fh.write(",".join(TRUTH_COLUMNS) + "\n")
        truth_fh.flush()

    def dump(final: bool = False, rc: int | None = None) -> None:
        wc = state["wc"]
        if wc is None or wc.host is None:
            return
        drivers: dict[str, dict] = {}
        for part, bus in wc.humanoid.buses.items():
            drivers[f"joints.{part}"] = _as_dict(bus.stats)
        if wc.placer is not None:
            drivers["placer"] = _as_dict(wc.placer.stats)
        for name, cam in wc.cameras.items():
            drivers[f"cameras.{name}"] = _as_dict(cam.stats)
        if wc.stereo is not None:
            drivers["stereo"] = _as_dict(wc.stereo.stats)
        _atomic_json(status_path, {
            "final": final, "rc": rc, "clock_s": float(wc.clock.now()), "wall_s": time.perf_counter() - state["t0"],
            "scored": state["scored"], "faults_injected": wc.host.fault_counts(), "drivers": drivers,
            "true_contacts": true_contacts(wc.host),
        })

    original_open = collect_rp.open_devices

    def open_devices(profile, sim):
        wc = original_open(profile, sim)
        state["wc"] = wc
        dump()
        return wc

    class SoakScore(collect_rp.TruthScore):
        def __call__(self, sample) -> None:
            super().__call__(sample)
            # what the label must be: the placer's exact position through the same registration and
            # nominal model (the label's error against the world's truth is bench collect's figure)
            truth = self.exact_label()
            row = sample.row
            values = [row["session"], row["rp_id"], row["pose_attempt"], *sample.target_root_m.tolist(),
                      *(float(v) for v in truth)]
            truth_fh.write(",".join(str(v) for v in values) + "\n")
            truth_fh.flush()
            os.fsync(truth_fh.fileno())
            state["scored"] += 1
            dump()

    class Bar(collect_rp._Bar):
        def __call__(self, rep) -> None:
            super().__call__(rep)
            now = time.perf_counter()
            if now - state["last"] >= 1.0:
                state["last"] = now
                dump()

    collect_rp.open_devices = open_devices
    collect_rp.TruthScore = SoakScore
    collect_rp._Bar = Bar
    rc = None
    try:
        rc = collect_rp.main(collect_argv)
        return rc
    finally:
        truth_fh.close()
        try:  # the devices are closed by now; their counters still hold the run's totals
            dump(final=True, rc=rc)
        except Exception:  # noqa: BLE001 - the periodic dumps stand for the end then
            pass


# ---------------------------------------------------------------------------------------------
# the soak loop


@dataclasses.dataclass
class RunRecord:
    index: int
    resumed: bool
    wall_s: float
    ended: str  # "killed", "exit <rc>"
    status: dict


def _stored_rows(data: Path) -> int:
    csv_path = data / "samples.csv"
    if not csv_path.is_file():
        return 0
    with csv_path.open("rb") as fh:
        return max(0, fh.read().count(b"\n") - 1)


def soak(args: argparse.Namespace) -> dict:
    out: Path = args.out
    data = out / "data"
    runs_dir = out / "runs"
    if data.exists() and any(data.iterdir()):
        raise UsageError(f"{data}: already holds a collection; give another --out")
    runs_dir.mkdir(parents=True, exist_ok=True)
    profile_path = out / "soak.toml"
    profile_path.write_text(soak_profile_text(args.seed))
    from drivers.profile import load_profile

    load_profile(profile_path)  # the written profile must be valid before anything starts
    rng = random.Random(args.seed)
    records: list[RunRecord] = []
    t_start = time.monotonic()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "LOGLEVEL": "ERROR"}
    kills = 0
    complete = False
    errors: list[str] = []
    while True:
        k = len(records)
        status_path = runs_dir / f"run-{k}.json"
        common = ["--devices", str(profile_path), "--out", str(data), "--quiet"]
        argv = common + (["--resume"] if k else ["--samples", str(args.samples), "--seed", str(args.seed)])
        log_path = runs_dir / f"run-{k}.log"
        before = _stored_rows(data)
        with log_path.open("w") as log:
            proc = subprocess.Popen([sys.executable, "-m", "tools.soak", "--worker", str(status_path), "--", *argv],
                                    cwd=out, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            t0 = time.monotonic()
            kill_after = args.kill_every_s * (1.0 + args.jitter * (2 * rng.random() - 1)) if args.kill_every_s else None
            kill_at_rows = before + args.kill_after_samples if args.kill_after_samples else None
            ended = None
            while ended is None:
                try:
                    rc = proc.wait(timeout=0.2)
                    ended = f"exit {rc}"
                    break
                except subprocess.TimeoutExpired:
                    pass
                over_wall = args.max_wall_s and time.monotonic() - t_start > args.max_wall_s
                due = (kill_after is not None and time.monotonic() - t0 >= kill_after) or (
                    kill_at_rows is not None and _stored_rows(data) >= kill_at_rows)
                if due or over_wall:
                    os.killpg(proc.pid, signal.SIGKILL)  # the worker's own session: it and its renderer
                    proc.wait()
                    kills += 1
                    ended = "killed" if not over_wall else "killed (wall budget)"
        status = json.loads(status_path.read_text()) if status_path.is_file() else {}
        records.append(RunRecord(k, k > 0, time.monotonic() - t0, ended, status))
        if not args.quiet:
            print(f"run {k}: {ended} after {records[-1].wall_s:.0f} s, {_stored_rows(data)} samples stored, "
                  f"clock {status.get('clock_s', 0.0):.0f} s", flush=True)
        if ended == "exit 0":
            complete = True
            break
        if ended.startswith("exit ") and ended != "exit 1":
            # the collection itself failed: a lab would look at the message and resume; so does the soak,
            # a few times, and reports every such exit as a problem
            last = [ln for ln in log_path.read_text(errors="replace").splitlines() if ln.startswith("collect-rp")]
            errors.append(f"run {k} {ended}: {(last[-1] if last else '(no message)')[:300]}")
            if len(errors) > args.max_errors:
                break
        if ended.startswith("killed (wall") or (args.max_runs and len(records) >= args.max_runs):
            break
    return summarise(out, records, kills, complete, time.monotonic() - t_start, args, errors)


# ---------------------------------------------------------------------------------------------
# scoring


def _read_truth(path: Path) -> dict[tuple[int, int, int], tuple[float, float, float]]:
    out = {}
    if not path.is_file():
        return out
    with path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            try:
                key = (int(float(row["session"])), int(float(row["rp_id"])), int(float(row["pose_attempt"])))
                out[key] = (float(row["true_x_m"]), float(row["true_y_m"]), float(row["true_z_m"]))
            except (KeyError, TypeError, ValueError):
                continue  # the line in flight when the worker was killed
    return out


def _sum_nested(dicts: list[dict]) -> dict:
    total: dict = {}
    for d in dicts:
        for group, kinds in d.items():
            if isinstance(kinds, dict):
                g = total.setdefault(group, Counter())
                for k, v in kinds.items():
                    if isinstance(v, (int, float)) and not isinstance(v, bool):
                        g[k] += v
    return {g: dict(c) for g, c in total.items()}


def summarise(out: Path, records: list[RunRecord], kills: int, complete: bool, wall_s: float,
              args: argparse.Namespace, errors: list[str] | None = None) -> dict:
    import numpy as np

    from calibrationless.dataset import DatasetError, load_folder

    data = out / "data"
    problems: list[str] = list(errors or [])
    try:
        ds = load_folder(data)
        n = len(ds)
        keys = [(int(s), int(r), int(a)) for s, r, a in zip(ds.diagnostics["session"], ds.rp_id,
                                                             ds.diagnostics["pose_attempt"], strict=True)]
        if len(set(keys)) != len(keys):
            problems.append("duplicate samples (same session, reference point and attempt)")
    except DatasetError as exc:
        problems.append(f"dataset not valid: {exc}")
        ds, n, keys = None, 0, []
    meta = json.loads((data / "meta.json").read_text()) if (data / "meta.json").is_file() else {}
    truth = _read_truth(out / "runs" / TRUTH_FILE)
    errors_mm = []
    unscored = 0
    if ds is not None:
        for i, key in enumerate(keys):
            t = truth.get(key)
            if t is None:
                unscored += 1
                continue
            errors_mm.append(1e3 * float(np.linalg.norm(ds.targets_m[i] - np.asarray(t))))
    errors = np.asarray(errors_mm)
    statuses = [r.status for r in records if r.status]
    injected = _sum_nested([s.get("faults_injected", {}) for s in statuses])
    drivers = _sum_nested([s.get("drivers", {}) for s in statuses])
    detected = {g: {k: v for k, v in kinds.items() if k in DRIVER_FAULT_KEYS and v} for g, kinds in drivers.items()}
    retries = {g: {k: v for k, v in kinds.items() if k in RETRY_KEYS and v} for g, kinds in drivers.items()}
    sim_s = sum(float(s.get("clock_s", 0.0)) for s in statuses)
    contacts = sum(int(s.get("true_contacts", 0)) for s in statuses)
    counts = meta.get("counts", {})
    result = {
        "samples_stored": n,
        "samples_target": args.samples,
        "complete": complete,
        "simulated_minutes": sim_s / 60.0,
        "wall_minutes": wall_s / 60.0,
        "runs": len(records),
        "kills": kills,
        "resumes": int(counts.get("resumes", max(0, len(records) - 1))),
        "faults_injected": {g: {k: v for k, v in kinds.items() if v} for g, kinds in injected.items()},
        "faults_detected_by_drivers": {g: d for g, d in detected.items() if d},
        "retries": {g: d for g, d in retries.items() if d},
        "device_faults_recovered": {"device_faults": counts.get("device_faults", 0),
                                    "recoveries": counts.get("recoveries", 0)},
        "rejected_by_reason": meta.get("rejections", {}),
        "targets_over_2mm": int(np.sum(errors > 1e3 * MAX_TARGET_ERROR_M)) if errors.size else 0,
        "max_target_error_mm": float(errors.max()) if errors.size else None,
        "unscored_samples": unscored,
        "true_contacts": contacts,
        "problems": problems,
        "run_log": [{"run": r.index, "ended": r.ended, "wall_s": round(r.wall_s, 1),
                     "clock_s": round(float(r.status.get("clock_s", 0.0)), 1)} for r in records],
    }
    result["ok"] = (not problems and complete and result["targets_over_2mm"] == 0 and contacts == 0)
    _atomic_json(out / "soak.json", result)
    return result


def print_report(r: dict) -> None:
    def flat(d: dict) -> str:
        parts = []
        for g, kinds in sorted(d.items()):
            if isinstance(kinds, dict):
                parts.append(f"{g}: " + ", ".join(f"{k} {v:g}" for k, v in sorted(kinds.items())))
            else:
                parts.append(f"{g} {kinds}")
        return "\n".ljust(40).join(parts) if parts else "none"

    worst = "-" if r["max_target_error_mm"] is None else f"{r['max_target_error_mm']:.3f}"
    rows = [
        ("samples stored", f"{r['samples_stored']} of {r['samples_target']}"
                           f"{'' if r['complete'] else ' (not complete)'}"),
        ("simulated time", f"{r['simulated_minutes']:.1f} min (wall {r['wall_minutes']:.1f} min)"),
        ("runs / kill -9 / resumes", f"{r['runs']} / {r['kills']} / {r['resumes']}"),
        ("faults injected", flat(r["faults_injected"])),
        ("faults detected by drivers", flat(r["faults_detected_by_drivers"])),
        ("retries", flat(r["retries"])),
        ("device faults / recoveries", f"{r['device_faults_recovered']['device_faults']} / "
                                       f"{r['device_faults_recovered']['recoveries']}"),
        ("rejected by reason", ", ".join(f"{k} {v}" for k, v in sorted(r["rejected_by_reason"].items())) or "none"),
        ("targets > 2 mm from truth", f"{r['targets_over_2mm']}   (must be 0; max error {worst} mm, "
                                      f"{r['unscored_samples']} unscored)"),
        ("true contacts between robots", f"{r['true_contacts']}   (must be 0)"),
    ]
    if r["problems"]:
        rows.append(("problems", "; ".join(r["problems"])))
    for k, v in rows:
        print(f"{k:38s} {v}")
    print(f"{'result':38s} {'OK' if r['ok'] else 'NOT OK'}")


# ---------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=2000, help="samples to collect (default 2000)")
    p.add_argument("--out", type=Path, required=True, help="folder for the soak (profile, dataset, run records)")
    p.add_argument("--seed", type=int, default=0, help="robot instance, plan and fault seed (default 0)")
    p.add_argument("--kill-every-s", type=float, default=180.0,
                   help="SIGKILL the collection after this many wall seconds, then resume (default 180; 0 = never)")
    p.add_argument("--jitter", type=float, default=0.3, help="random spread of the kill interval (default 0.3)")
    p.add_argument("--kill-after-samples", type=int, default=0,
                   help="instead (or as well): SIGKILL a run once it stored this many new samples")
    p.add_argument("--max-wall-s", type=float, default=0.0, help="stop the soak after this long (default: no limit)")
    p.add_argument("--max-runs", type=int, default=0, help="stop after this many runs (default: no limit)")
    p.add_argument("--max-errors", type=int, default=3,
                   help="resume after a failed (not killed) collection at most this many times (default 3)")
    p.add_argument("--quiet", action="store_true", help="no line per run")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--worker"]:
        if len(argv) < 3 or argv[2] != "--":
            print(f"{PROG}: --worker STATUS_JSON -- COLLECT_RP_ARGS...", file=sys.stderr)
            return 2
        return worker(Path(argv[1]), argv[3:])
    from tools.logsetup import init_logging

    init_logging()
    args = build_parser().parse_args(argv)
    try:
        if args.samples < 1:
            raise UsageError(f"--samples must be >= 1 (got {args.samples})")
        for name in ("kill_every_s", "jitter", "max_wall_s"):
            v = getattr(args, name)
            if not math.isfinite(v) or v < 0:
                raise UsageError(f"--{name.replace('_', '-')} must be a number >= 0 (got {v})")
        if args.jitter >= 1:
            raise UsageError(f"--jitter must be < 1 (got {args.jitter})")
        if args.kill_after_samples < 0 or args.max_runs < 0 or args.max_errors < 0:
            raise UsageError("--kill-after-samples, --max-runs and --max-errors must be >= 0")
        result = soak(args)
    except (UsageError, OSError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    print_report(result)
    print(json.dumps({"written": str(args.out / "soak.json")}))
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
