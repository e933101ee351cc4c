"""``evaluate-localiser``: run a saved localiser on a dataset and report how well it does.

More in ``docs/modules.md`` (section ``tools.evaluate_localiser``).
"""

from __future__ import annotations

import argparse
import csv
import logging
import sys
from pathlib import Path

from calibrationless.dataset import DatasetError, load_dataset, make_split
from calibrationless.modelfile import ModelFileError
from tools.command import parse_and_run
from tools.train_localiser import report_extrapolation

log = logging.getLogger("evaluate-localiser")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="evaluate-localiser", description=__doc__.splitlines()[0])
    p.add_argument("model", type=Path, help="model file written by train-localiser")
    p.add_argument("data", type=Path, help="dataset folder or original-layout CSV")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--format", default="auto", choices=("auto", "folder", "original"), help="DATA layout")
    p.add_argument("--subset", default="all", choices=("all", "test"), help="every sample, or the model's test split")
    p.add_argument("--report", action=argparse.BooleanOptionalAction, default=True, help="write report.md + PNGs")
    return p


def select_subset(ds, loc, subset: str):
    if subset == "all":
        return ds
    split = loc.meta.get("split")
    if not isinstance(split, dict) or "kind" not in split or "seed" not in split:
        raise ModelFileError(f"{loc.source}: the model records no training split; use --subset all")
    recorded = loc.meta.get("dataset_fingerprint")
    if recorded and recorded != ds.fingerprint():
        raise DatasetError(f"{ds.source}: not the dataset this model was trained from (fingerprint differs)")
    sp = make_split(split["kind"], len(ds) if split["kind"] == "random" else ds.rp_id, int(split["seed"]))
    return ds.subset(sp.test)


def write_predictions(path: Path, ds, est) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        head = ["sample_id", "rp_id", "x_m", "y_m", "z_m", "est_x_m", "est_y_m", "est_z_m"]
        if est.std_m is not None:
            head += ["std_x_m", "std_y_m", "std_z_m"]
        if est.sigma_m is not None:
            head += ["sigma_x_m", "sigma_y_m", "sigma_z_m", "radius_m"]
        w.writerow([*head, "extrapolated"])
        for i in range(len(ds)):
            row = [int(ds.sample_id[i]), int(ds.rp_id[i]), *ds.targets_m[i].tolist(), *est.position_m[i].tolist()]
            if est.std_m is not None:
                row += est.std_m[i].tolist()
            if est.sigma_m is not None:
                row += [*est.sigma_m[i].tolist(), float(est.radius_m[i])]
            w.writerow([*row, int(est.extrapolated[i])])
    return path


def evaluate(args: argparse.Namespace) -> dict:
    from calibrationless.evaluate import ExperimentResult, evaluate_model
    from calibrationless.report import write_metrics, write_report
    from calibrationless.runtime import Localiser

    loc = Localiser.load(args.model, feature_names=None)
    data = load_dataset(args.data, args.format)
    loc.check_features(data.feature_names)
    ds = select_subset(data, loc, args.subset)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    extrapolation = report_extrapolation(ds, loc.scaling, trained=True, logger=log)
    ev = evaluate_model(loc, ds.features, ds.targets_m)
    est = ev.pop("_estimate")
    name = loc.recipe.get("name", "model")
    metrics = {
        **ev,
        "model_file": str(args.model),
        "recipe": name,
        "members": loc.n_members,
        "data": str(args.data),
        "subset": args.subset,
        "data_fingerprint": ds.fingerprint(),
        "data_is_training_data": ds.fingerprint() == loc.data_fingerprint,
        "extrapolated_share": ev["n_extrapolated"] / max(1, ev["n"]),
        "extrapolation": extrapolation,
    }
    metrics["predictions_file"] = str(write_predictions(out / "predictions.csv", ds, est))
    write_metrics(out / "metrics.json", metrics)
    if args.report:
        res = ExperimentResult(
            label=name, recipe=name, split=args.subset, seeds=[], runs=1, n_train=0, n_test=len(ds),
            per_run_mae_mm=[ev["mae_mm"]], per_run_euclidean_mm=[ev["euclidean_mm"]], train_seconds=float("nan"),
            truth_m=ds.targets_m, pred_m=est.position_m, std_m=est.sigma_m if est.sigma_m is not None else est.std_m,
        )
        original = ds.meta.get("format") == "original"
        notes = []
        if metrics["data_is_training_data"]:
            notes.append("These are the samples the model was trained on: the errors are training errors.")
        if ev["n_extrapolated"]:
            notes.append(f"{ev['n_extrapolated']} samples have features outside the model's scaling limits "
                         "(flagged in predictions.csv; not clipped).")
        metrics["report"] = str(write_report(
            out, [res], dataset=ds, evaluation=ev, title=f"Evaluation of {args.model.name} ({name})",
            notes=notes, compare_paper=original,
        ))
    return metrics


def main(argv: list[str] | None = None) -> int:
    m = parse_and_run("evaluate-localiser", build_parser(), evaluate, argv)
    if m is None:
        return 2
    mae = m["mae_mm"]
    print(f"{m['recipe']} on {m['n']} samples ({m['subset']}): MAE X {mae['x']:.1f}  Y {mae['y']:.1f}  "
          f"Z {mae['z']:.1f} mm, Euclidean {m['euclidean_mm']:.1f} mm, {m['n_extrapolated']} extrapolated")
    if "coverage_1sigma" in m:
        c1, c2 = m["coverage_1sigma"], m["coverage_2sigma"]
        print(f"  coverage ({m['coverage_of']}) 1σ " + " ".join(f"{c1[a]:.2f}" for a in "xyz")
              + "   2σ " + " ".join(f"{c2[a]:.2f}" for a in "xyz"))
    print(f"  metrics: {Path(m['predictions_file']).with_name('metrics.json')}")
    if "report" in m:
        print(f"  report: {m['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
