"""Metrics and the report: the paper's Table III beside ours, and its Fig. 4, 5 and 7.

Metrics are computed with the numpy runtime (the code that is deployed), per training run:
mean absolute error per axis in millimetres (mean, min and max over runs), the mean Euclidean
error, the share of test samples flagged as extrapolation and, for ensembles, how well the
predicted spread is calibrated: the fraction of test errors inside the 1-sigma and 2-sigma bands
per axis (0.683 and 0.954 for a calibrated Gaussian).

A report is a folder: ``report.md`` with the tables and PNG figures (matplotlib with the Agg
backend; matplotlib is imported only when a figure is drawn).
"""

from __future__ import annotations

import json
import logging
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibrationless.features import AXES
from calibrationless.model import LocaliserModel
from calibrationless.runtime import Localiser

log = logging.getLogger(__name__)

# The paper's Table III (ANN-3D column), mean absolute error per axis in mm, average of 10 runs.
PAPER_TABLE_III_MM = {"x": 15.9, "y": 43.1, "z": 37.3}
GAUSSIAN_COVERAGE = {"1sigma": 0.6827, "2sigma": 0.9545}


# ---------------------------------------------------------------------------------------------
# metrics


def mae_mm(pred_m: np.ndarray, truth_m: np.ndarray) -> dict[str, float]:
    """Mean absolute error per axis, millimetres."""
    err = np.abs(np.asarray(pred_m, dtype=np.float64) - np.asarray(truth_m, dtype=np.float64)) * 1000.0
    return {a: float(err[:, i].mean()) for i, a in enumerate(AXES)}


def euclidean_mm(pred_m: np.ndarray, truth_m: np.ndarray) -> float:
    """Mean Euclidean distance between estimate and truth, millimetres."""
    d = np.linalg.norm(np.asarray(pred_m, dtype=np.float64) - np.asarray(truth_m, dtype=np.float64), axis=1)
    return float(d.mean() * 1000.0)


def coverage(pred_mean: np.ndarray, pred_std: np.ndarray, truth: np.ndarray) -> dict[str, dict[str, float]]:
    """Fraction of errors with ``|error| <= k * std`` per axis, for k = 1 and 2."""
    err = np.abs(np.asarray(pred_mean, dtype=np.float64) - np.asarray(truth, dtype=np.float64))
    std = np.asarray(pred_std, dtype=np.float64)
    if err.shape != std.shape or err.ndim != 2 or err.shape[1] != 3:
        raise ValueError(f"coverage: mean, std and truth must all be (N, 3); got {err.shape} and {std.shape}")
    return {
        key: {a: float((err[:, i] <= k * std[:, i]).mean()) for i, a in enumerate(AXES)}
        for k, key in ((1.0, "1sigma"), (2.0, "2sigma"))
    }


# nominal two-sided Gaussian levels of the reliability curve and their k (level = erf(k / sqrt 2))
RELIABILITY_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.6827, 0.8, 0.9, 0.9545, 0.99)


def reliability(pred_mean: np.ndarray, pred_sigma: np.ndarray, truth: np.ndarray) -> dict:
    """Observed fraction of errors inside the nominal Gaussian interval, per level and axis."""
    from scipy.special import erfinv

    err = np.abs(np.asarray(pred_mean, dtype=np.float64) - np.asarray(truth, dtype=np.float64))
    sig = np.asarray(pred_sigma, dtype=np.float64)
    levels = list(RELIABILITY_LEVELS)
    ks = [float(np.sqrt(2.0) * erfinv(p)) for p in levels]
    return {
        "levels": levels,
        "observed": {a: [float((err[:, i] <= k * sig[:, i]).mean()) for k in ks] for i, a in enumerate(AXES)},
    }


def _axis_stats(per_run: list[dict[str, float]]) -> tuple[dict, dict, dict]:
    mean = {a: float(np.mean([r[a] for r in per_run])) for a in AXES}
    lo = {a: float(np.min([r[a] for r in per_run])) for a in AXES}
    hi = {a: float(np.max([r[a] for r in per_run])) for a in AXES}
    return mean, lo, hi


def rp_overlap(train_rp: np.ndarray, test_rp: np.ndarray) -> float:
    """Share of test samples whose reference point also appears in training (split leakage)."""
    if len(test_rp) == 0:
        return float("nan")
    return float(np.isin(np.asarray(test_rp), np.asarray(train_rp)).mean())


@dataclass
class ExperimentResult:
    """One recipe on one split (possibly several split seeds, several runs each), evaluated."""

    label: str  # as shown in the report, e.g. "best (mlp-adam)"
    recipe: str  # the resolved recipe name
    split: str
    seeds: list[int]
    runs: int  # training runs per split seed
    n_train: int
    n_test: int
    per_run_mae_mm: list[dict[str, float]]
    per_run_euclidean_mm: list[float]
    train_seconds: float
    per_run_coverage: list[dict] = field(default_factory=list)
    rp_overlap: float = float("nan")
    n_extrapolated_test: int = 0
    # the representative run (the one saved) on its test set, for the figures
    truth_m: np.ndarray | None = None
    pred_m: np.ndarray | None = None
    std_m: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    def metrics(self) -> dict:
        mean, lo, hi = _axis_stats(self.per_run_mae_mm)
        out = {
            "recipe": self.recipe,
            "label": self.label,
            "split": self.split,
            "seed": self.seeds[0] if len(self.seeds) == 1 else list(self.seeds),
            "seeds": list(self.seeds),
            "runs": self.runs,
            "n_train": self.n_train,
            "n_test": self.n_test,
            "mae_mm": mean,
            "mae_mm_min": lo,
            "mae_mm_max": hi,
            "euclidean_mm": float(np.mean(self.per_run_euclidean_mm)),
            "euclidean_mm_min": float(np.min(self.per_run_euclidean_mm)),
            "euclidean_mm_max": float(np.max(self.per_run_euclidean_mm)),
            "train_seconds": float(self.train_seconds),
            "per_run_mae_mm": self.per_run_mae_mm,
            "test_rp_seen_in_training": self.rp_overlap,
            "n_extrapolated_test": int(self.n_extrapolated_test),
        }
        if self.per_run_coverage:
            for key in ("1sigma", "2sigma"):
                out[f"coverage_{key}"] = {
                    a: float(np.mean([c[key][a] for c in self.per_run_coverage])) for a in AXES
                }
        out.update(self.extra)
        return out


def evaluate_model(model: LocaliserModel | Localiser, features: np.ndarray, truth_m: np.ndarray) -> dict:
    """Metrics of one model on one set of samples (through the numpy runtime)."""
    loc = model if isinstance(model, Localiser) else Localiser.from_model(model)
    est = loc.predict_full(features)
    out: dict = {
        "n": int(len(truth_m)),
        "mae_mm": mae_mm(est.position_m, truth_m),
        "euclidean_mm": euclidean_mm(est.position_m, truth_m),
        "n_extrapolated": int(np.count_nonzero(est.extrapolated)),
    }
    if est.std_m is not None:
        out["mean_std_mm"] = {a: float(est.std_m[:, i].mean() * 1000.0) for i, a in enumerate(AXES)}
    # coverage of the calibrated sigma where the model has one, else of the raw ensemble spread
    sigma = est.sigma_m if est.sigma_m is not None else est.std_m
    if sigma is not None:
        cov = coverage(est.position_m, sigma, truth_m)
        out["coverage_1sigma"] = cov["1sigma"]
        out["coverage_2sigma"] = cov["2sigma"]
        out["coverage_of"] = "calibrated sigma" if est.sigma_m is not None else "ensemble spread"
        out["reliability"] = reliability(est.position_m, sigma, truth_m)
        if est.std_m is not None and est.sigma_m is not None:
            raw = coverage(est.position_m, est.std_m, truth_m)
            out["coverage_1sigma_raw_spread"] = raw["1sigma"]
            out["coverage_2sigma_raw_spread"] = raw["2sigma"]
        if est.radius_m is not None:
            inside = np.linalg.norm(est.position_m - truth_m, axis=1) <= est.radius_m
            out["coverage_radius"] = float(inside.mean()) if len(inside) else float("nan")
            out["mean_sigma_mm"] = {a: float(est.sigma_m[:, i].mean() * 1000.0) for i, a in enumerate(AXES)}
    if len(truth_m) and (~est.extrapolated).any() and est.extrapolated.any():
        inside = ~est.extrapolated
        out["mae_mm_inside_limits"] = mae_mm(est.position_m[inside], truth_m[inside])
        out["mae_mm_extrapolated"] = mae_mm(est.position_m[~inside], truth_m[~inside])
    out["_estimate"] = est
    return out


def merge_runs(models: Sequence[LocaliserModel]) -> LocaliserModel:
    """Every run's members as one ensemble (an uncertainty from the spread across runs)."""
    first = models[0]
    return LocaliserModel(
        members=[m for model in models for m in model.members],
        scaling=first.scaling,
        input_transform=first.input_transform,
        recipe={**first.recipe, "run": "all", "runs_merged": len(models)},
        data_fingerprint=first.data_fingerprint,
        meta=dict(first.meta),
        calibration=first.calibration,
    )


def run_experiment(
    dataset,
    recipe: str,
    split: str,
    seeds: Sequence[int],
    runs: int,
    scaling,
    *,
    epochs: int | None = None,
    label: str | None = None,
    keep: str = "best-train",
    progress: bool = False,
    calibration_folds: int = 0,
    init_model: LocaliserModel | None = None,
    lr: float | None = None,
) -> tuple[ExperimentResult, LocaliserModel]:
    """Train ``recipe`` on each split seed (``runs`` runs each) and evaluate on the held-out part.

    Returns the result and the model to save: ``keep='best-train'`` the run with the lowest
    training error of the first seed (chosen without looking at the test set), ``'ensemble'``
    that seed's runs merged into one ensemble. ``calibration_folds > 0``: every seed's models get a
    sigma calibration fitted by that many folds of cross-validation over the seed's training
    reference points (``calibrationless.uncertainty``), before anything is evaluated.
    ``init_model``/``lr``: continue training that model (``calibrationless.train.fitting.fit``).
    """
    from calibrationless.dataset import make_split
    from calibrationless.train.fitting import fit
    from calibrationless.train.recipes import resolve_recipe

    rec = resolve_recipe(recipe)
    if keep not in ("best-train", "ensemble"):
        raise ValueError(f"keep must be 'best-train' or 'ensemble', not {keep!r}")
    if not seeds:
        raise ValueError("run_experiment: at least one split seed")
    per_mae, per_euc, per_cov = [], [], []
    train_s = 0.0
    chosen: LocaliserModel | None = None
    first_eval: dict | None = None
    n_extrap = 0
    overlaps = []
    n_train = n_test = 0
    for i, seed in enumerate(seeds):
        sp = make_split(split, len(dataset) if split == "random" else dataset.rp_id, int(seed))
        tr, te = dataset.subset(sp.train), dataset.subset(sp.test)
        if len(tr) < 2 or len(te) < 1:
            raise ValueError(f"split '{split}' seed {seed}: {len(tr)} training and {len(te)} test samples")
        n_train, n_test = len(tr), len(te)
        overlaps.append(rp_overlap(tr.rp_id, te.rp_id))
        t0 = time.perf_counter()
        models = fit(
            rec, tr.features, tr.targets_m, scaling, seed=int(seed), runs=runs, progress=progress, epochs=epochs,
            init_model=init_model, lr=lr,
        )
        n_folds = min(int(calibration_folds), int(np.unique(tr.rp_id).size))
        if calibration_folds > 0 and n_folds < 3:
            log.warning("split seed %s: %d training reference points, too few to calibrate sigma", seed, n_folds)
        elif calibration_folds > 0:
            from calibrationless.uncertainty import TrainingFolds, calibrate_cv

            folds = TrainingFolds(tr.features, tr.targets_m, tr.rp_id, scaling, int(seed), n_folds)
            cal = calibrate_cv(models[0], rec, folds, epochs)
            for m in models[1:]:
                m.calibration = cal
        train_s += time.perf_counter() - t0
        evals = [evaluate_model(m, te.features, te.targets_m) for m in models]
        for ev in evals:
            per_mae.append(ev["mae_mm"])
            per_euc.append(ev["euclidean_mm"])
            if "coverage_1sigma" in ev:
                per_cov.append({"1sigma": ev["coverage_1sigma"], "2sigma": ev["coverage_2sigma"]})
        if i == 0:
            n_extrap = evals[0]["n_extrapolated"]
            if keep == "ensemble" and len(models) > 1:
                chosen = merge_runs(models)
                first_eval = evaluate_model(chosen, te.features, te.targets_m)
            else:
                train_err = [
                    np.mean(list(mae_mm(Localiser.from_model(m).predict(tr.features), tr.targets_m).values()))
                    for m in models
                ]
                j = int(np.argmin(train_err))
                chosen, first_eval = models[j], evals[j]
            first_truth = te.targets_m
            chosen.meta = {
                **chosen.meta,
                "split": {"kind": split, "seed": int(seed), "test_fraction": 0.2},
                "dataset_fingerprint": dataset.fingerprint(),
                "dataset_source": dataset.source,
            }
    if chosen is None or first_eval is None:  # unreachable: seeds is not empty
        raise RuntimeError("run_experiment: no model trained")
    est = first_eval["_estimate"]
    saved = {k: v for k, v in first_eval.items() if not k.startswith("_")}
    result = ExperimentResult(
        label=label or rec.name,
        recipe=rec.name,
        split=split,
        seeds=[int(s) for s in seeds],
        runs=int(runs),
        n_train=n_train,
        n_test=n_test,
        per_run_mae_mm=per_mae,
        per_run_euclidean_mm=per_euc,
        train_seconds=train_s,
        per_run_coverage=per_cov,
        rp_overlap=float(np.mean(overlaps)),
        n_extrapolated_test=n_extrap,
        truth_m=first_truth,
        pred_m=est.position_m,
        std_m=est.std_m,
        extra={
            "epochs": int(epochs if epochs is not None else rec.epochs),
            "ensemble_members": len(chosen.members),
            "saved_model_test": saved,  # the model written to the model file, on its test set
        },
    )
    return result, chosen


# ---------------------------------------------------------------------------------------------
# figures


def _have_matplotlib() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def plot_hidden_sweep(sweep: dict, path: Path) -> Path:
    """Fig. 4: test MAE on one axis against the number of hidden units, mean with min/max bars."""
    plt = _pyplot()
    sizes = np.asarray(sweep["sizes"])
    mean = np.asarray(sweep["mean_mm"])
    lo, hi = np.asarray(sweep["min_mm"]), np.asarray(sweep["max_mm"])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.errorbar(sizes, mean, yerr=[mean - lo, hi - mean], fmt="o-", capsize=3, color="tab:blue", ms=4)
    ax.set_xlabel("hidden units")
    ax.set_ylabel(f"MAE, axis {sweep.get('axis', '?').upper()} (mm)")
    ax.set_title(
        f"Hidden-layer size ({sweep.get('runs', '?')} runs each, {sweep.get('epochs', '?')} epochs, "
        f"{sweep.get('split', '?')} split)"
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def location_order(truth_m: np.ndarray) -> np.ndarray:
    """Samples sorted by location (x, then y, then z), so samples of one reference point sit together."""
    t = np.round(np.asarray(truth_m) * 1e6)
    return np.lexsort((t[:, 2], t[:, 1], t[:, 0]))


def plot_reliability(curves: dict[str, dict], path: Path) -> Path:
    """Observed against nominal coverage of the Gaussian intervals, per axis and curve (label -> the
    ``reliability`` dict of ``evaluate_model``); the diagonal is a calibrated sigma."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.8), sharey=True)
    for i, a in enumerate(AXES):
        ax = axes[i]
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
        for label, rel in curves.items():
            ax.plot(rel["levels"], rel["observed"][a], marker="o", ms=3, label=label)
        ax.set_title(f"axis {a.upper()}")
        ax.set_xlabel("nominal coverage (Gaussian interval)")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("observed coverage (test errors)")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_per_sample(truth_m: np.ndarray, pred_m: np.ndarray, path: Path, title: str, std_m=None) -> Path:
    """Fig. 5: per test sample, prediction and truth per axis, samples sorted by location."""
    plt = _pyplot()
    order = location_order(truth_m)
    idx = np.arange(order.size)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, AXES, strict=True)):
        t = truth_m[order, i] * 1000.0
        p = pred_m[order, i] * 1000.0
        if std_m is not None:
            s = std_m[order, i] * 1000.0
            ax.fill_between(idx, p - 2 * s, p + 2 * s, color="tab:blue", alpha=0.15, lw=0, label="±2σ")
        ax.plot(idx, t, "s", color="tab:red", ms=3, label="measured")
        ax.plot(idx, p, ".", color="tab:blue", ms=4, label="estimated")
        mae = np.mean(np.abs(p - t))
        ax.set_ylabel(f"{name.upper()} (mm)")
        ax.set_title(f"{name.upper()}: MAE {mae:.1f} mm", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("test sample (sorted by location)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_planes(truth_m: np.ndarray, pred_m: np.ndarray, path: Path, title: str, frame: str = "") -> Path:
    """Fig. 7: estimated (blue dots) vs measured (red squares) positions in the XY and XZ planes."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    t, p = truth_m * 1000.0, pred_m * 1000.0
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2)), strict=True):
        for k in range(t.shape[0]):
            ax.plot([t[k, a], p[k, a]], [t[k, b], p[k, b]], "-", color="0.7", lw=0.5, zorder=1)
        ax.plot(p[:, a], p[:, b], ".", color="tab:blue", ms=4, label="estimated", zorder=2)
        ax.plot(t[:, a], t[:, b], "s", color="tab:red", ms=5, mfc="none", label="measured", zorder=3)
        ax.set_xlabel(f"{AXES[a].upper()} (mm)")
        ax.set_ylabel(f"{AXES[b].upper()} (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_title(f"{AXES[a].upper()}{AXES[b].upper()} plane" + (f" ({frame} frame)" if frame else ""))
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# report


def _fmt(v: float, digits: int = 1) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _data_notes(dataset) -> list[str]:
    if dataset is None:
        return []
    t = dataset.targets_m * 1000.0
    spans = ", ".join(
        f"{a.upper()} {t[:, i].min():.0f}..{t[:, i].max():.0f} mm (span {np.ptp(t[:, i]):.0f})"
        for i, a in enumerate(AXES)
    )
    return [
        f"Data: `{dataset.source}`, {len(dataset)} samples at {dataset.n_reference_points} reference points, "
        f"fingerprint `{dataset.fingerprint()[:16]}`; targets in the {dataset.meta.get('frame', '?')} frame.",
        f"Target ranges: {spans}. An axis with a wider spread of positions is harder to pin down in mm.",
    ]


def write_report(
    out_dir: str | Path,
    results: Sequence[ExperimentResult],
    *,
    dataset=None,
    sweep: dict | None = None,
    reach: dict | None = None,
    evaluation: dict | None = None,
    title: str = "Localiser report",
    notes: Sequence[str] = (),
    compare_paper: bool = True,
) -> Path:
    """``out_dir/report.md`` and its PNG figures; returns the path of report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = _have_matplotlib()
    notes = list(notes)
    if not figures:
        notes.append("Figures need matplotlib (the 'plots' extra: pip install '.[plots]'); this report has none.")
    lines = [f"# {title}", ""]
    lines += _data_notes(dataset)
    lines.append("")
    frame = dataset.meta.get("frame", "") if dataset is not None else ""

    if results:
        lines += ["## Table III: mean absolute error per axis (mm)", ""]
        header = ["", "paper (ANN-3D)"] if compare_paper else [""]
        header += [f"{r.label}, {r.split} split" for r in results]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        mets = [r.metrics() for r in results]
        for a in AXES:
            row = [f"Average error {a.upper()}"]
            if compare_paper:
                row.append(_fmt(PAPER_TABLE_III_MM[a]))
            row += [f"{_fmt(m['mae_mm'][a])} ({_fmt(m['mae_mm_min'][a])}–{_fmt(m['mae_mm_max'][a])})" for m in mets]
            lines.append("| " + " | ".join(row) + " |")
        rows = [
            ("Euclidean mean", "–", [_fmt(m["euclidean_mm"]) for m in mets]),
            ("runs (split seeds × runs)", "10", [f"{len(r.seeds)} × {r.runs}" for r in results]),
            ("train / test samples", "80% / 20%", [f"{r.n_train} / {r.n_test}" for r in results]),
            ("test samples at an RP seen in training", "–", [_fmt(100 * r.rp_overlap, 0) + "%" for r in results]),
            ("training time (s, all runs)", "–", [_fmt(r.train_seconds) for r in results]),
        ]
        for name, paper_val, vals in rows:
            row = [name] + ([paper_val] if compare_paper else []) + vals
            lines.append("| " + " | ".join(row) + " |")
        lines += ["", "Values are the mean over runs with (min–max) across runs.", ""]

        ens = [(r, m) for r, m in zip(results, mets, strict=True) if "coverage_1sigma" in m]
        if ens:
            lines += [
                "## Uncertainty calibration",
                "",
                "Fraction of test errors inside the predicted ±1σ and ±2σ bands, per axis "
                f"(a calibrated Gaussian gives {GAUSSIAN_COVERAGE['1sigma']:.3f} "
                f"and {GAUSSIAN_COVERAGE['2sigma']:.3f}).",
                "",
                "| result | 1σ X | 1σ Y | 1σ Z | 2σ X | 2σ Y | 2σ Z |",
                "|---|---|---|---|---|---|---|",
            ]
            curves: dict[str, dict] = {}
            for r, m in ens:
                c1, c2 = m["coverage_1sigma"], m["coverage_2sigma"]
                vals = [_fmt(c1[a], 3) for a in AXES] + [_fmt(c2[a], 3) for a in AXES]
                saved = m.get("saved_model_test", {})
                what = saved.get("coverage_of", "ensemble spread")
                lines.append(f"| {r.label}, {r.split} ({what}) | " + " | ".join(vals) + " |")
                if "coverage_1sigma_raw_spread" in saved:
                    raw1, raw2 = saved["coverage_1sigma_raw_spread"], saved["coverage_2sigma_raw_spread"]
                    vals = [_fmt(raw1[a], 3) for a in AXES] + [_fmt(raw2[a], 3) for a in AXES]
                    label = f"{r.label}, {r.split} (raw ensemble spread, saved model)"
                    lines.append(f"| {label} | " + " | ".join(vals) + " |")
                if "reliability" in saved:
                    curves[f"{r.label}, {r.split}"] = saved["reliability"]
            lines.append("")
            cal_notes = [m["saved_model_test"].get("coverage_radius") for _, m in ens if "saved_model_test" in m]
            if any(c is not None for c in cal_notes):
                lines += ["The calibrated sigma was fitted on held-out reference-point folds of each training set "
                          "(never on the test set); the 3-D radius aims at 95 % of the error vectors: observed "
                          + ", ".join(_fmt(c, 3) for c in cal_notes if c is not None) + ".", ""]
            if curves and figures:
                fig = plot_reliability(curves, out / "reliability.png")
                lines += ["Reliability: observed share of test errors inside the nominal Gaussian interval.", "",
                          f"![reliability]({fig.name})", ""]

    if evaluation is not None:
        lines += ["## Evaluation", "", "| metric | value |", "|---|---|"]
        for a in AXES:
            lines.append(f"| MAE {a.upper()} (mm) | {_fmt(evaluation['mae_mm'][a])} |")
        lines.append(f"| Euclidean mean (mm) | {_fmt(evaluation['euclidean_mm'])} |")
        lines.append(f"| samples | {evaluation['n']} |")
        lines.append(f"| extrapolated (outside the scaling limits) | {evaluation['n_extrapolated']} |")
        for key in ("coverage_1sigma", "coverage_2sigma", "coverage_1sigma_raw_spread", "coverage_2sigma_raw_spread"):
            if key in evaluation:
                lines.append(f"| {key} X/Y/Z | " + " / ".join(_fmt(evaluation[key][a], 3) for a in AXES) + " |")
        if "coverage_radius" in evaluation:
            lines.append(f"| errors inside the 3-D radius | {_fmt(evaluation['coverage_radius'], 3)} |")
        lines.append("")
        if "reliability" in evaluation and figures:
            fig = plot_reliability({evaluation.get("coverage_of", "sigma"): evaluation["reliability"]},
                                   out / "reliability.png")
            lines += ["Reliability: observed share of errors inside the nominal Gaussian interval "
                      f"({evaluation.get('coverage_of', 'sigma')}).", "", f"![reliability]({fig.name})", ""]

    if sweep is not None and figures:
        fig4 = plot_hidden_sweep(sweep, out / "fig4_hidden_sweep.png")
        best_i = int(np.argmin(sweep["mean_mm"]))
        lines += [
            "## Fig. 4: hidden-layer size",
            "",
            f"Axis {sweep['axis'].upper()}, {sweep['runs']} runs per size, {sweep['epochs']} epochs, "
            f"{sweep['split']} split; lowest mean error {sweep['mean_mm'][best_i]:.1f} mm with "
            f"{sweep['sizes'][best_i]} hidden units (the paper: about 8 mm with 10, on a reduced one-axis set).",
            "",
            f"![Fig. 4]({fig4.name})",
            "",
        ]

    shown = [r for r in results if r.truth_m is not None and r.pred_m is not None] if figures else []
    if shown:
        lines += ["## Fig. 5: per-sample estimates, sorted by location", ""]
        for r in shown:
            name = f"fig5_{slug(r.label)}_{r.split}.png"
            plot_per_sample(r.truth_m, r.pred_m, out / name, f"{r.label}, {r.split} split (test set)", r.std_m)
            lines += [f"![Fig. 5, {r.label}, {r.split}]({name})", ""]
        lines += ["## Fig. 7: estimated vs measured positions", ""]
        for r in shown:
            name = f"fig7_{slug(r.label)}_{r.split}.png"
            plot_planes(r.truth_m, r.pred_m, out / name, f"{r.label}, {r.split} split (test set)", frame)
            lines += [f"![Fig. 7, {r.label}, {r.split}]({name})", ""]

    if reach is not None:
        lines += ["## Reachability classifier", ""]
        lab = reach.get("labels", {})
        if lab.get("kind") == "distance":
            c = ", ".join(f"{v:.3f}" for v in lab["centre_m"])
            lines.append(f"Labels: reachable when closer than {lab['radius_m']:.2f} m to ({c}) m.")
        else:
            lines.append(f"Labels: {lab}.")
        lines += [
            "",
            f"{reach['runs']} run(s), {reach['split']} split, {reach['n_train']} / {reach['n_test']} samples, "
            f"{100 * reach['positive_rate_test']:.0f}% of test samples reachable.",
            "",
            "| | accuracy | precision | recall |",
            "|---|---|---|---|",
        ]
        lines.append(
            "| per run, mean (min–max) | "
            + " | ".join(
                f"{_fmt(reach[k], 3)} ({_fmt(reach[k + '_min'], 3)}–{_fmt(reach[k + '_max'], 3)})"
                for k in ("accuracy", "precision", "recall")
            )
            + " |"
        )
        comb = reach["combined"]
        lines.append(
            "| all runs averaged | " + " | ".join(_fmt(comb[k], 3) for k in ("accuracy", "precision", "recall")) + " |"
        )
        lines.append("")

    if notes:
        lines += ["## Notes", ""]
        lines += [f"- {n}" for n in notes]
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    log.info("report written to %s", path)
    return path


def original_data_notes(results: Sequence[ExperimentResult]) -> list[str]:
    """How to read our numbers against the paper's on the authors' data."""
    notes = [
        "Axes: X, Y, Z here are the dataset's target columns, in the Katana frame (the frame of the paper's "
        "Fig. 7). The paper's Table III does not name its frame; if its X, Y, Z were iCub-root axes, the "
        "per-axis comparison would pair different directions, and only the Euclidean error would compare.",
        "Output unit: the paper's text describes a sigmoid output; the authors' saved networks have a linear "
        "output, which the `paper` recipe uses (`paper-sigmoid-out` is the text's variant).",
    ]
    rand = [r for r in results if r.split == "random"]
    if rand:
        notes.append(
            f"Split leakage: with the paper's random split, {100 * rand[0].rp_overlap:.0f}% of test samples sit at a "
            "reference point that is also in the training set, so the random split measures interpolation between "
            "seen positions. The `rp` split holds whole reference points out: it measures what a deployed "
            "localiser faces at a new position."
        )
    return notes


def _json_ready(value):
    """Plain JSON: NaN and infinities become null, numpy values Python ones, private keys dropped."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items() if not str(k).startswith("_")}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def write_metrics(path: str | Path, metrics: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_json_ready(metrics), indent=2, sort_keys=True, allow_nan=False) + "\n")
    return path
