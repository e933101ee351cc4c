"""``make demo``: the toolkit's main job end to end, ending with where the report is.

    python -m tools.demo --out DIR --data thingtolearn.csv

With ``--data`` (the authors' original CSV, or any dataset folder) it reproduces the paper's
experiment: the paper's recipe on the random split (10 runs) and on the reference-point split, the
best recipe on both splits, the hidden-layer sweep of Fig. 4 and the reachability
classifier; one report with Table III beside the paper, Fig. 4, 5 and 7. Without ``--data`` it
runs the simulated pipeline: ``collect-rp --devices sim`` (training and test collections at
different reference points), ``train-localiser`` with the best recipe, ``evaluate-localiser`` on
the unseen reference points, and ``reach-demo`` with the learned localiser.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from calibrationless.dataset import DatasetError, load_dataset
from calibrationless.modelfile import ModelFileError
from tools.logsetup import init_logging

log = logging.getLogger("demo")

# The paper's protocol: 10 runs of the paper recipe. The best recipe: one run per split (it is an
# ensemble itself; `bench learning` repeats it over 3 seeds), which keeps the demo within minutes.
PAPER_RUNS = 10
BEST_RUNS = 1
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
    from calibrationless.dataset.scaling import choose_scaling
    from calibrationless.evaluate import run_experiment
    from calibrationless.modelfile import save_localiser
    from calibrationless.onnx_export import export_onnx
    from calibrationless.reachability import DistanceLabeller, run_reachability, save_reachability
    from calibrationless.report import original_data_notes, write_metrics, write_report
    from calibrationless.train import BEST, hidden_sweep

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


# The simulated pipeline: a training collection, a test collection at other reference points (another
# placement seed), the best recipe, and a few reach trials, on one robot instance.
SIM_TRAIN_SAMPLES = 1000
SIM_TEST_SAMPLES = 200
SIM_REACH_TRIALS = 5
SIM_INSTANCE_SEED = 0


def _run_step(name: str, main_fn, argv: list[str]) -> None:
    log.info("%s %s", name, " ".join(argv))
    code = main_fn(argv)
    if code:
        raise RuntimeError(f"{name} exited with {code}")


def _collect(out: Path, samples: int, seed: int, quick: bool) -> Path:
    from tools import collect_rp

    argv = ["--devices", "sim", "--samples", str(samples), "--seed", str(seed), "--instance-seed",
            str(SIM_INSTANCE_SEED), "--out", str(out), "--parallel-render", "--quiet"]
    if (out / "samples.csv").is_file():
        argv.append("--resume")  # a rerun continues (or finds complete) what an earlier one stored
    _run_step("collect-rp", collect_rp.main, argv)
    return out


def run_sim_pipeline(out: Path, *, quick: bool = False) -> Path:
    """Collect through the simulated devices, train the best recipe, evaluate it on unseen reference
    points, then reach for the block with it; returns the folder holding the reports."""
    from tools import evaluate_localiser, reach_demo, train_localiser

    out.mkdir(parents=True, exist_ok=True)
    train_n, test_n, trials = (120, 40, 2) if quick else (SIM_TRAIN_SAMPLES, SIM_TEST_SAMPLES, SIM_REACH_TRIALS)
    t0 = time.perf_counter()
    train_data = _collect(out / "collected-train", train_n, 0, quick)
    test_data = _collect(out / "collected-test", test_n, 1, quick)
    print(f"collected {train_n} + {test_n} samples through the drivers ({time.perf_counter() - t0:.0f} s)", flush=True)

    t0 = time.perf_counter()
    _run_step("train-localiser", train_localiser.main,
              [str(train_data), "--recipe", "best", "--split", "rp", "--seed", "0", "--out", str(out / "model"),
               "--scaling", "meta", "--no-progress"] + (["--epochs", "100"] if quick else []))
    print(f"trained the best recipe ({time.perf_counter() - t0:.0f} s)", flush=True)
    model = out / "model" / "model.json"
    _run_step("evaluate-localiser", evaluate_localiser.main, [str(model), str(test_data), "--out", str(out / "eval")])
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    mae = metrics.get("mae_mm", {})
    if mae:
        print(f"unseen reference points: MAE X {mae['x']:.1f}  Y {mae['y']:.1f}  Z {mae['z']:.1f} mm", flush=True)

    t0 = time.perf_counter()
    _run_step("reach-demo", reach_demo.main,
              ["--devices", "sim", "--model", str(model), "--trials", str(trials),
               "--instance-seed", str(SIM_INSTANCE_SEED),
               "--out", str(out / "reach")])
    print(f"reach demo: {trials} trials ({time.perf_counter() - t0:.0f} s)", flush=True)
    return out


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
            report = run_sim_pipeline(args.out, quick=args.quick)
            print(f"reports: {report / 'model' / 'report.md'}, {report / 'eval'}, {report / 'reach' / 'report.md'}")
            return 0
    except (DatasetError, ModelFileError, ValueError, OSError, RuntimeError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 2
    print(f"report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
