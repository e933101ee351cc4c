"""``train-localiser``: train a localiser recipe on a dataset, evaluate it, save the model and a report.

    train-localiser DATA --recipe best --split rp --runs 3 --seed 0 --out DIR
    train-localiser --resume MODEL DATA --out DIR      # continue MODEL's training with DATA

DATA is a dataset folder (``samples.csv`` + ``meta.json``) or a CSV in the authors' original layout
(detected, or ``--format``). Writes ``DIR/model.json`` (the model file: the run with the lowest
training error, or ``--keep ensemble`` for all runs as one ensemble), ``DIR/metrics.json``,
``DIR/report.md`` with PNG figures (``--no-report`` to skip), and with ``--onnx`` ``DIR/model.onnx``.
With ``--reach-centre X,Y,Z`` (metres, target frame) it also trains the paper's reachability
classifier ("reachable when closer than 0.60 m") and writes ``DIR/reachability.json``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from calibrationless.dataset import load_dataset
from calibrationless.dataset.identity import robot_identity
from calibrationless.dataset.scaling import choose_scaling, scaling_candidates
from calibrationless.extrapolation import extrapolation_report
from calibrationless.features import PRESETS, ScalingLimits
from calibrationless.modelfile import ModelFileError, check_feature_layout
from tools.command import parse_and_run

log = logging.getLogger("train-localiser")

MODEL_FILE = "model.json"
REACH_FILE = "reachability.json"
ONNX_FILE = "model.onnx"


def report_extrapolation(dataset, scaling: ScalingLimits, *, trained: bool = False,
                         logger: logging.Logger = log) -> dict:
    """Say on the console how many rows lie outside the scaling limits, by how much, and what fits."""
    rep = extrapolation_report(scaling, dataset.features, scaling_candidates(dataset))
    for line in rep.lines("samples", trained=trained):
        logger.warning(line)
    return rep.to_dict()


def recipe_for_features(name: str, features):
    """The recipe ``name``; ``best`` is the best one whose input transform reads ``features`` (a set
    without boxes cannot use the border correction); another recipe that cannot is refused in one line."""
    from calibrationless.train import BEST, resolve_recipe
    from calibrationless.transforms import check_transform, missing_features

    if name == "best":
        for candidate in (BEST, "stereo-ensemble", "mlp-adam"):
            rec = resolve_recipe(candidate)
            lacking = missing_features(rec.input_transform, features)
            if not lacking:
                return rec
            log.warning("recipe best (%s) reads %s, which the feature set '%s' lacks: trying the next",
                        candidate, ", ".join(lacking), features.name)
    rec = resolve_recipe(name)
    check_transform(rec.input_transform, features)
    return rec


def parse_seeds(text: str | None, seed: int) -> list[int]:
    if not text:
        return [seed]
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--seeds must be comma-separated integers, got {text!r}") from None
    if not seeds:
        raise ValueError("--seeds is empty")
    return seeds


def parse_centre(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--reach-centre must be three numbers X,Y,Z in metres, got {text!r}") from None
    if len(vals) != 3:
        raise ValueError(f"--reach-centre must be three numbers X,Y,Z in metres, got {text!r}")
    return vals  # type: ignore[return-value]


def build_parser() -> argparse.ArgumentParser:
    from calibrationless.train import BEST, RECIPES  # numpy only at import

    p = argparse.ArgumentParser(prog="train-localiser", description=__doc__.splitlines()[0])
    p.add_argument("data", type=Path, help="dataset folder or original-layout CSV")
    p.add_argument("--recipe", default="best", help=f"best (= {BEST}), {', '.join(RECIPES)} (default best)")
    p.add_argument("--split", default="random", choices=("random", "rp"), help="random (by sample) or rp (whole RPs)")
    p.add_argument("--runs", type=int, default=1, help="training runs per split seed (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and the training (default 0)")
    p.add_argument("--seeds", default=None, help="several split seeds, comma-separated (overrides --seed)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--format", default="auto", choices=("auto", "folder", "original"), help="DATA layout")
    p.add_argument("--scaling", default=None, help=f"scaling preset ({', '.join(sorted(PRESETS))}) or 'meta'")
    p.add_argument("--epochs", type=int, default=None, help="override the recipe's epochs")
    p.add_argument("--keep", default="best-train", choices=("best-train", "ensemble"), help="which model to save")
    p.add_argument("--report", action=argparse.BooleanOptionalAction, default=True, help="write report.md + PNGs")
    p.add_argument("--onnx", action="store_true", help="also export DIR/model.onnx")
    p.add_argument("--resume", type=Path, default=None, metavar="MODEL",
                   help="continue training this model file (its recipe) on DATA instead of starting afresh")
    p.add_argument("--init", type=Path, default=None, metavar="PRETRAINED",
                   help="adapt this pretrained model (pretrain-localiser) to DATA: the adaptation chosen by "
                        "reference-point-fold CV inside the training split")
    p.add_argument("--resume-lr", type=float, default=1e-3, help="learning rate when resuming (default 1e-3)")
    p.add_argument("--calibration-folds", type=int, default=5,
                   help="calibrate sigma by this many folds of cross-validation over the training reference "
                        "points (0: no calibration; default 5)")
    p.add_argument("--reach-centre", default=None, help="also train the reachability classifier: centre X,Y,Z (m)")
    p.add_argument("--reach-radius", type=float, default=0.60, help="reachability radius (m, default 0.60)")
    p.add_argument("--reach-labels", default="distance", choices=("distance", "column"),
                   help="reachability labels: distance to the centre, or the dataset's 'reachable' column")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help="progress bars")
    return p


def train(args: argparse.Namespace) -> dict:
    from calibrationless.evaluate import run_experiment
    from calibrationless.modelfile import save_localiser
    from calibrationless.report import original_data_notes, write_metrics, write_report
    from calibrationless.train import RECIPES

    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    if args.calibration_folds < 0:
        raise ValueError(f"--calibration-folds must be >= 0, got {args.calibration_folds}")
    if args.epochs is not None and args.epochs < 1:
        raise ValueError(f"--epochs must be >= 1, got {args.epochs}")
    init_model = None
    if args.resume is not None:
        from calibrationless.modelfile import load_localiser

        init_model = load_localiser(args.resume, expected_features=None)
        name = init_model.recipe.get("name") if isinstance(init_model.recipe, dict) else None
        if name not in RECIPES:
            raise ModelFileError(f"{args.resume}: the model records no known recipe ({name!r}); cannot resume it")
        args.recipe = name
        if args.epochs is None:
            args.epochs = max(50, RECIPES[name].epochs // 5)
    seeds = parse_seeds(args.seeds, args.seed)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    ds = load_dataset(args.data, args.format)
    if init_model is not None:
        check_feature_layout(str(args.resume), init_model.scaling.feature_names, ds.feature_names)
    rec = recipe_for_features(args.recipe, ds.feature_set)
    # a resumed model keeps its scaling: its networks read features scaled by those limits
    scaling = init_model.scaling if init_model is not None else choose_scaling(ds, args.scaling)
    extrapolation = report_extrapolation(ds, scaling, trained=init_model is not None)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    label = f"best ({rec.name})" if args.recipe == "best" else rec.name
    log.info("training on %d features (%s): %s", len(ds.feature_names), ds.feature_set.name,
             ", ".join(ds.feature_names))
    t0 = time.perf_counter()
    result, model = run_experiment(
        ds, rec.name, args.split, seeds, args.runs, scaling, epochs=args.epochs, label=label,
        keep=args.keep, progress=progress, calibration_folds=args.calibration_folds,
        init_model=init_model, lr=args.resume_lr if init_model is not None else None,
    )
    if init_model is not None:
        model.meta["resumed_from"] = {"model_file": str(args.resume), "data_fingerprint": init_model.data_fingerprint}
    model.meta = {
        **model.meta, "scaling_name": scaling.name, "frame": ds.meta.get("frame", ""), "robot": robot_identity(ds)
    }
    model_path = save_localiser(out / MODEL_FILE, model)
    metrics = result.metrics()
    metrics.update(
        {
            "data": str(args.data),
            "data_fingerprint": ds.fingerprint(),
            "n_samples": len(ds),
            "n_reference_points": ds.n_reference_points,
            "scaling": scaling.name,
            "extrapolation": extrapolation,
            "model_file": str(model_path),
            "saved_members": len(model.members),
            "wall_seconds": time.perf_counter() - t0,
        }
    )
    if args.onnx:
        from calibrationless.onnx_export import export_onnx

        metrics["onnx_file"] = str(export_onnx(model, out / ONNX_FILE).path)
    reach = None
    if args.reach_centre is not None or args.reach_labels == "column":
        reach = train_reach(args, ds, scaling, seeds[0], progress)
        metrics["reachability"] = reach
    write_metrics(out / "metrics.json", metrics)
    if args.report:
        original = ds.meta.get("format") == "original"
        report = write_report(
            out,
            [result],
            dataset=ds,
            reach=reach,
            title=f"Localiser: {label}, {args.split} split",
            notes=original_data_notes([result]) if original else (),
            compare_paper=original,
        )
        metrics["report"] = str(report)
    return metrics


def train_reach(args: argparse.Namespace, ds, scaling: ScalingLimits, seed: int, progress: bool) -> dict:
    from calibrationless.dataset import make_split
    from calibrationless.reachability import ColumnLabeller, DistanceLabeller, run_reachability, save_reachability

    if args.reach_labels == "column":
        labeller = ColumnLabeller()
    else:
        labeller = DistanceLabeller(centre_m=parse_centre(args.reach_centre), radius_m=args.reach_radius)
    sp = make_split(args.split, len(ds) if args.split == "random" else ds.rp_id, seed)
    model, metrics = run_reachability(
        ds, labeller, scaling, sp, runs=args.runs, seed=seed, epochs=args.epochs or 2000, progress=progress
    )
    metrics["model_file"] = str(save_reachability(args.out / REACH_FILE, model))
    return metrics


def print_summary(m: dict) -> None:
    mae, lo, hi = m["mae_mm"], m["mae_mm_min"], m["mae_mm_max"]
    print(f"{m['label']}, {m['split']} split, {len(m['seeds'])} seed(s) x {m['runs']} run(s), "
          f"{m['n_train']} train / {m['n_test']} test, {m['train_seconds']:.1f} s training")
    for a in ("x", "y", "z"):
        print(f"  MAE {a.upper()}: {mae[a]:7.1f} mm  (min {lo[a]:.1f}, max {hi[a]:.1f})")
    print(f"  Euclidean mean: {m['euclidean_mm']:.1f} mm")
    if "coverage_1sigma" in m:
        c1, c2 = m["coverage_1sigma"], m["coverage_2sigma"]
        one = " ".join(f"{c1[a]:.2f}" for a in "xyz")
        two = " ".join(f"{c2[a]:.2f}" for a in "xyz")
        print(f"  coverage 1σ {one}   2σ {two}")
    if "reachability" in m:
        r = m["reachability"]
        print(f"  reachability: accuracy {r['accuracy']:.3f}, precision {r['precision']:.3f}, recall {r['recall']:.3f}")
    print(f"  model: {m['model_file']}")
    if "report" in m:
        print(f"  report: {m['report']}")


def _run(args: argparse.Namespace) -> tuple:
    """Train (or, with ``--init``, adapt a pretrained model); the summary printer and what it prints."""
    if args.init is not None:
        from tools.pretrain_localiser import adapt_command, print_adapt_summary

        return print_adapt_summary, adapt_command(args)
    return print_summary, train(args)


def main(argv: list[str] | None = None) -> int:
    out = parse_and_run("train-localiser", build_parser(), _run, argv)
    if out is None:
        return 2
    printer, result = out
    printer(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
