"""``identify-robot``: model-based calibration of the humanoid from a dataset of reference points.

    identify-robot DATA --out calibration.json [--free 'offset.*,camera.*,...'] [--holdout-rps 0.2]

DATA is a dataset folder (``collect-rp`` / ``sim-dataset``) or the authors' original CSV (targets in
the placer's frame: the placer-to-humanoid transform is fitted). Prints every parameter with its
standard error, the strongest correlations and the reprojection residual; writes the calibration
file the ``geometric-identified`` localiser loads. ``--holdout-rps`` fits on the other reference
points and reports the held-out reprojection residual and 3-D error as well.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from calibrationless.dataset import DatasetError, load_dataset, make_split
from calibrationless.identify import (
    DEFAULT_FREE,
    CalibrationFileError,
    IdentificationError,
    IdentifiedLocaliser,
    IdentifyConfig,
    calibration_from,
    identify,
)
from calibrationless.identify.fit import joints_from_features, pixels_from_features, residual_stats
from calibrationless.identify.model import RobotModel, parameter_specs
from calibrationless.identify.patterns import format_patterns, residual_patterns
from tools.logsetup import init_logging

PROG = "identify-robot"
log = logging.getLogger(PROG)


def target_frame_of(dataset) -> str:
    """'root' when the dataset's targets are in the humanoid's root frame, else the frame's name."""
    frame = str(dataset.meta.get("frame", "")) if isinstance(dataset.meta, dict) else ""
    return "root" if frame.startswith("root") else (frame or "unknown")


def format_parameters(ident) -> list[str]:
    lines = [f"{'parameter':<28} {'nominal':>10} {'value':>11} {'std error':>10}"]
    for name in ident.free:
        lines.append(f"{name:<28} {ident.nominal[name]:>10.4g} {ident.values[name]:>11.5g} "
                     f"{ident.std_errors[name]:>10.3g}")
    return lines


def held_out_errors(ident, features: np.ndarray, targets: np.ndarray) -> dict:
    """Reprojection residual (px) and 3-D error (mm, in the targets' frame) of the fitted model on other samples."""
    model = RobotModel(parameter_specs(target_known=ident.target_frame == "root"), root_T_target0=ident.root_T_target0)
    x = np.array([ident.values[n] for n in model.names])
    resid = model.project(x, joints_from_features(features), targets) - pixels_from_features(features)
    loc = IdentifiedLocaliser(calibration_from(ident))
    err_mm = np.abs(loc.predict(features) - targets) * 1000.0
    return {"reprojection_px": residual_stats(resid),
            "mae_mm": {a: float(np.nanmean(err_mm[:, i])) for i, a in enumerate("xyz")},
            "median_mm": {a: float(np.nanmedian(err_mm[:, i])) for i, a in enumerate("xyz")}}


def main(argv: list[str] | None = None) -> int:
    init_logging()
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path, help="dataset folder or the authors' original CSV")
    ap.add_argument("--out", type=Path, required=True, help="calibration file to write (JSON)")
    ap.add_argument("--format", choices=("auto", "folder", "original"), default="auto")
    ap.add_argument("--free", type=str, default=",".join(DEFAULT_FREE),
                    help="free parameters: comma-separated glob patterns, '!pattern' removes "
                    f"(default {','.join(DEFAULT_FREE)})")
    ap.add_argument("--loss", choices=("linear", "soft_l1", "huber", "cauchy", "arctan"), default="soft_l1")
    ap.add_argument("--f-scale", type=float, default=3.0, help="robust loss scale in px (default 3)")
    ap.add_argument("--holdout-rps", type=float, default=0.0,
                    help="fraction of reference points held out to report the fit's error on (default 0: fit all)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the held-out split (default 0)")
    ap.add_argument("--json", type=Path, default=None, help="also write the report as JSON here")
    args = ap.parse_args(argv)
    try:
        if not 0.0 <= args.holdout_rps < 1.0:
            raise IdentificationError(f"--holdout-rps must be in [0, 1), got {args.holdout_rps}")
        if not args.f_scale > 0:
            raise IdentificationError(f"--f-scale must be positive, got {args.f_scale}")
        ds = load_dataset(args.data, args.format)
        frame = target_frame_of(ds)
        train_idx = np.arange(len(ds))
        test_idx = np.array([], dtype=int)
        if args.holdout_rps > 0:
            split = make_split("rp", ds.rp_id, args.seed, test_fraction=args.holdout_rps)
            train_idx, test_idx = split.train, split.test
        cfg = IdentifyConfig(free=tuple(p for p in args.free.split(",") if p.strip()), loss=args.loss,
                             f_scale_px=args.f_scale)
        ident = identify(ds.features[train_idx], ds.targets_m[train_idx], frame, cfg)
        report = {
            "data": str(args.data), "target_frame": frame, "n_train": int(train_idx.size), "n_test": int(test_idx.size),
            "success": ident.success, "message": ident.message, "nfev": ident.nfev,
            "parameters": {n: {"value": ident.values[n], "std_error": ident.std_errors[n]} for n in ident.free},
            "correlations": [list(c) for c in ident.strongest_correlations()],
            "reprojection_px": {"train": ident.residual_stats()},
        }
        report["residual_patterns"] = residual_patterns(ds.subset(train_idx), ident)
        if test_idx.size:
            held = held_out_errors(ident, ds.features[test_idx], ds.targets_m[test_idx])
            report["reprojection_px"]["test"] = held["reprojection_px"]
            report["test_mae_mm"] = held["mae_mm"]
            report["test_median_mm"] = held["median_mm"]
        source = {"data": str(args.data), "fingerprint": ds.subset(train_idx).fingerprint(),
                  "n_samples": int(train_idx.size), "free": ident.free}
        calib = calibration_from(ident, source=source)
        calib.save(args.out)
    except (DatasetError, IdentificationError, CalibrationFileError, OSError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    print(f"{PROG}: {len(ident.free)} free parameters from {ident.n_samples} samples "
          f"(targets' frame: {frame}); {ident.message}")
    print("\n".join(format_parameters(ident)))
    if report["correlations"]:
        print("strongest correlations (|r| >= 0.9):")
        for a, b, r in report["correlations"]:
            print(f"  {a} ~ {b}: {r:+.3f}")
    for part, st in report["reprojection_px"].items():
        print(f"reprojection residual ({part}): median {st['median']:.2f} px, mean {st['mean']:.2f} px, "
              f"p95 {st['p95']:.2f} px")
    print("what the model cannot explain (training samples):")
    for line in format_patterns(report["residual_patterns"]):
        print(f"  {line}")
    if "test_mae_mm" in report:
        m, md = report["test_mae_mm"], report["test_median_mm"]
        print(f"held-out 3-D error (mean / median mm): x {m['x']:.1f} / {md['x']:.1f}, y {m['y']:.1f} / {md['y']:.1f}, "
              f"z {m['z']:.1f} / {md['z']:.1f}")
    print(f"wrote {args.out}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
