"""Calibrated uncertainty: fitting the factors that turn an ensemble's spread into an honest sigma.

More in ``docs/modules.md`` (section ``calibrationless.uncertainty``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from calibrationless.features import AXES, ScalingLimits
from calibrationless.model import LocaliserModel, SigmaCalibration

log = logging.getLogger(__name__)

GAUSSIAN_1SIGMA = 0.6827
GAUSSIAN_2SIGMA = 0.9545
# how far the coverages may miss (the goals: 0.683 +- 0.05 and 0.955 +- 0.03): the fit's units
COVERAGE_TOL_1SIGMA = 0.05
COVERAGE_TOL_2SIGMA = 0.03
DEFAULT_FOLDS = 5
# floors tried, as fractions of the held-out errors' 68.3 % quantile (0: scale alone)
_FLOOR_FRACTIONS = np.concatenate([[0.0], np.geomspace(0.02, 1.5, 30)])


def coverage_at(err_abs: np.ndarray, sigma: np.ndarray, k: float) -> np.ndarray:
    """Per-axis fraction of ``|error| <= k sigma`` ((N, 3) inputs)."""
    return (err_abs <= k * sigma).mean(axis=0)


def _grid_best(e: np.ndarray, s: np.ndarray, scales: np.ndarray, floors: np.ndarray) -> tuple[float, float]:
    """The (scale, floor) of the grid whose coverages miss least, in units of their tolerances."""
    sig = np.sqrt((scales[:, None, None] * s[None, None, :]) ** 2 + floors[None, :, None] ** 2)  # (k, b, N)
    c1 = (e <= sig).mean(axis=2)
    c2 = (e <= 2.0 * sig).mean(axis=2)
    miss = ((c1 - GAUSSIAN_1SIGMA) / COVERAGE_TOL_1SIGMA) ** 2 + ((c2 - GAUSSIAN_2SIGMA) / COVERAGE_TOL_2SIGMA) ** 2
    i, j = np.unravel_index(int(np.argmin(miss)), miss.shape)
    return float(scales[i]), float(floors[j])


def fit_calibration(
    err_m: np.ndarray, spread_m: np.ndarray | None, fitted_on: dict | None = None, radius_level: float = 0.95
) -> SigmaCalibration:
    """Scale and floor per axis from held-out errors ``err_m`` (N, 3) and spreads (N, 3) or None.

    The errors are heavier-tailed than a Gaussian (a few samples with a tiny or cut box are off by
    centimetres), so no sigma of this form puts exactly 68.3 % inside 1 sigma and 95.4 % inside 2;
    the pair is chosen to minimise the two coverage misses, each measured in units of its
    tolerance (0.05 at 1 sigma, 0.03 at 2 sigma), on a grid of floors and scales.
    """
    err = np.abs(np.asarray(err_m, dtype=np.float64))
    if err.ndim != 2 or err.shape[1] != 3 or err.shape[0] < 10:
        raise ValueError(f"fit_calibration: need at least 10 held-out errors of shape (N, 3), got {err.shape}")
    spread = np.zeros_like(err) if spread_m is None else np.asarray(spread_m, dtype=np.float64)
    scale, floor = np.ones(3), np.zeros(3)
    for a in range(3):
        e, s = err[:, a], spread[:, a]
        q68 = max(float(np.quantile(e, GAUSSIAN_1SIGMA)), 1e-9)
        floors = _FLOOR_FRACTIONS * q68
        if not np.any(s > 0):  # a single network: a constant sigma
            floors = np.geomspace(0.3, 3.0, 60) * q68
            scales = np.array([0.0])
        else:
            typical = max(float(np.median(s[s > 0])), 1e-12)
            scales = np.concatenate([[0.0], np.geomspace(0.05, 50.0, 60) * q68 / typical])
        k, b = _grid_best(e, s, scales, floors)
        # a finer grid between the coarse neighbours of the best pair
        fine_k = np.unique(np.clip(np.geomspace(max(k, 1e-12) / 1.2, max(k, 1e-12) * 1.2, 15), 0, None))
        fine_b = np.unique(np.geomspace(max(b, 1e-12) / 1.2, max(b, 1e-12) * 1.2, 15))
        if k == 0.0:
            fine_k = np.array([0.0])
        if b == 0.0:
            fine_b = np.array([0.0])
        k, b = _grid_best(e, s, np.concatenate([[k], fine_k]), np.concatenate([[b], fine_b]))
        scale[a], floor[a] = k, max(b, 1e-9)
    cal = SigmaCalibration(scale=scale, floor_m=floor, radius_factor=1.0, radius_level=radius_level)
    sigma = cal.sigma_m(spread, err.shape[0])
    norm = np.sqrt((sigma * sigma).sum(axis=1))
    ratio = np.linalg.norm(err, axis=1) / norm
    cal.radius_factor = float(np.quantile(ratio, radius_level))
    c1, c2 = coverage_at(err, sigma, 1.0), coverage_at(err, sigma, 2.0)
    cal.fitted_on = {
        **(fitted_on or {}),
        "n_heldout": int(err.shape[0]),
        "coverage_1sigma": {ax: float(c1[i]) for i, ax in enumerate(AXES)},
        "coverage_2sigma": {ax: float(c2[i]) for i, ax in enumerate(AXES)},
    }
    return cal


def rp_folds(rp_id: np.ndarray, folds: int, seed: int) -> list[np.ndarray]:
    """Sample indices of ``folds`` groups of whole reference points (shuffled by ``seed``)."""
    rp = np.asarray(rp_id)
    ids = np.unique(rp)
    if ids.size < folds:
        raise ValueError(f"calibration: {ids.size} reference points, cannot make {folds} folds of them")
    order = np.random.default_rng([int(seed), 0xCA1]).permutation(ids)
    return [np.flatnonzero(np.isin(rp, part)) for part in np.array_split(order, folds)]


@dataclass(frozen=True)
class TrainingFolds:
    """A training set and how to fold it: groups of whole reference points, shuffled by ``seed``."""

    features_raw: np.ndarray
    targets_m: np.ndarray
    rp_id: np.ndarray
    scaling: ScalingLimits
    seed: int
    folds: int = DEFAULT_FOLDS


def heldout_errors(
    recipe, data: TrainingFolds, epochs: int | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Errors (N, 3) and spreads (N, 3; None for single networks) of every training sample, each
    predicted by a model trained without that sample's reference point."""
    from calibrationless.runtime import Localiser
    from calibrationless.train.fitting import fit

    f = np.asarray(data.features_raw, dtype=np.float64)
    t = np.asarray(data.targets_m, dtype=np.float64)
    seed = int(data.seed)
    err = np.empty_like(t)
    spread: np.ndarray | None = None
    for k, held in enumerate(rp_folds(data.rp_id, data.folds, seed)):
        train = np.setdiff1d(np.arange(len(t)), held)
        (m,) = fit(recipe, f[train], t[train], data.scaling, seed=seed * 1000 + 17 + k, epochs=epochs)
        est = Localiser.from_model(m).predict_full(f[held])
        err[held] = est.position_m - t[held]
        if est.std_m is not None:
            if spread is None:
                spread = np.zeros_like(t)
            spread[held] = est.std_m
    return err, spread


def calibrate_cv(model: LocaliserModel, recipe, data: TrainingFolds, epochs: int | None = None) -> SigmaCalibration:
    """Fit ``model``'s calibration by cross-validation over the folds of its training reference
    points (the same recipe and epochs), store it in ``model.calibration`` and return it."""
    t0 = time.perf_counter()
    err, spread = heldout_errors(recipe, data, epochs)
    info = {
        "protocol": f"{data.folds}-fold cross-validation over the training reference points",
        "folds": int(data.folds),
        "n_reference_points": int(np.unique(data.rp_id).size),
        "data_fingerprint": model.data_fingerprint,
        "seed": int(data.seed),
    }
    cal = fit_calibration(err, spread, info)
    model.calibration = cal
    log.info("uncertainty calibrated in %.1f s: scale %s, floor %s mm", time.perf_counter() - t0,
             np.round(cal.scale, 2), np.round(cal.floor_m * 1000, 1))
    return cal
