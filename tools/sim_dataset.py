"""``sim-dataset``: render a dataset folder on a simulated robot with the direct sampler.

Example: ``sim-dataset --samples 1000 --rps 100 --seed 1 --instance-seed 7 --out data/sim1``.
The robot instance is drawn from ``--instance-seed`` (default 0) or loaded from ``--instance FILE``;
the same seed, instance and renderer give the same samples. The labels come from the placer's
encoders through its nominal kinematics, put in the root frame by the profile's measured base, or by
``--registration FILE`` (a JSON object with ``method`` and ``root_T_placer_base``, e.g. the
``registration`` of another dataset's ``meta.json``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

from calibrationless.dataset import DatasetError
from controller.registration import Registration, RegistrationError
from sim_devices.instance import InstanceFileError, RobotInstance
from sim_devices.world import WorldError
from tools.logsetup import init_logging
from tools.sampling import PoseSpec, SamplerConfig, SamplerError, run_sampler

PROG = "sim-dataset"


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


def main(argv: list[str] | None = None) -> int:
    init_logging()
    args = build_parser().parse_args(argv)
    try:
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
