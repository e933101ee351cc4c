"""Online learning: the localiser keeps training while reference points are collected.

``OnlineLearner`` takes samples as they are stored (``add_sample``, a list append under a lock) and,
when a reference point is finished (``reference_point_done``), hands the update to its own worker
thread, so the caller (the collection's control loop) never waits for training. Each update
continues the current model (``fit`` with ``init_model``) for a bounded budget: ``steps`` optimiser
steps on at most ``batch_rows`` samples, the newest reference point's and a fresh uniform draw of the
earlier ones (rehearsal: the model keeps what it learnt, and an update costs the same at sample 100
and at sample 10,000). When the collection ends (``close``) a consolidation continues the model on
every sample for ``final_steps`` steps of the recipe's own learning-rate schedule, what a batch fit
does from scratch at a fraction of its steps. Every update writes the model file atomically (a
reader never sees half a file) and scores the model on a fixed held-out set when one is given.
Requests that arrive while an update runs are merged into the next one. ``history`` holds one
``OnlineUpdate`` per update for the curve of held-out error against samples collected (``plot_history``).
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
    """One finished update: samples and reference points it saw, held-out MAE (mm, or None), cost; ``kind``:
    "first" (from scratch), "update" (continued, bounded), "consolidation" (when the collection ended);
    ``rows``: the samples its steps trained on."""

    n_samples: int
    n_reference_points: int
    heldout_mae_mm: dict[str, float] | None
    update_ms: float
    steps: int
    kind: str = "update"
    rows: int = 0
    cpu_ms: float = float("nan")  # the worker thread's CPU time (torch trains on one thread): the load-free cost


class OnlineLearner:
    """Updates a localiser in a worker thread as reference points are finished (see module doc).

    ``first_steps``: optimiser steps of the first model (from scratch, once ``min_rps`` reference
    points are in); ``steps``: steps of every later update, continued from the current model at
    learning rate ``lr``, each on at most ``batch_rows`` samples (None: every sample);
    ``final_steps``: the consolidation's steps when the collection ends (default a quarter of the
    recipe's), from the recipe's learning rate. ``heldout``: (features, targets) scored after every update.
    """

    def __init__(
        self,
        recipe: str,
        scaling: ScalingLimits,
        model_path: str | Path | None = None,
        *,
        heldout: tuple[np.ndarray, np.ndarray] | None = None,
        first_steps: int = 300,
        steps: int = 5,
        lr: float = 3e-3,
        min_rps: int = 3,
        seed: int = 0,
        initial_model: LocaliserModel | None = None,
        batch_rows: int | None = 128,
        final_steps: int | None = None,
    ) -> None:
        from calibrationless.train.recipes import resolve_recipe

        self.recipe = resolve_recipe(recipe)
        if self.recipe.engine != "torch":
            raise ValueError(f"online learning needs a torch-engine recipe, '{self.recipe.name}' is not")
        self.scaling = scaling
        self.model_path = Path(model_path) if model_path is not None else None
        self.heldout = heldout
        self.first_steps, self.steps, self.lr = int(first_steps), int(steps), float(lr)
        self.batch_rows = None if batch_rows is None else int(batch_rows)
        self.final_steps = max(1, self.recipe.epochs // 4) if final_steps is None else int(final_steps)
        if self.batch_rows is not None and self.batch_rows < 1 or self.final_steps < 0 or self.steps < 1:
            raise ValueError("OnlineLearner: batch_rows >= 1 (or None), steps >= 1 and final_steps >= 0 required")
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
        self._consolidate = False
        self._busy = False
        self._n_trained = 0  # samples there were at the last update (the later ones are new to the model)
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
        """Consolidate the model on every sample (if asked: ``final_steps`` steps), then stop the worker."""
        with self._wake:
            if final_update:
                self._pending = True
                self._consolidate = self.final_steps > 0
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
                final = self._consolidate and self._closing
                f = np.array(self._features)
                t = np.array(self._targets)
                n_rps = len(self._rps)
            try:
                if n_rps >= self.min_rps and len(t) >= 2:
                    self._update(f, t, n_rps, final)
            except Exception as exc:  # noqa: BLE001 - a failed update must not end the collection
                log.exception("online update failed")
                self.errors.append(f"{type(exc).__name__}: {exc}")
            finally:
                with self._wake:
                    self._busy = False
                    self._wake.notify_all()

    def rehearsal_rows(self, n_samples: int, n_new: int, update: int) -> np.ndarray:
        """The samples an update trains on: the ``n_new`` newest, and the earlier ones drawn uniformly
        (without replacement, seeded by the update's number) up to ``batch_rows`` in all."""
        if self.batch_rows is None or n_samples <= self.batch_rows:
            return np.arange(n_samples)
        new = np.arange(max(0, n_samples - n_new), n_samples)[-self.batch_rows:]
        rng = np.random.default_rng([self.seed, int(update), 0x4E4])
        old = rng.choice(n_samples - new.size, size=self.batch_rows - new.size, replace=False)
        return np.sort(np.concatenate([old, new]))

    def _update(self, f: np.ndarray, t: np.ndarray, n_rps: int, final: bool = False) -> None:
        from calibrationless.modelfile import save_localiser
        from calibrationless.train.fitting import fit

        t0, c0 = time.perf_counter(), time.thread_time()
        rows = len(t)
        if self.model is None:
            kind, steps = "first", self.first_steps
            (model,) = fit(self.recipe, f, t, self.scaling, seed=self.seed, epochs=steps)
        elif final:
            # the recipe's schedule (its learning rate, cosine-decayed) over every sample, from the current model
            kind, steps = "consolidation", self.final_steps
            (model,) = fit(self.recipe, f, t, self.scaling, seed=self.seed, epochs=steps, init_model=self.model)
        else:
            kind, steps = "update", self.steps
            idx = self.rehearsal_rows(len(t), len(t) - self._n_trained, len(self.history))
            rows = int(idx.size)
            (model,) = fit(self.recipe, f[idx], t[idx], self.scaling, seed=self.seed + len(self.history),
                           epochs=steps, init_model=self.model, lr=self.lr)
        update_ms, cpu_ms = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
        self._n_trained = len(t)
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
        self.history.append(OnlineUpdate(int(len(t)), int(n_rps), mae, update_ms, steps, kind, rows, cpu_ms))


def update_times_ms(history: list[OnlineUpdate]) -> dict[str, float]:
    """Median and 95th percentile of the continued updates' wall time (the first, from scratch, and the
    consolidation after the collection apart)."""
    kept = [u for u in history if u.kind == "update"] or list(history)
    if not kept:
        return {"median": float("nan"), "p95": float("nan"), "first": float("nan")}
    later = [u.update_ms for u in kept]
    cpu = [u.cpu_ms for u in kept]
    out = {"median": float(np.median(later)), "p95": float(np.percentile(later, 95)),
           "first": float(history[0].update_ms), "cpu_median": float(np.median(cpu)),
           "cpu_p95": float(np.percentile(cpu, 95))}
    final = [u.update_ms for u in history if u.kind == "consolidation"]
    if final:
        out["consolidation"] = float(final[-1])
    return out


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
