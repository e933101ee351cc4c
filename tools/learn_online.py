"""``collect-rp --learn``: the localiser learns while the reference points are collected.

``LearnWhileCollecting`` is an ``on_sample`` observer of ``controller.collect.Collector``: it copies
each stored row's 21 features and target into a ``calibrationless.online.OnlineLearner`` and, when
the reference point changes (and at the end), asks the learner for an update, which runs in the
learner's worker thread; the collection's loop only appends to a list.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from calibrationless.features import FEATURE_NAMES, TARGET_NAMES, ScalingLimits

log = logging.getLogger("collect-rp")

ONLINE_MODEL_FILE = "model.online.json"
ONLINE_PLOT_FILE = "online_mae.png"


class LearnWhileCollecting:
    """Feeds stored samples to an online learner, one update per finished reference point.

    The learner is made at the first sample, from the scaling limits the collection wrote to
    ``folder/meta.json`` (the same limits a batch model of this dataset gets).
    """

    def __init__(self, folder: Path, recipe: str, heldout: Any = None, steps: int = 5, first_steps: int = 300) -> None:
        self.folder = Path(folder)
        self.recipe = recipe
        self.heldout = heldout  # a calibrationless.dataset.Dataset or None
        self.steps = steps
        self.first_steps = first_steps
        self.learner = None
        self._rp: int | None = None

    def _start(self) -> None:
        from calibrationless.online import OnlineLearner

        meta = json.loads((self.folder / "meta.json").read_text())
        scaling = ScalingLimits.from_dict(meta["scaling"])
        held = None if self.heldout is None else (self.heldout.features, self.heldout.targets_m)
        self.learner = OnlineLearner(self.recipe, scaling, self.folder / ONLINE_MODEL_FILE, heldout=held,
                                     steps=self.steps, first_steps=self.first_steps)

    def __call__(self, sample) -> None:
        if self.learner is None:
            self._start()
        row = sample.row
        rp = int(row["rp_id"])
        if self._rp is not None and rp != self._rp:
            self.learner.reference_point_done()
        self._rp = rp
        self.learner.add_sample([row[n] for n in FEATURE_NAMES], [row[n] for n in TARGET_NAMES], rp)

    def close(self) -> dict:
        """The last update on every sample; figures for the summary."""
        if self.learner is None:
            return {}
        from calibrationless.online import plot_history, update_times_ms

        self.learner.close(final_update=True)
        hist = self.learner.history
        out: dict = {"updates": len(hist), "model_file": str(self.folder / ONLINE_MODEL_FILE),
                     "update_ms": update_times_ms(hist), "errors": list(self.learner.errors)}
        if hist and hist[-1].heldout_mae_mm is not None:
            out["final_mae_mm"] = hist[-1].heldout_mae_mm
            try:
                out["plot"] = str(plot_history(hist, self.folder / ONLINE_PLOT_FILE))
            except ModuleNotFoundError:
                log.info("no matplotlib: the online MAE curve is not drawn")
        return out


def describe(figures: dict) -> str:
    if not figures:
        return "no samples"
    u = figures["update_ms"]
    text = f"{figures['updates']} updates (median {u['median']:.0f} ms, p95 {u['p95']:.0f} ms)"
    if "final_mae_mm" in figures:
        text += ", held-out MAE " + "/".join(f"{v:.1f}" for v in figures["final_mae_mm"].values()) + " mm"
    if figures["errors"]:
        text += f", {len(figures['errors'])} failed: {figures['errors'][0]}"
    return text + f"; model {figures['model_file']}"


def chain(*observers):
    """One ``on_sample`` callback calling every given observer that is not None."""
    live = [o for o in observers if o is not None]
    if not live:
        return None

    def call(sample) -> None:
        for o in live:
            o(sample)

    return call


