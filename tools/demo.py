"""``make demo``: the toolkit's main job end to end, ending with where the report is.

    python -m tools.demo --out DIR --data thingtolearn.csv

With ``--data`` (the authors' original CSV, or any dataset folder) it reproduces the paper's
experiment: the paper's recipe on the random split (10 runs) and on the reference-point split, the
best recipe on both splits (3 training seeds each), the hidden-layer sweep of Fig. 4 and the reachability
classifier; one report with Table III beside the paper, Fig. 4, 5 and 7. Without ``--data`` the
demo runs on a simulated collection, when the toolkit has one.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from calibrationless.dataset import DatasetError, load_dataset
from calibrationless.modelfile import ModelFileError
from tools.logsetup import init_logging

log = logging.getLogger("demo")

# The paper's protocol: 10 runs of the paper recipe. The best recipe: 3 training seeds, trained
# together as one batched model (about the cost of one), on the same split as the paper recipe.
PAPER_RUNS = 10
BEST_RUNS = 3
# Fig. 4: 30 sizes x 10 runs = 300 nets trained online together; 200 epochs keeps the sweep near a
# minute on 2 cores (the paper does not give the sweep's epochs; 2,000 would take several minutes).
SWEEP_EPOCHS = 200
# The original data is in the Katana frame, which does not record where the humanoid stands. The
# demo puts the reachability centre 0.8 m out along the Katana's x axis, across the shared
# workspace; the centre is a parameter (--reach-centre), not a fact of the dataset.
ORIGINAL_REACH_CENTRE_M = (0.8, 0.0, 0.0)


def run_original_experiment(data: Path, out: Path, *, quick: bool = False, reach_centre=None,
                            progress: bool = False) -> Path:
    """Everything the paper reports, on the given dataset; returns the report's path."""
    from calibrationless.dataset import make_split
    from calibrationless.evaluate import original_data_notes, run_experiment, write_metrics, write_report
    from calibrationless.modelfile import save_localiser
    from calibrationless.onnx_export import export_onnx
    from calibrationless.reachability import DistanceLabeller, run_reachability, save_reachability
    from calibrationless.train import BEST, hidden_sweep
    from tools.train_localiser import choose_scaling

    ds = load_dataset(data)
    scaling = choose_scaling(ds, None)
    out.mkdir(parents=True, exist_ok=True)
    runs = 2 if quick else PAPER_RUNS
    best_runs = 1 if quick else BEST_RUNS
    epochs_paper = 50 if quick else None
    epochs_best = 100 if quick else None
    plan = [
        ("paper", "paper", "random", [0], runs, epochs_paper),
        ("paper", "paper", "rp", [0], runs, epochs_paper),
        ("best", f"best ({BEST})", "random", [0], best_runs, epochs_best),
        ("best", f"best ({BEST})", "rp", [0], best_runs, epochs_best),
    ]
    results, summary = [], {}
    t_all = time.perf_counter()
    for recipe, label, split, sds, n_runs, epochs in plan:
        t0 = time.perf_counter()
        log.info("training %s on the %s split (%d seed(s) x %d run(s))", label, split, len(sds), n_runs)
        res, model = run_experiment(ds, recipe, split, sds, n_runs, scaling, epochs=epochs, label=label,
                                    progress=progress)
        results.append(res)
        name = f"{'paper' if recipe == 'paper' else 'best'}_{split}"
        save_localiser(out / f"{name}.model.json", model)
        if recipe == "best" and split == "rp":
            export_onnx(model, out / f"{name}.onnx")
        summary[name] = {**res.metrics(), "wall_seconds": time.perf_counter() - t0}
        m = res.metrics()["mae_mm"]
        print(f"{label:28s} {split:6s}  MAE X {m['x']:6.1f}  Y {m['y']:6.1f}  Z {m['z']:6.1f} mm  "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)

    log.info("hidden-layer sweep (Fig. 4)")
    t0 = time.perf_counter()
    sweep_split = make_split("random", len(ds), 0)
    sweep = hidden_sweep(
        ds.features, ds.targets_m, scaling, sweep_split,
        sizes=range(1, 31, 4) if quick else range(1, 31), runs=2 if quick else 10, axis=0,
        epochs=20 if quick else SWEEP_EPOCHS, seed=0, progress=progress,
    )
    summary["hidden_sweep"] = sweep
    print(f"hidden sweep: {len(sweep['sizes'])} sizes x {sweep['runs']} runs ({time.perf_counter() - t0:.0f} s)",
          flush=True)

    centre = tuple(reach_centre) if reach_centre is not None else (
        ORIGINAL_REACH_CENTRE_M if ds.meta.get("format") == "original" else (0.0, 0.0, 0.0)
    )
    t0 = time.perf_counter()
    reach_model, reach = run_reachability(
        ds, DistanceLabeller(centre_m=centre), scaling, make_split("random", len(ds), 0),
        runs=runs, seed=0, epochs=50 if quick else 2000, progress=progress,
    )
    save_reachability(out / "reachability.json", reach_model)
    summary["reachability"] = reach
    print(f"reachability: accuracy {reach['accuracy']:.3f}, precision {reach['precision']:.3f}, "
          f"recall {reach['recall']:.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)

    summary["wall_seconds"] = time.perf_counter() - t_all
    write_metrics(out / "metrics.json", summary)
    original = ds.meta.get("format") == "original"
    notes = original_data_notes(results) if original else []
    notes.append(f"Reachability centre {centre} m in the target frame"
                 + (" (a demo choice: the original data does not record where the humanoid stands)." if original
                    else "."))
    if quick:
        notes.append("Quick run: fewer runs and epochs than the paper's protocol; the numbers are not comparable.")
    return write_report(
        out, results, dataset=ds, sweep=sweep, reach=reach,
        title="Reproducing Leitner et al. (IJCNN 2013) on the authors' data" if original else "Localiser report",
        notes=notes, compare_paper=original,
    )


def main(argv: list[str] | None = None) -> int:
    init_logging()
    p = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--data", type=Path, default=None, help="the authors' thingtolearn.csv or a dataset folder")
    p.add_argument("--quick", action="store_true", help="a few runs and epochs only (a smoke test)")
    p.add_argument("--reach-centre", default=None, help="reachability centre X,Y,Z in metres (target frame)")
    args = p.parse_args(argv)
    try:
        centre = None
        if args.reach_centre is not None:
            from tools.train_localiser import parse_centre

            centre = parse_centre(args.reach_centre)
        if args.data is not None:
            report = run_original_experiment(args.data, args.out, quick=args.quick, reach_centre=centre,
                                             progress=sys.stderr.isatty())
        else:
            print("demo: needs --data PATH (make demo DATA=path/to/thingtolearn.csv, the authors' iCub + Katana "
                  "dataset) until the simulated collection (collect-rp) is available", file=sys.stderr)
            return 2
    except (DatasetError, ModelFileError, ValueError, OSError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 2
    print(f"report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
