"""The toolkit's recommendation for one robot: the adapted pretrained localiser or the identified
kinematics, whichever has the lower error over the same folds of whole reference points of the
robot's own samples (the adaptation's folds); never the test data.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calibrationless.identify import IdentificationError, IdentifiedLocaliser, IdentifyConfig, calibration_from
from calibrationless.identify import identify as identify_robot
from calibrationless.model import LocaliserModel
from calibrationless.pretrain.adapt import Adaptation, AdaptConfig, adapt, cv_predictions, mae_mm, mean_mm, rp_folds

log = logging.getLogger(__name__)


@dataclass
class Recommendation:
    choice: str  # "adapted" or "identified"
    adaptation: Adaptation
    identified: IdentifiedLocaliser | None
    cv_mae_mm: dict[str, dict[str, float]]


def _identified_fit(frame: str, cfg: IdentifyConfig):
    def fit_fn(f: np.ndarray, t: np.ndarray):
        try:
            loc = IdentifiedLocaliser(calibration_from(identify_robot(f, t, frame, cfg)))
        except IdentificationError as exc:  # a fold too small to identify: no estimate there
            log.info("identification on a fold failed: %s", exc)
            return lambda x: np.full((len(x), 3), np.nan)
        return loc.predict
    return fit_fn


def _cv_mae(pred: np.ndarray, t: np.ndarray) -> dict[str, float]:
    # a fold without an estimate (or a ray that does not triangulate) counts as failed: infinite error
    if not np.all(np.isfinite(pred)):
        return {a: float("inf") for a in ("x", "y", "z")}
    return mae_mm(pred, t)


def recommend(model: LocaliserModel, features_raw: np.ndarray, targets_m: np.ndarray, rp_id: np.ndarray,
              frame: str, cfg: AdaptConfig | None = None, identify_cfg: IdentifyConfig | None = None) -> Recommendation:
    """Adapt ``model`` and identify the robot on the same samples; recommend the lower CV error.

    The adapted model's CV error is that of its chosen candidate (the lowest of the candidates on
    these folds, so slightly optimistic); ties go to the identified model, which needs no net."""
    cfg = cfg or AdaptConfig()
    icfg = identify_cfg or IdentifyConfig()
    f = np.asarray(features_raw, dtype=np.float64)
    t = np.asarray(targets_m, dtype=np.float64)
    ad = adapt(model, f, t, rp_id, cfg)
    folds = rp_folds(np.asarray(rp_id), cfg.folds, cfg.seed)
    cv = {"adapted": ad.cv_mae_mm[ad.choice],
          "identified": _cv_mae(cv_predictions(_identified_fit(frame, icfg), f, t, folds), t)}
    try:
        ident = IdentifiedLocaliser(calibration_from(identify_robot(f, t, frame, icfg)))
    except IdentificationError as exc:
        log.info("identification failed: %s", exc)
        ident = None
        cv["identified"] = {a: float("inf") for a in ("x", "y", "z")}
    choice = "identified" if mean_mm(cv["identified"]) <= mean_mm(cv["adapted"]) else "adapted"
    log.info("recommend %s (cv MAE adapted %.2f, identified %.2f mm)", choice, mean_mm(cv["adapted"]),
             mean_mm(cv["identified"]))
    return Recommendation(choice, ad, ident, cv)
