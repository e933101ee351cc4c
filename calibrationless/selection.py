"""Honest selection: choosing a recipe inside a split's training reference points, never on its test set.

More in ``docs/modules.md`` (section ``calibrationless.selection``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from calibrationless.features import AXES
from calibrationless.uncertainty import TrainingFolds, heldout_errors

log = logging.getLogger(__name__)


@dataclass
class Selection:
    """The chosen recipe, every candidate's inner-CV score, and the winner's held-out errors."""

    recipe: str
    scores_mm: dict[str, dict[str, float]]  # candidate -> inner-CV MAE per axis
    err_m: np.ndarray  # (N_train, 3), each predicted without its reference point
    spread_m: np.ndarray | None
    protocol: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"recipe": self.recipe, "inner_cv_mae_mm": self.scores_mm, **self.protocol}


def select_recipe(
    candidates: Sequence[str],
    data: TrainingFolds,
    epochs_for: Callable[[str], int | None] | None = None,
) -> Selection:
    """The candidate with the lowest worst-axis inner-CV MAE (ties: the earlier candidate);
    ``epochs_for(name)`` the training steps of each candidate (None: the recipe's own)."""
    if not candidates:
        raise ValueError("select_recipe: no candidate recipes")
    t0 = time.perf_counter()
    scores: dict[str, dict[str, float]] = {}
    held: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}
    for name in candidates:
        epochs = epochs_for(name) if epochs_for is not None else None
        err, spread = heldout_errors(name, data, epochs)
        held[name] = (err, spread)
        mae = np.abs(err).mean(axis=0) * 1000.0
        scores[name] = {a: float(mae[i]) for i, a in enumerate(AXES)}
        log.info("inner CV %s: MAE %s mm", name, np.round(mae, 1))
    winner = min(candidates, key=lambda n: max(scores[n].values()))
    err, spread = held[winner]
    protocol = {
        "protocol": f"{data.folds}-fold cross-validation over the training reference points (nested in the split)",
        "criterion": "lowest worst-axis MAE on the held-out folds",
        "candidates": list(candidates),
        "folds": int(data.folds),
        "n_train": int(len(data.targets_m)),
        "n_reference_points": int(np.unique(data.rp_id).size),
        "seconds": time.perf_counter() - t0,
    }
    return Selection(recipe=winner, scores_mm=scores, err_m=err, spread_m=spread, protocol=protocol)
