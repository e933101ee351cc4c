"""The hybrid localiser: the identified model's estimate plus a small learned residual, chosen honestly.

The residual network learns what the rigid pinhole-and-joint-offset model cannot explain (targets
minus the identified estimate), trained on the same samples through ``calibrationless.train``.
Which estimate the hybrid gives is chosen inside the training data by cross-validation over
folds of whole reference points: identified alone, identified + residual, the learned model alone,
or the mean of learned and identified + residual: the simplest whose held-out mean absolute error
(mean of the three axes) is within 5 % of the lowest. So it is not worse than the better of its parts unless the folds
mislead; the test data never takes part in the choice. With fewer than ten training reference
points no net is considered at all.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from calibrationless import train
from calibrationless.features import ScalingLimits
from calibrationless.identify.calibration import calibration_from
from calibrationless.identify.fit import Identification, IdentificationError, IdentifyConfig, identify
from calibrationless.identify.localiser import IdentifiedLocaliser
from calibrationless.model import LocaliserModel

log = logging.getLogger(__name__)

CANDIDATES = ("identified", "identified+residual", "learned", "mean")

# A small net for a small correction: one 21-32-32-3 tanh net, stronger L2 than the learned recipes
# (the residual is smooth and small), fewer steps.
RESIDUAL_RECIPE = dataclasses.replace(
    train.RECIPES["mlp-adam"],
    name="hybrid-residual",
    description="residual of the identified model: 21-32-32-3 tanh, Adam 1500 steps, L2 1e-4, Huber",
    hidden=(32, 32),
    epochs=1500,
    weight_decay=1e-4,
    loss="huber",
    huber_delta=0.1,
    drop_constant_inputs=True,
)

LearnedFit = Callable[[np.ndarray, np.ndarray], LocaliserModel]


@dataclass(frozen=True)
class HybridConfig:
    folds: int = 3
    seed: int = 0
    # below this many training reference points no net is considered: trained on a handful of
    # points it cannot say anything about new ones, and folds of one or two points cannot tell
    min_rps_for_nets: int = 10
    residual_recipe: train.Recipe = RESIDUAL_RECIPE
    residual_epochs: int | None = None
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)


def residual_scaling(scaling: ScalingLimits, residual_m: np.ndarray, name: str = "hybrid-residual") -> ScalingLimits:
    """The features' limits, with target limits symmetric about 0 that hold the residuals with room."""
    span = np.maximum(1.5 * np.nanmax(np.abs(residual_m), axis=0), 0.01)
    return ScalingLimits(name=name, feature_min=scaling.feature_min, feature_max=scaling.feature_max,
                         target_min_m=tuple(float(-s) for s in span), target_max_m=tuple(float(s) for s in span),
                         feature_names=scaling.feature_names)


def fit_residual(ident_pred_m: np.ndarray, features: np.ndarray, targets_m: np.ndarray, scaling: ScalingLimits,
                 cfg: HybridConfig) -> LocaliserModel | None:
    """A residual model (targets minus the identified estimate), or None when too few rows triangulate."""
    ok = np.all(np.isfinite(ident_pred_m), axis=1)
    if ok.sum() < 10:
        return None
    res = targets_m[ok] - ident_pred_m[ok]
    sc = residual_scaling(scaling, res)
    return train.fit(cfg.residual_recipe, features[ok], res, sc, seed=cfg.seed, runs=1,
                     epochs=cfg.residual_epochs)[0]


def _predict_model(model: LocaliserModel | None, features: np.ndarray) -> np.ndarray | None:
    if model is None:
        return None
    return train.predict(model, features)[0]


def combine(choice: str, ident_pred: np.ndarray, residual_pred: np.ndarray | None,
            learned_pred: np.ndarray | None) -> np.ndarray:
    """The hybrid's estimate for a choice (NaN rows of the identified model fall back to learned)."""
    corrected = ident_pred + residual_pred if residual_pred is not None else ident_pred
    if choice == "identified":
        out = ident_pred.copy()
    elif choice == "identified+residual":
        out = corrected.copy()
    elif choice == "learned":
        if learned_pred is None:
            raise ValueError("combine: the 'learned' choice needs a learned estimate")
        return learned_pred.copy()
    elif choice == "mean":
        if learned_pred is None:
            raise ValueError("combine: the 'mean' choice needs a learned estimate")
        out = 0.5 * (corrected + learned_pred)
    else:
        raise ValueError(f"unknown hybrid choice '{choice}' (known: {', '.join(CANDIDATES)})")
    if learned_pred is not None:
        bad = ~np.all(np.isfinite(out), axis=1)
        out[bad] = learned_pred[bad]
    return out


CHOICE_TOLERANCE = 0.05  # a simpler candidate within 5 % of the best CV error is preferred (folds are noisy)


def choose(cv_mae_mm: dict[str, dict[str, float]], tolerance: float = CHOICE_TOLERANCE) -> str:
    """The first candidate in ``CANDIDATES`` order (simplest first) whose cross-validated MAE (mean of
    the axes) is within ``tolerance`` of the lowest; candidates without a finite error never win."""
    scored = {c: float(np.mean(list(m.values()))) for c, m in cv_mae_mm.items()
              if all(np.isfinite(v) for v in m.values())}
    if not scored:
        raise ValueError("choose: no candidate has a finite cross-validated error")
    best = min(scored.values())
    return next(c for c in CANDIDATES if c in scored and scored[c] <= best * (1.0 + tolerance))


def _rp_folds(rp_id: np.ndarray, folds: int, seed: int) -> list[np.ndarray]:
    groups = np.unique(rp_id)
    perm = np.random.default_rng(seed).permutation(groups)
    k = max(2, min(folds, groups.size))
    return [np.flatnonzero(np.isin(rp_id, part)) for part in np.array_split(perm, k)]


def _mean3(m: dict[str, float]) -> float:
    return float(np.mean(list(m.values())))


def _mae(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    err = np.abs(pred - truth) * 1000.0
    return {a: float(np.nanmean(err[:, i])) if np.isfinite(err[:, i]).any() else float("nan")
            for i, a in enumerate("xyz")}


@dataclass
class HybridLocaliser:
    choice: str
    identified: IdentifiedLocaliser
    residual: LocaliserModel | None
    learned: LocaliserModel | None
    cv_mae_mm: dict[str, dict[str, float]]
    name: str = "hybrid"

    def predict(self, features: np.ndarray) -> np.ndarray:
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        ident = self.identified.predict(f)
        res = _predict_model(self.residual, f) if self.choice in ("identified+residual", "mean") else None
        learned = _predict_model(self.learned, f) if self.learned is not None else None
        return combine(self.choice, ident, res, learned)


def fit_hybrid(
    features: np.ndarray,
    targets_m: np.ndarray,
    rp_id: np.ndarray,
    target_frame: str,
    scaling: ScalingLimits,
    cfg: HybridConfig | None = None,
    learned_fit: LearnedFit | None = None,
    learned_full: LocaliserModel | None = None,
    ident_full: Identification | None = None,
) -> HybridLocaliser:
    """Choose and fit the hybrid on training samples only.

    ``learned_fit(features, targets)`` trains the learned model (for the folds and, unless
    ``learned_full`` is given, on everything); without it the learned candidates are left out.
    ``ident_full`` reuses an identification of the same training samples.
    """
    cfg = cfg or HybridConfig()
    f = np.asarray(features, dtype=np.float64)
    t = np.asarray(targets_m, dtype=np.float64)
    rp = np.asarray(rp_id)
    use_learned = learned_fit is not None or learned_full is not None
    if np.unique(rp).size < cfg.min_rps_for_nets:
        full = ident_full if ident_full is not None else identify(f, t, target_frame, cfg.identify)
        log.info("hybrid: %d reference points (< %d): the identified model alone", np.unique(rp).size,
                 cfg.min_rps_for_nets)
        return HybridLocaliser("identified", IdentifiedLocaliser(calibration_from(full)), None, None, {})
    cands = [c for c in CANDIDATES if use_learned or c in ("identified", "identified+residual")]
    fold_preds: dict[str, np.ndarray] = {c: np.full_like(t, np.nan) for c in cands}
    folds = _rp_folds(rp, cfg.folds, cfg.seed)
    all_idx = np.arange(len(t))
    full = ident_full if ident_full is not None else identify(f, t, target_frame, cfg.identify)
    for k, test in enumerate(folds):
        tr = np.setdiff1d(all_idx, test)
        # refit on the fold from the full fit's values (a start only: the fold's data decide the optimum)
        try:
            ident = identify(f[tr], t[tr], target_frame, cfg.identify, start=full)
        except IdentificationError as exc:  # a fold too small to fit: it holds no evidence either way
            log.info("hybrid fold %d/%d skipped (%s)", k + 1, len(folds), exc)
            continue
        loc = IdentifiedLocaliser(calibration_from(ident))
        res_model = fit_residual(loc.predict(f[tr]), f[tr], t[tr], scaling, cfg)
        ip = loc.predict(f[test])
        rp_pred = _predict_model(res_model, f[test])
        lp = None
        if use_learned:
            fit_fn = learned_fit if learned_fit is not None else None
            if fit_fn is None:
                raise ValueError("fit_hybrid: cross-validating the learned candidates needs learned_fit")
            lp = _predict_model(fit_fn(f[tr], t[tr]), f[test])
        for c in cands:
            fold_preds[c][test] = combine(c, ip, rp_pred, lp)
        log.info("hybrid fold %d/%d done", k + 1, len(folds))
    cv = {c: _mae(p, t) for c, p in fold_preds.items()}
    # no usable fold: nothing to choose with, so the part with no trained net
    choice = choose(cv) if any(np.isfinite(_mean3(m)) for m in cv.values()) else "identified"
    loc = IdentifiedLocaliser(calibration_from(full))
    residual = fit_residual(loc.predict(f), f, t, scaling, cfg) if choice in ("identified+residual", "mean") else None
    learned = None
    if choice in ("learned", "mean") or use_learned:
        learned = learned_full if learned_full is not None else learned_fit(f, t)  # type: ignore[misc]
    log.info("hybrid: chose %s (cv MAE %s)", choice,
             ", ".join(f"{c} {np.mean(list(m.values())):.1f}" for c, m in cv.items()))
    return HybridLocaliser(choice, loc, residual, learned, cv)
