"""Online learning: the localiser keeps training while reference points are collected.

``OnlineLearner`` takes samples as they are stored (``add_sample``, a list append under a lock) and,
when a reference point is finished (``reference_point_done``), hands the update to its own worker
thread, so the caller (the collection's control loop) never waits for training. Each update
continues the current model for a few optimiser steps on every sample so far (``fit`` with
``init_model``), writes the model file atomically (a reader never sees half a file) and scores
the model on a fixed held-out set when one is given. Requests that arrive while an update runs are
merged into the next one. ``history`` holds one ``OnlineUpdate`` per update for the curve of
held-out error against samples collected (``plot_history``).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibrationless.features import AXES, ScalingLimits
from calibrationless.model import LocaliserModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OnlineUpdate:
    """One finished update: samples and reference points it saw, held-out MAE (mm, or None), cost."""

    n_samples: int
    n_reference_points: int
    heldout_mae_mm: dict[str, float] | None
    update_ms: float
    steps: int


class OnlineLearner:
    """Updates a localiser in a worker thread as reference points are finished (see module doc).

    ``first_steps``: optimiser steps of the first model (from scratch, once ``min_rps`` reference
    points are in); ``steps``: steps of every later update, continued from the current model at
    learning rate ``lr``. ``heldout``: (features, targets) scored after every update.
    """

    def __init__(
        self,
        recipe: str,
        scaling: ScalingLimits,
        model_path: str | Path | None = None,
        *,
        heldout: tuple[np.ndarray, np.ndarray] | None = None,
        first_steps: int = 300,
        steps: int = 10,
        lr: float = 3e-3,
        min_rps: int = 3,
        seed: int = 0,
        initial_model: LocaliserModel | None = None,
    ) -> None:
        from calibrationless.train.recipes import resolve_recipe

        self.recipe = resolve_recipe(recipe)
        if self.recipe.engine != "torch":
            raise ValueError(f"online learning needs a torch-engine recipe, '{self.recipe.name}' is not")
        self.scaling = scaling
        self.model_path = Path(model_path) if model_path is not None else None
        self.heldout = heldout
        self.first_steps, self.steps, self.lr = int(first_steps), int(steps), float(lr)
        self.min_rps = int(min_rps)
        self.seed = int(seed)
        self.model: LocaliserModel | None = initial_model
        self.history: list[OnlineUpdate] = []
        self.errors: list[str] = []
        self._features: list[np.ndarray] = []
        self._targets: list[np.ndarray] = []
        self._rps: set[int] = set()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending = False
        self._closing = False
        self._busy = False
        self._worker = threading.Thread(target=self._run, name="online-learner", daemon=True)
        self._worker.start()

    # --- called from the collection (cheap, never waits for training) ---

    def add_sample(self, features, target_m, rp_id: int) -> None:
        f = np.asarray(features, dtype=np.float64).reshape(-1)
        t = np.asarray(target_m, dtype=np.float64).reshape(3)
        with self._lock:
            self._features.append(f)
            self._targets.append(t)
            self._rps.add(int(rp_id))

    def reference_point_done(self) -> None:
        """Ask for an update; returns at once (merged with a request already waiting)."""
        with self._wake:
            self._pending = True
            self._wake.notify()

    def close(self, final_update: bool = True, timeout_s: float | None = None) -> None:
        """Run a last update on every sample (if asked), then stop the worker."""
        with self._wake:
            if final_update:
                self._pending = True
            self._closing = True
            self._wake.notify()
        self._worker.join(timeout_s)

    def wait_idle(self, timeout_s: float = 600.0) -> bool:
        """Block until no update is waiting or running (for tests and replays, not the control loop)."""
        deadline = time.monotonic() + timeout_s
        with self._wake:
            while (self._pending or self._busy) and self._worker.is_alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._wake.wait(min(left, 0.05))
        return True

    @property
    def n_samples(self) -> int:
        with self._lock:
            return len(self._targets)

    # --- the worker ---

    def _run(self) -> None:
        while True:
            with self._wake:
                while not self._pending and not self._closing:
                    self._wake.wait()
                if not self._pending and self._closing:
                    return
                self._pending = False
                self._busy = True
                f = np.array(self._features)
                t = np.array(self._targets)
                n_rps = len(self._rps)
            try:
                if n_rps >= self.min_rps and len(t) >= 2:
                    self._update(f, t, n_rps)
            except Exception as exc:  # noqa: BLE001 - a failed update must not end the collection
                log.exception("online update failed")
                self.errors.append(f"{type(exc).__name__}: {exc}")
            finally:
                with self._wake:
                    self._busy = False
                    self._wake.notify_all()

    def _update(self, f: np.ndarray, t: np.ndarray, n_rps: int) -> None:
        from calibrationless.modelfile import save_localiser
        from calibrationless.train.fitting import fit

        t0 = time.perf_counter()
        if self.model is None:
            steps = self.first_steps
            (model,) = fit(self.recipe, f, t, self.scaling, seed=self.seed, epochs=steps)
        else:
            steps = self.steps
            (model,) = fit(self.recipe, f, t, self.scaling, seed=self.seed, epochs=steps, init_model=self.model,
                           lr=self.lr)
        update_ms = (time.perf_counter() - t0) * 1e3
        model.meta = {**model.meta, "online": {"n_samples": int(len(t)), "n_reference_points": int(n_rps),
                                               "updates": len(self.history) + 1}}
        self.model = model
        if self.model_path is not None:
            save_localiser(self.model_path, model)  # atomic: temporary file renamed over the old one
        mae = None
        if self.heldout is not None:
            from calibrationless.runtime import Localiser

            pred = Localiser.from_model(model).predict(self.heldout[0])
            err = np.abs(pred - self.heldout[1]).mean(axis=0) * 1000.0
            mae = {a: float(err[i]) for i, a in enumerate(AXES)}
        self.history.append(OnlineUpdate(int(len(t)), int(n_rps), mae, update_ms, steps))


def update_times_ms(history: list[OnlineUpdate]) -> dict[str, float]:
    """Median and 95th percentile of the continued updates' wall time (the first, from scratch, apart)."""
    later = [u.update_ms for u in history[1:]] or [u.update_ms for u in history]
    if not later:
        return {"median": float("nan"), "p95": float("nan"), "first": float("nan")}
    return {"median": float(np.median(later)), "p95": float(np.percentile(later, 95)),
            "first": float(history[0].update_ms)}


def plot_history(history: list[OnlineUpdate], path: str | Path, batch_mae_mm: dict[str, float] | None = None) -> Path:
    """Held-out MAE per axis against samples collected (PNG); the batch model's MAE as dashed lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    pts = [u for u in history if u.heldout_mae_mm is not None]
    fig, ax = plt.subplots(figsize=(7, 4))
    for a in AXES:
        line = ax.plot([u.n_samples for u in pts], [u.heldout_mae_mm[a] for u in pts], label=f"online {a.upper()}")
        if batch_mae_mm is not None:
            ax.axhline(batch_mae_mm[a], ls="--", lw=1, color=line[0].get_color(), label=f"batch {a.upper()}")
    ax.set_xlabel("samples collected")
    ax.set_ylabel("held-out MAE (mm)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
