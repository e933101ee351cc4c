"""Metrics of a localiser on a test set, per training run, and the experiment that scores a recipe over splits.

More in ``docs/modules.md`` (section ``calibrationless.evaluate``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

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
