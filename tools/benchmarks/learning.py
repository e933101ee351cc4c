"""``bench learning``: the paper's experiment on its own data, the best recipe, training and runtime speed.

More in ``docs/modules.md`` (section ``tools.benchmarks.learning``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

NAME = "learning"
HELP = "paper recipe vs best recipe on the original data, training speed, runtime speed"

PAPER_TABLE_III_MM = {"x": 15.9, "y": 43.1, "z": 37.3}
GOALS = {
    "best_random_mm": "<= 15 every axis",
    "best_rp_mm": "<= 25 every axis",
    "paper_protocol_train_s": "<= 60",
    "runtime_us_per_estimate": "<= 20",
    "runtime_batch_100k_ms": "<= 50",
    "runtime_import_ms": "<= 150",
    "coverage_1sigma.rp": "0.683 +- 0.05 every axis",
    "coverage_2sigma.rp": "0.955 +- 0.03 every axis",
}
# the recipes the honest (nested) selection chooses among, inside each split's training reference points
DEFAULT_CANDIDATES = "edge-ensemble,stereo-ensemble"
BEST_NAME = "edge-ensemble"  # calibrationless.train.BEST (not imported here: that module pulls in numpy/scipy)
_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CSV = Path(
    os.environ.get("ICUB_KATANA_CSV", _ROOT.parent / "shared" / "datasets" / "icub-katana-2012" / "thingtolearn.csv")
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", type=Path, default=DEFAULT_CSV, help=f"the authors' CSV (default {DEFAULT_CSV})")
    parser.add_argument("--format", default="auto", choices=("auto", "folder", "original"), help="dataset format")
    parser.add_argument("--scaling", default="authors", help="scaling preset (default authors)")
    parser.add_argument("--seed", type=int, default=0, help="split/seed base (default 0)")
    parser.add_argument("--paper-runs", type=int, default=10, help="runs of the paper recipe (default 10)")
    parser.add_argument("--best-seeds", type=int, default=3, help="seeds of the best recipe per split (default 3)")
    parser.add_argument("--candidates", default=DEFAULT_CANDIDATES,
                        help=f"recipes the nested selection chooses among (default {DEFAULT_CANDIDATES})")
    parser.add_argument("--online-recipe", default=BEST_NAME, help=f"recipe learnt online (default {BEST_NAME})")
    parser.add_argument("--no-online", action="store_true", help="skip the online-learning replay")
    parser.add_argument("--best-epochs", type=int, default=None,
                        help="override the best recipe's training steps (default: the recipe's; --quick: a tenth)")


def _axes(d: dict) -> str:
    return " ".join(f"{a}={d[a]:6.1f}" for a in "xyz")


def _summarise(per_run: list[dict], euclid: list[float]) -> dict:
    return {
        "mae_mm": {a: float(np.mean([r[a] for r in per_run])) for a in "xyz"},
        "mae_mm_min": {a: float(np.min([r[a] for r in per_run])) for a in "xyz"},
        "mae_mm_max": {a: float(np.max([r[a] for r in per_run])) for a in "xyz"},
        "euclidean_mm": float(np.mean(euclid)),
        "runs": len(per_run),
    }


def _evaluate(models, ds, test_idx) -> tuple[list[dict], list[float], list[dict]]:
    from calibrationless.runtime import Localiser
    from calibrationless.train import coverage, mae_mm

    maes, eucl, covs = [], [], []
    for m in models:
        est = Localiser.from_model(m).predict_full(ds.features[test_idx])
        mean = est.position_m
        truth = ds.targets_m[test_idx]
        maes.append(mae_mm(mean, truth))
        eucl.append(float(np.mean(np.linalg.norm(mean - truth, axis=1)) * 1000.0))
        if est.std_m is not None or est.sigma_m is not None:
            c: dict = {}
            if est.std_m is not None:
                raw = coverage(mean, est.std_m, truth)
                c["raw_1sigma"], c["raw_2sigma"] = raw["1sigma"], raw["2sigma"]
                # the factor the raw spread would need for 68.3 % of the errors to fall inside 1 sigma
                ratio = np.abs(mean - truth) / np.maximum(est.std_m, 1e-12)
                c["sigma_scale_68"] = {a: float(np.quantile(ratio[:, i], 0.683)) for i, a in enumerate("xyz")}
            if est.sigma_m is not None:
                cal = coverage(mean, est.sigma_m, truth)
                c["1sigma"], c["2sigma"] = cal["1sigma"], cal["2sigma"]
                inside = np.linalg.norm(mean - truth, axis=1) <= est.radius_m
                c["radius_95"] = {a: float(inside.mean()) for a in "xyz"}
            covs.append(c)
    return maes, eucl, covs


def _mean_coverage(covs: list[dict]) -> dict:
    keys = [k for k in ("1sigma", "2sigma", "raw_1sigma", "raw_2sigma", "sigma_scale_68", "radius_95") if k in covs[0]]
    return {k: {a: float(np.mean([c[k][a] for c in covs])) for a in "xyz"} for k in keys}


def _sklearn_seconds_per_update(X: np.ndarray, y: np.ndarray, epochs: int) -> float:
    """scikit-learn's online SGD MLP (the paper's settings) on one axis: seconds per sample update."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor

    reg = MLPRegressor(
        solver="sgd",
        batch_size=1,
        learning_rate_init=0.35,
        momentum=0.1,
        hidden_layer_sizes=(10,),
        activation="logistic",
        nesterovs_momentum=False,
        learning_rate="constant",
        alpha=0.0,
        max_iter=epochs,
        tol=0.0,
        n_iter_no_change=epochs + 1,
        shuffle=True,
        random_state=0,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        t0 = time.perf_counter()
        reg.fit(X, y)
        dt = time.perf_counter() - t0
    return dt / (epochs * X.shape[0])


def _runtime_speed(model, features: np.ndarray, quick: bool) -> tuple[float, float]:
    """(seconds per single estimate, seconds per 100k batch) through the numpy runtime, best of repeats."""
    from calibrationless.runtime import Localiser

    loc = Localiser.from_model(model)
    one = features[0].copy()
    loc.predict(one[None, :])
    reps = 2000 if quick else 20000
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            loc.predict(one[None, :])
        best = min(best, (time.perf_counter() - t0) / reps)
    rng = np.random.default_rng(0)
    batch = features[rng.integers(0, features.shape[0], 100_000)]
    loc.predict(batch)
    times = []
    for _ in range(3 if quick else 7):
        t0 = time.perf_counter()
        loc.predict(batch)
        times.append(time.perf_counter() - t0)
    return best, float(np.min(times))


def _best_of(fn, reps: int, rounds: int = 5) -> float:
    """Seconds per call of ``fn()``, best of ``rounds`` rounds of ``reps`` calls."""
    fn()
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


def _estimate_with_sigma_speed(model, features: np.ndarray, quick: bool) -> tuple[float, float]:
    """(seconds per single estimate with its calibrated sigma, seconds per 100k batch of both)."""
    from calibrationless.runtime import Localiser

    loc = Localiser.from_model(model)
    one = features[0].copy()
    one_s = _best_of(lambda: loc.estimate_one(one), 2000 if quick else 20000)
    rng = np.random.default_rng(0)
    batch = features[rng.integers(0, features.shape[0], 100_000)]
    batch_s = _best_of(lambda: loc.predict_full(batch), 1, 3 if quick else 7)
    return one_s, batch_s


def _onnx_session_options(ort):
    """One estimate per control tick: one thread, no thread pool to wake or spin, every graph optimisation."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return opts


def _bound_run(sess, one: np.ndarray, outs: list[str]):
    """A run with its input and output buffers bound once, as a C++ consumer binds them
    (``Ort::IoBinding``): returns the call and the output arrays it fills."""
    io = sess.io_binding()
    io.bind_cpu_input("features", one)
    bound = [np.empty((one.shape[0], 3)) for _ in outs]
    for name, buf in zip(outs, bound, strict=True):
        io.bind_output(name, "cpu", element_type=np.float64, shape=buf.shape, buffer_ptr=buf.ctypes.data)
    return (lambda: sess.run_with_iobinding(io)), bound


def _onnx_figures(models: dict, features: np.ndarray, quick: bool) -> dict:
    """onnxruntime on the exported graphs (raw features in): time of one estimate of the best model,
    and the largest difference from the numpy runtime over every model, dataset rows and a 100k batch."""
    import tempfile

    import onnxruntime as ort

    from calibrationless.onnx_export import export_onnx
    from calibrationless.runtime import Localiser

    rng = np.random.default_rng(1)
    batch = features[rng.integers(0, features.shape[0], 100_000)]
    diffs: dict[str, float] = {}
    one_s = plain_s = float("nan")
    with tempfile.TemporaryDirectory() as tmp:
        for name, model in models.items():
            ex = export_onnx(model, Path(tmp) / f"{name}.onnx")
            sess = ort.InferenceSession(str(ex.path), _onnx_session_options(ort), providers=["CPUExecutionProvider"])
            loc = Localiser.from_model(model)
            outs = ["position_m", "sigma_m"] if model.calibration is not None else ["position_m"]
            worst = 0.0
            for x in (features, batch):
                got = sess.run(outs, {"features": x})
                est = loc.predict_full(x)
                want = [est.position_m, est.sigma_m]
                worst = max(worst, *(float(np.abs(g - w).max()) for g, w in zip(got, want, strict=False)))
            if name == "best":
                one = np.ascontiguousarray(features[:1])
                run, bound = _bound_run(sess, one, outs)
                run()  # the bound buffers hold what a plain run returns
                for g, w in zip(bound, sess.run(outs, {"features": one}), strict=True):
                    worst = max(worst, float(np.abs(g - w).max()))
                one_s = _best_of(run, 500 if quick else 5000)
                plain_s = _best_of(lambda s=sess, o=outs, f={"features": one}: s.run(o, f), 500 if quick else 5000)
            diffs[name] = worst
    return {
        "onnx_runtime_us": one_s * 1e6,
        "onnx_runtime_us_plain_run": plain_s * 1e6,
        "onnx_max_abs_diff_m": max(diffs.values()),
        "onnx_max_abs_diff_m_per_model": diffs,
    }


def _online_figures(ds, scaling, seed: int, quick: bool, recipe_name: str, out_dir: Path | None) -> dict:
    """Replay the data reference point by reference point through ``OnlineLearner`` (as
    ``collect-rp --learn`` does live) and compare with a batch model on the same samples; both are
    scored on the rp split's held-out reference points."""
    from calibrationless.dataset import make_split
    from calibrationless.online import OnlineLearner, plot_history, update_times_ms
    from calibrationless.runtime import Localiser
    from calibrationless.train import fit, resolve_recipe

    rec = resolve_recipe(recipe_name)
    split = make_split("rp", ds.rp_id, seed)
    tr, te = split.train, split.test
    heldout = (ds.features[te], ds.targets_m[te])
    rps = np.unique(ds.rp_id[tr])
    order = np.random.default_rng([seed, 0x0A1]).permutation(rps)
    if quick:
        order = order[: max(8, len(order) // 3)]
    steps, rows = 5, 128  # a bounded update: about 30 ms of one core's time
    batch_epochs = max(50, rec.epochs // 10) if quick else rec.epochs
    # the consolidation when the collection ends: a quarter of the batch fit's steps, from the current model
    learner = OnlineLearner(rec.name, scaling, None, heldout=heldout, first_steps=300, steps=steps, seed=seed,
                            batch_rows=rows, final_steps=batch_epochs // 4)
    t_loop = []
    used = []
    try:
        for rp in order:
            idx = tr[ds.rp_id[tr] == rp]
            used.append(idx)
            t0 = time.perf_counter()
            for i in idx:
                learner.add_sample(ds.features[i], ds.targets_m[i], int(rp))
            learner.reference_point_done()
            t_loop.append(time.perf_counter() - t0)  # what the collection's loop spends on learning
            # a robot takes seconds per reference point, longer than an update: the replay waits for it
            learner.wait_idle()
    finally:
        learner.close(final_update=True)
    if learner.errors:
        raise RuntimeError(f"online learning failed: {learner.errors[0]}")
    seen = np.concatenate(used)
    (batch,) = fit(rec, ds.features[seen], ds.targets_m[seen], scaling, seed=seed, epochs=batch_epochs)
    err = np.abs(Localiser.from_model(batch).predict(heldout[0]) - heldout[1]).mean(axis=0) * 1000.0
    batch_mae = {a: float(err[i]) for i, a in enumerate("xyz")}
    final = learner.history[-1].heldout_mae_mm
    out = {
        "recipe": rec.name,
        "protocol": f"rp split seed {seed}: training RPs replayed one by one in random order ({len(order)} RPs, "
        f"{seen.size} samples); first model {learner.first_steps} steps once {learner.min_rps} RPs are in, "
        f"then {steps} steps per RP continued from the current model on at most {rows} samples (the new RP's "
        f"and a uniform draw of the earlier ones); when the collection ends a consolidation of "
        f"{learner.final_steps} steps (the recipe's schedule) on every sample, from the current model; batch: "
        f"{batch_epochs} steps from scratch on the same samples; both scored on the split's held-out RPs",
        "final_mae_mm": max(final.values()),
        "final_mae_mm_axes": final,
        "before_consolidation_mae_mm": max(learner.history[-2].heldout_mae_mm.values())
        if len(learner.history) > 1 else float("nan"),
        "consolidation_steps": learner.final_steps,
        "batch_mae_mm": max(batch_mae.values()),
        "batch_mae_mm_axes": batch_mae,
        "update_ms": update_times_ms(learner.history),
        "caller_ms_per_rp": {"median": float(np.median(t_loop) * 1e3), "max": float(np.max(t_loop) * 1e3)},
        "updates": len(learner.history),
        "curve": [{"n_samples": u.n_samples, "mae_mm": u.heldout_mae_mm, "kind": u.kind} for u in learner.history],
    }
    if out_dir is not None:
        try:
            out["plot"] = str(plot_history(learner.history, Path(out_dir) / "online_mae.png", batch_mae))
        except ModuleNotFoundError:
            pass
    return out


def _runtime_figures(paper_model, best_model, features: np.ndarray, quick: bool) -> dict:
    one_s, batch_s = _runtime_speed(paper_model, features, quick)
    best_one_s, best_batch_s = _runtime_speed(best_model, features, quick)
    sig_one_s, sig_batch_s = _estimate_with_sigma_speed(best_model, features, quick)
    imports = []
    for _ in range(3 if quick else 5):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import calibrationless.runtime"], check=True, cwd=_ROOT)
        imports.append(time.perf_counter() - t0)
    # numpy starts its BLAS thread pool at import (about 50 ms for 2 threads here); the runtime never
    # needs it (it parallelises batches over its own threads), so a control process may switch it off
    env_1 = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    imports_1 = []
    for _ in range(3 if quick else 5):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import calibrationless.runtime"], check=True, cwd=_ROOT, env=env_1)
        imports_1.append(time.perf_counter() - t0)
    # the bare interpreter start, to report what the import itself costs
    bare = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True, cwd=_ROOT)
        bare.append(time.perf_counter() - t0)
    return {
        # the paper's model: one 3-axis estimate = its three 21-10-1 networks
        "runtime_us_per_estimate": one_s * 1e6,
        "runtime_batch_100k_ms": batch_s * 1e3,
        "runtime_model": paper_model.recipe.get("name", "?"),
        # the best recipe's model (an ensemble: larger, and it also gives the spread)
        "runtime_best_us_per_estimate": best_one_s * 1e6,
        "runtime_best_batch_100k_ms_positions": best_batch_s * 1e3,
        "runtime_best_model": best_model.recipe.get("name", "?"),
        # the same model with its calibrated sigma: Localiser.estimate_one and predict_full
        "runtime_best_us": sig_one_s * 1e6,
        "runtime_best_batch_100k_ms": sig_batch_s * 1e3,
        "runtime_import_ms": float(np.min(imports)) * 1e3,
        "runtime_import_ms_minus_interpreter": float(np.min(imports) - np.min(bare)) * 1e3,
        "runtime_import_ms_blas_1_thread": float(np.min(imports_1)) * 1e3,
    }


def run(args: argparse.Namespace) -> dict:
    from calibrationless.dataset import load_dataset, make_split
    from calibrationless.features import preset
    from calibrationless.selection import select_recipe
    from calibrationless.train import BEST, OFFLINE_CHOICES, PAPER, fit, resolve_recipe
    from calibrationless.uncertainty import DEFAULT_FOLDS, TrainingFolds, fit_calibration

    data = Path(args.data)
    if not data.exists():
        print(f"bench learning: no dataset at {data} (pass --data CSV); skipped")
        return {"skipped": f"no dataset at {data}"}
    ds = load_dataset(data, getattr(args, "format", "auto"))
    scaling = preset(getattr(args, "scaling", "authors"))
    quick = bool(args.quick)
    seed = int(getattr(args, "seed", 0))
    paper_runs = 3 if quick else int(args.paper_runs)
    paper_epochs = 100 if quick else PAPER.epochs
    best = resolve_recipe("best")
    best_seeds = 1 if quick else int(args.best_seeds)
    best_epochs = max(50, best.epochs // 10) if quick else None
    if getattr(args, "best_epochs", None):
        best_epochs = int(args.best_epochs)
    cal_folds = DEFAULT_FOLDS
    result: dict = {
        "data": str(data),
        "n_samples": len(ds),
        "n_reference_points": ds.n_reference_points,
        "scaling": scaling.name,
        "quick": quick,
        "best_recipe": BEST,
        "best_recipe_params": best.to_dict(),
        "best_epochs": best_epochs or best.epochs,
        "paper_table_iii_mm": PAPER_TABLE_III_MM,
        "results": {"paper": {}, "best": {}},
        "offline_choices": OFFLINE_CHOICES,
        "uncertainty_protocol": f"sigma = sqrt((scale * ensemble spread)^2 + floor^2) per axis, scale and floor "
        f"fitted on {cal_folds}-fold cross-validation over the training reference points of each split seed "
        "(held-out RPs inside the training set; the test set never seen)",
        "goals": GOALS,
    }

    # --- the paper recipe: one split, `paper_runs` runs trained together ---
    paper_models = {}
    for kind in ("random", "rp"):
        split = make_split(kind, ds.rp_id if kind == "rp" else len(ds), seed)
        t0 = time.perf_counter()
        models = fit(
            PAPER,
            ds.features[split.train],
            ds.targets_m[split.train],
            scaling,
            seed=seed,
            runs=paper_runs,
            epochs=paper_epochs,
        )
        train_s = time.perf_counter() - t0
        paper_models[kind] = models[0]
        maes, eucl, _ = _evaluate(models, ds, split.test)
        entry = {
            **_summarise(maes, eucl),
            "epochs": paper_epochs,
            "n_train": int(split.train.size),
            "n_test": int(split.test.size),
            "train_s": train_s,
        }
        result["results"]["paper"][kind] = entry
        if kind == "random":
            # 3 axes x runs x epochs of online updates on the training samples, wall clock
            result["paper_protocol_train_s"] = train_s
            result["paper_protocol"] = {
                "axes": 3,
                "runs": paper_runs,
                "epochs": paper_epochs,
                "n_train": int(split.train.size),
                "updates_per_net": paper_epochs * int(split.train.size),
            }
        print(f"paper  {kind:6s} {paper_runs:2d} runs  {_axes(entry['mae_mm'])}  ({train_s:.1f} s)", flush=True)

    # --- scikit-learn on the same updates ---
    split = make_split("random", len(ds), seed)
    X = scaling.scale_features(ds.features[split.train])
    y = scaling.scale_targets(ds.targets_m[split.train])[:, 0]
    sk_epochs = 2 if quick else 5
    per_update = _sklearn_seconds_per_update(X, y, sk_epochs)
    proto = result["paper_protocol"]
    sk_total = per_update * proto["updates_per_net"] * proto["axes"] * proto["runs"]
    result["sklearn_protocol_s_estimated"] = sk_total
    result["sklearn_us_per_update"] = per_update * 1e6
    result["sklearn_ratio"] = sk_total / result["paper_protocol_train_s"]

    # --- the best recipe: each seed its own split ---
    best_models = {}
    candidates = [resolve_recipe(c).name for c in (getattr(args, "candidates", None) or DEFAULT_CANDIDATES).split(",")]

    def epochs_of(name: str) -> int | None:
        if getattr(args, "best_epochs", None):
            return int(args.best_epochs)
        return max(50, resolve_recipe(name).epochs // 10) if quick else None

    result["selection_protocol"] = (
        f"nested: per split seed, each candidate ({', '.join(candidates)}) is scored by {cal_folds}-fold "
        "cross-validation over that split's training reference points (worst-axis MAE on the held-out folds); "
        "the winner is trained on the whole training set, its sigma calibrated from the same held-out folds, "
        "and only then scored on the split's test set"
    )
    for kind in ("random", "rp"):
        maes, eucl, covs, times, sel_times, chosen = [], [], [], [], [], []
        for s in range(seed, seed + best_seeds):
            split = make_split(kind, ds.rp_id if kind == "rp" else len(ds), s)
            tr = split.train
            t0 = time.perf_counter()
            folds = TrainingFolds(ds.features[tr], ds.targets_m[tr], ds.rp_id[tr], scaling, s, cal_folds)
            sel = select_recipe(candidates, folds, epochs_for=epochs_of)
            sel_times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            (m,) = fit(sel.recipe, ds.features[tr], ds.targets_m[tr], scaling, seed=s, epochs=epochs_of(sel.recipe))
            times.append(time.perf_counter() - t0)
            # sigma calibrated on the held-out reference-point folds of this split's training samples
            m.calibration = fit_calibration(sel.err_m, sel.spread_m, {**sel.protocol, "data_fingerprint":
                                            m.data_fingerprint, "seed": s})
            chosen.append(sel.to_dict())
            a, e, c = _evaluate([m], ds, split.test)
            maes += a
            eucl += e
            covs += c
            best_models.setdefault(kind, m)
        entry = {
            **_summarise(maes, eucl),
            "seeds": list(range(seed, seed + best_seeds)),
            "train_s_mean": float(np.mean(times)),
            "selection_s_mean": float(np.mean(sel_times)),
            "selection": chosen,
        }
        if covs:
            entry["coverage"] = _mean_coverage(covs)
            for level in ("1sigma", "2sigma"):
                result.setdefault(f"coverage_{level}", {})[kind] = entry["coverage"][level]
        result["results"]["best"][kind] = entry
        picks = ",".join(c["recipe"] for c in chosen)
        line = (f"best   {kind:6s} {best_seeds:2d} seeds {_axes(entry['mae_mm'])}  ({np.mean(times):.1f} s/model, "
                f"selection {np.mean(sel_times):.1f} s; chose {picks})")
        print(line, flush=True)

    # --- the numpy runtime on the best model ---
    try:
        result.update(_runtime_figures(paper_models["random"], best_models["random"], ds.features, quick))
    except ModuleNotFoundError as exc:
        result["runtime_error"] = f"calibrationless.runtime unavailable ({exc})"
    try:
        result.update(_onnx_figures({"paper": paper_models["random"], "best": best_models["random"]},
                                    ds.features, quick))
    except ModuleNotFoundError as exc:
        result["onnx_error"] = f"onnxruntime unavailable ({exc})"

    # --- online learning: the data replayed reference point by reference point ---
    if not getattr(args, "no_online", False):
        out_dir = Path(args.out) if getattr(args, "out", None) else None
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
        result["online"] = _online_figures(ds, scaling, seed, quick, getattr(args, "online_recipe", BEST), out_dir)

    _print_table(result)
    return result


def _print_table(r: dict) -> None:
    paper, best = r["results"]["paper"], r["results"]["best"]
    print()
    print(f"{'MAE per axis (mm)':40s} {'x':>7s} {'y':>7s} {'z':>7s}")
    print(f"{'paper Table III (their split)':40s} " + " ".join(f"{PAPER_TABLE_III_MM[a]:7.1f}" for a in "xyz"))
    for name, res in (("paper recipe", paper), ("best (nested selection)", best)):
        for kind in ("random", "rp"):
            e = res[kind]
            label = f"{name}, {kind} ({e['runs']} {'runs' if name.startswith('paper') else 'seeds'})"
            print(f"{label:40s} " + " ".join(f"{e['mae_mm'][a]:7.1f}" for a in "xyz")
                  + "   [min " + "/".join(f"{e['mae_mm_min'][a]:.1f}" for a in "xyz")
                  + ", max " + "/".join(f"{e['mae_mm_max'][a]:.1f}" for a in "xyz") + "]")
    print()
    print(f"selection: {r['selection_protocol']}")
    off = r.get("offline_choices")
    if off:
        print(f"offline choices ({'; '.join(off['choices'])}) were made on {off['made_on']}")
    print(f"uncertainty: {r['uncertainty_protocol']}")
    for kind in ("random", "rp"):
        cov = best[kind].get("coverage")
        if cov and "raw_1sigma" in cov:
            print(f"best {kind:6s} raw ensemble spread: 1 sigma "
                  + " ".join(f"{cov['raw_1sigma'][a]:.2f}" for a in "xyz")
                  + "   2 sigma " + " ".join(f"{cov['raw_2sigma'][a]:.2f}" for a in "xyz") + "   (spread x "
                  + "/".join(f"{cov['sigma_scale_68'][a]:.1f}" for a in "xyz") + " would cover 68 %)")
    for level, goal in (("1sigma", "0.683 +- 0.05"), ("2sigma", "0.955 +- 0.03")):
        for kind in ("random", "rp"):
            vals = r.get(f"coverage_{level}", {}).get(kind)
            if vals:
                print("   ".join(f"coverage_{level}.{kind}.{a} = {vals[a]:.3f}" for a in "xyz")
                      + (f"   (goal {goal})" if kind == "rp" else ""))
    for kind in ("random", "rp"):
        cov = best[kind].get("coverage", {})
        if "radius_95" in cov:
            print(f"coverage_radius_95.{kind} = {cov['radius_95']['x']:.3f}   (aim 0.95)")
    p = r["paper_protocol"]
    print()
    print(f"paper protocol ({p['axes']} axes x {p['runs']} runs x {p['epochs']} epochs x {p['n_train']} samples): "
          f"{r['paper_protocol_train_s']:.1f} s (goal <= 60 s); scikit-learn estimate "
          f"{r['sklearn_protocol_s_estimated']:.1f} s, ratio {r['sklearn_ratio']:.1f}x")
    if "runtime_us_per_estimate" in r:
        print(f"runtime, {r['runtime_model']} model: {r['runtime_us_per_estimate']:.1f} us/estimate (goal <= 20), "
              f"100k batch {r['runtime_batch_100k_ms']:.1f} ms (goal <= 50)")
        print(f"runtime, {r['runtime_best_model']} model: {r['runtime_best_us_per_estimate']:.1f} us/estimate, "
              f"100k batch {r['runtime_best_batch_100k_ms_positions']:.1f} ms (positions only)")
        print(f"runtime_best_us = {r['runtime_best_us']:.1f}   (best model, one estimate with its calibrated "
              f"sigma, goal <= 20; old path without sigma {r['runtime_best_us_per_estimate']:.1f})")
        print(f"runtime_best_batch_100k_ms = {r['runtime_best_batch_100k_ms']:.1f}   (with sigma and flags, "
              f"goal <= 50; old path, positions only {r['runtime_best_batch_100k_ms_positions']:.1f})")
        print(f"runtime import {r['runtime_import_ms']:.0f} ms (goal <= 150; "
              f"{r['runtime_import_ms_minus_interpreter']:.0f} ms over a bare interpreter); "
              f"{r.get('runtime_import_ms_blas_1_thread', float('nan')):.0f} ms with OPENBLAS_NUM_THREADS=1")
    elif "runtime_error" in r:
        print(r["runtime_error"])
    if "online" in r:
        o = r["online"]
        print()
        print(f"online learning ({o['recipe']}): {o['protocol']}")
        print(f"online.final_mae_mm = {o['final_mae_mm']:.1f}   online.batch_mae_mm = {o['batch_mae_mm']:.1f}   "
              f"(worst axis; goal: online within 10 % of batch; before the consolidation "
              f"{o.get('before_consolidation_mae_mm', float('nan')):.1f})")
        u = o["update_ms"]
        print(f"online.update_ms median = {u['median']:.1f}   p95 = {u['p95']:.1f}   (goal p95 < 50, wall clock; "
              f"the worker's own CPU time median {u.get('cpu_median', float('nan')):.1f} p95 "
              f"{u.get('cpu_p95', float('nan')):.1f}; first model "
              f"{u['first']:.0f} ms, consolidation {u.get('consolidation', float('nan')):.0f} ms; the collection loop "
              f"spends {o['caller_ms_per_rp']['max']:.2f} ms per RP at most)")
    if "onnx_runtime_us" in r:
        print(f"onnx_runtime_us = {r['onnx_runtime_us']:.1f}   (onnxruntime, best model, raw features in, buffers "
              f"bound once; goal <= 50; a plain session.run {r.get('onnx_runtime_us_plain_run', float('nan')):.1f})")
        print(f"onnx_max_abs_diff_m = {r['onnx_max_abs_diff_m']:.3g}   (against the numpy runtime, position and "
              "sigma, paper and best models, dataset rows and a 100k batch; goal <= 1e-9)")
    elif "onnx_error" in r:
        print(r["onnx_error"])


def summary_rows(result: dict) -> list[tuple]:
    if "skipped" in result:
        return [("learning", "skipped", "-", result["skipped"])]
    rows = []
    paper, best = result["results"]["paper"], result["results"]["best"]
    for a in "xyz":
        rows.append(
            (f"paper recipe random MAE {a} (mm)", paper["random"]["mae_mm"][a], PAPER_TABLE_III_MM[a], "Table III")
        )
    for a in "xyz":
        rows.append((f"best random MAE {a} (mm)", best["random"]["mae_mm"][a], paper["random"]["mae_mm"][a], "<= 15"))
    for a in "xyz":
        rows.append((f"best rp MAE {a} (mm)", best["rp"]["mae_mm"][a], paper["rp"]["mae_mm"][a], "<= 25"))
    sk = result["sklearn_protocol_s_estimated"]
    rows.append(("paper protocol train (s) vs sklearn", result["paper_protocol_train_s"], sk, "<= 60"))
    if "runtime_us_per_estimate" in result:
        rows.append(("runtime per estimate, paper model (us)", result["runtime_us_per_estimate"], "-", "<= 20"))
        rows.append(("runtime 100k batch, paper model (ms)", result["runtime_batch_100k_ms"], "-", "<= 50"))
        rows.append(("runtime per estimate, best model (us)", result["runtime_best_us_per_estimate"], "-", "-"))
        rows.append(("runtime 100k batch, best model (ms)", result["runtime_best_batch_100k_ms_positions"], "-", "-"))
        rows.append(("runtime best + sigma per estimate (us)", result["runtime_best_us"],
                     result["runtime_best_us_per_estimate"], "<= 20"))
        rows.append(("runtime best + sigma 100k batch (ms)", result["runtime_best_batch_100k_ms"],
                     result["runtime_best_batch_100k_ms_positions"], "<= 50"))
        rows.append(("runtime import (ms)", result["runtime_import_ms"], "-", "<= 150"))
    if "onnx_runtime_us" in result:
        rows.append(("onnx runtime per estimate (us)", result["onnx_runtime_us"], "-", "<= 50"))
        rows.append(("onnx max abs diff vs numpy (m)", result["onnx_max_abs_diff_m"], "-", "<= 1e-9"))
    for level, goal in (("1sigma", "0.683 +- 0.05"), ("2sigma", "0.955 +- 0.03")):
        for a in "xyz":
            cov = result.get(f"coverage_{level}", {}).get("rp")
            if cov:
                raw = best["rp"].get("coverage", {}).get(f"raw_{level}", {}).get(a, "-")
                rows.append((f"best rp coverage {level} {a}", cov[a], raw, goal))
    if "online" in result:
        o = result["online"]
        rows.append(("online final MAE, worst axis (mm)", o["final_mae_mm"], o["batch_mae_mm"], "<= 1.1 x batch"))
        rows.append(("online update p95 (ms)", o["update_ms"]["p95"], "-", "< 50"))
    return rows
