"""``sim-dataset``: render a dataset folder on a simulated robot with the direct sampler.

Example: ``sim-dataset --samples 1000 --rps 100 --seed 1 --instance-seed 7 --out data/sim1``.
The robot instance is drawn from ``--instance-seed`` (default 0) or loaded from ``--instance FILE``;
the same seed, instance and renderer give the same samples. The labels come from the placer's
encoders through its nominal kinematics, put in the root frame by the profile's measured base, or by
``--registration FILE`` (a JSON object with ``method`` and ``root_T_placer_base``, e.g. the
``registration`` of another dataset's ``meta.json``).

Many robots into one dataset: ``--instance-seeds 0-99`` (or ``--instances N``, seeds drawn from ``--seed``) renders
``--samples`` samples on each, in shards (``--shards-per-instance``), serially or on Ray (``--workers N`` for a
local instance, ``--ray-address ADDR`` for a cluster); each sample's robot is in the ``instance_seed`` column.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import sys
from pathlib import Path

from calibrationless.dataset import DatasetError
from controller.registration import Registration, RegistrationError
from sim_devices.instance import InstanceFileError, RobotInstance
from sim_devices.world import WorldError
from tools.logsetup import init_logging
from tools.sampling import PoseSpec, SamplerConfig, SamplerError, run_sampler
from tools.sharding import draw_instance_seeds, make_executor, parse_seed_spec, run_sharded

PROG = "sim-dataset"
KILL_ENV = "SIM_DATASET_KILL_SHARDS"  # fault injection: shard indices whose first attempt kills its worker

log = logging.getLogger(PROG)


class UsageError(ValueError):
    pass


def read_reference_points(path: Path) -> tuple[tuple[float, float, float], ...]:
    """Reference points from a CSV with a header naming ``x_m``, ``y_m``, ``z_m`` (root frame, m)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"{path}: reference-point file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: cannot read reference-point file ({exc})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise UsageError(f"{path}:1: empty file, expected a header with x_m, y_m, z_m")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ("x_m", "y_m", "z_m") if c not in header]
    if missing:
        raise UsageError(f"{path}:1: header lacks columns {missing}")
    idx = [header.index(c) for c in ("x_m", "y_m", "z_m")]
    pts = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not v.strip() for v in row):
            continue
        if len(row) != len(header):
            raise UsageError(f"{path}:{lineno}: {len(row)} fields, header has {len(header)}")
        try:
            p = tuple(float(row[i]) for i in idx)
        except ValueError:
            raise UsageError(f"{path}:{lineno}: x_m, y_m, z_m must be numbers") from None
        if not all(math.isfinite(v) for v in p):
            raise UsageError(f"{path}:{lineno}: coordinates must be finite")
        pts.append(p)
    if not pts:
        raise UsageError(f"{path}: no reference points")
    return tuple(pts)  # type: ignore[return-value]


def read_registration(path: Path) -> dict:
    """A registration record from a JSON file (checked: a known method and a rigid transform)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{path}: registration file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: cannot read registration file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    return Registration.from_meta(data, str(path)).to_meta()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, required=True, help="number of accepted samples")
    ap.add_argument("--rps", type=int, help="number of reference points (default: samples / 10, or the --rp-file)")
    ap.add_argument("--seed", type=int, default=0, help="seed of reference points, poses and noise (default 0)")
    ap.add_argument("--out", type=Path, required=True, help="dataset folder to create")
    inst = ap.add_mutually_exclusive_group()
    inst.add_argument("--instance-seed", type=int, default=None, help="draw the robot instance from this seed")
    inst.add_argument("--instance", type=Path, default=None, help="robot instance JSON file")
    inst.add_argument("--instance-seeds", default=None, metavar="SPEC",
                      help="many robots into one dataset: instance seeds like 0-99 or 1,5,7-9 "
                      "(--samples and --rps are per instance)")
    inst.add_argument("--instances", type=int, default=None, metavar="N",
                      help="many robots into one dataset: N instance seeds drawn from --seed")
    ap.add_argument("--shards-per-instance", type=int, default=1,
                    help="split each instance's samples and reference points into this many shards (default 1)")
    ap.add_argument("--workers", type=int, default=1,
                    help="run the shards on a local Ray instance of this many CPUs (needs the 'ray' extra; "
                    "default 1: serially in this process)")
    ap.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="run the shards on the Ray cluster at ADDR (e.g. auto, or host:6379)")
    ap.add_argument("--shard-retries", type=int, default=3,
                    help="times a shard whose worker died is rerun (default 3)")
    ap.add_argument("--renderer", choices=("tiny", "egl", "auto"), default="tiny", help="default tiny")
    ap.add_argument("--placement", choices=("coverage", "random"), default="coverage")
    ap.add_argument("--rp-file", type=Path, help="CSV of reference points (x_m, y_m, z_m, root frame)")
    ap.add_argument("--workspace", type=float, nargs=6, metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                    help="box for reference points (root frame, m; within the layout's block workspace)")
    d = PoseSpec()
    for name in ("torso_pitch", "torso_roll", "torso_yaw", "neck_roll"):
        default = getattr(d, f"{name}_deg")
        ap.add_argument(f"--{name.replace('_', '-')}", type=float, nargs=2, metavar=("LO", "HI"), default=default,
                        help=f"range of {name} in deg (default {default[0]:g} {default[1]:g})")
    ap.add_argument("--fixation-jitter", type=float, default=d.fixation_jitter_m,
                    help=f"std of the fixation point around the block, m (default {d.fixation_jitter_m})")
    ap.add_argument("--encoder-noise-ticks", type=float, default=1.0)
    ap.add_argument("--image-noise", type=float, default=2.0, help="sensor noise std, grey levels (default 2)")
    ap.add_argument("--registration", type=Path, default=None,
                    help="JSON registration (method, root_T_placer_base) for the root-frame labels "
                    "(default: the profile's measured base)")
    ap.add_argument("--parallel", action="store_true",
                    help="render the right eye in a worker process (faster on 2 cores)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _kill_shards() -> tuple[int, ...]:
    text = os.environ.get(KILL_ENV, "").strip()
    if not text:
        return ()
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{KILL_ENV}={text!r}: expected shard indices like 0,3") from None


def _many_robots(args: argparse.Namespace) -> bool:
    return args.instance_seeds is not None or args.instances is not None


def _run_many(args: argparse.Namespace, config: SamplerConfig) -> int:
    if args.registration is not None:
        raise UsageError("--registration names one robot's registration; with many instances each robot's "
                         "profile registration is used")
    seeds = parse_seed_spec(args.instance_seeds) if args.instance_seeds is not None else \
        draw_instance_seeds(args.instances, args.seed)
    executor = make_executor(args.workers, args.ray_address, args.shard_retries)
    try:
        report = run_sharded(config, seeds, args.out, executor, args.shards_per_instance,
                             kill_first_attempt=_kill_shards(), progress=not args.quiet)
    finally:
        executor.close()
    print(f"{'dataset':24s} {report.folder}")
    print(f"{'samples':24s} {report.samples}")
    print(f"{'robot instances':24s} {report.instances}")
    print(f"{'shards':24s} {report.shards} ({report.shards_reused} kept from an earlier run)")
    print(f"{'shards_rerun':24s} {report.shards_rerun}")
    print(f"{'executor':24s} {report.executor}")
    print(f"{'renderer':24s} {config.renderer}, {report.render_ms_mean:.1f} ms per stereo pair")
    print(f"{'elapsed':24s} {report.elapsed_s:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    init_logging()
    args = build_parser().parse_args(argv)
    try:
        if not _many_robots(args) and (args.workers != 1 or args.ray_address or args.shards_per_instance != 1):
            raise UsageError("--workers, --ray-address and --shards-per-instance need --instance-seeds or "
                             "--instances")
        if args.instance is not None:
            instance = RobotInstance.load(args.instance)
        else:
            instance = RobotInstance.sample(0 if args.instance_seed is None else args.instance_seed)
        rps_points = read_reference_points(args.rp_file) if args.rp_file else None
        rps = args.rps
        if rps is None:
            rps = len(rps_points) if rps_points else max(1, args.samples // 10)
        pose = PoseSpec(
            torso_pitch_deg=tuple(args.torso_pitch),
            torso_roll_deg=tuple(args.torso_roll),
            torso_yaw_deg=tuple(args.torso_yaw),
            neck_roll_deg=tuple(args.neck_roll),
            fixation_jitter_m=args.fixation_jitter,
        )
        config = SamplerConfig(
            samples=args.samples,
            rps=rps,
            seed=args.seed,
            renderer=args.renderer,
            pose=pose,
            workspace_min_m=tuple(args.workspace[:3]) if args.workspace else None,
            workspace_max_m=tuple(args.workspace[3:]) if args.workspace else None,
            reference_points_m=rps_points,
            placement=args.placement,
            encoder_noise_ticks=args.encoder_noise_ticks,
            image_noise_std=args.image_noise,
            parallel=args.parallel,
        )
        if _many_robots(args):
            return _run_many(args, config)
        registration = read_registration(args.registration) if args.registration else None
        report = run_sampler(config, instance, args.out, progress=not args.quiet, registration=registration)
    except (UsageError, SamplerError, InstanceFileError, WorldError, DatasetError, RegistrationError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    rej = ", ".join(f"{k} {v}" for k, v in report.rejections.items())
    print(f"{'dataset':24s} {report.folder}")
    print(f"{'samples':24s} {report.samples}")
    print(f"{'reference points':24s} {report.reference_points} ({report.rps_replaced} replaced)")
    print(f"{'poses tried':24s} {report.attempts}")
    print(f"{'rejected':24s} {rej}")
    print(f"{'renderer':24s} {report.renderer}, {report.render_ms_mean:.1f} ms per stereo pair")
    print(f"{'elapsed':24s} {report.elapsed_s:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
