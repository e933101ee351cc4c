"""Fitting a localiser: one recipe on raw features and targets, one ``LocaliserModel`` per run.

Scales inputs and targets, dispatches to the recipe's engine (the exact online engine or the torch
trainer) and records recipe, seed, run and the training data's fingerprint in the model.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import time

import numpy as np

from calibrationless.features import ScalingLimits
from calibrationless.model import LocaliserModel, MLPHead
from calibrationless.train.online import train_online_backprop
from calibrationless.train.recipes import Recipe, resolve_recipe
from calibrationless.train.torch_trainer import _train_torch
from calibrationless.transforms import apply_transform

log = logging.getLogger(__name__)


def data_fingerprint(features_raw: np.ndarray, targets_m: np.ndarray) -> str:
    """SHA-256 of the training arrays, as ``Dataset.fingerprint()``."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(features_raw, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(targets_m, dtype="<f8").tobytes())
    return h.hexdigest()


def _check_xy(features_raw: np.ndarray, targets_m: np.ndarray, n_features: int = 21) -> tuple[np.ndarray, np.ndarray]:
    """The training arrays, checked: ``n_features`` columns (the scaling's feature set), 3 target axes."""
    f = np.asarray(features_raw, dtype=np.float64)
    t = np.asarray(targets_m, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != n_features:
        raise ValueError(f"fit: features must have shape (N, {n_features}), got {f.shape}")
    if t.shape != (f.shape[0], 3):
        raise ValueError(f"fit: targets must have shape ({f.shape[0]}, 3), got {t.shape}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(t))):
        raise ValueError("fit: features or targets contain NaN or infinite values")
    if f.shape[0] < 2:
        raise ValueError("fit: need at least 2 training samples")
    return f, t


def fit(
    recipe: Recipe | str,
    features_raw: np.ndarray,
    targets_m: np.ndarray,
    scaling: ScalingLimits,
    seed: int,
    runs: int = 1,
    progress: bool = False,
    epochs: int | None = None,
    init_model: LocaliserModel | None = None,
    lr: float | None = None,
) -> list[LocaliserModel]:
    """Train ``runs`` models (run r uses seed stream (seed, r)); one ``LocaliserModel`` per run.

    ``init_model``: continue training that model (same recipe, torch engine, one run) on these
    samples instead of starting afresh, with learning rate ``lr`` (default: the recipe's)."""
    rec = resolve_recipe(recipe)
    if lr is not None:
        rec = dataclasses.replace(rec, lr=float(lr), lr_final=min(rec.lr_final, float(lr)))
    if init_model is not None and (rec.engine != "torch" or runs != 1):
        raise ValueError(f"recipe {rec.name}: continuing from a model needs the torch engine and one run")
    f, t = _check_xy(features_raw, targets_m, len(scaling.feature_names))
    if runs < 1:
        raise ValueError("fit: runs must be >= 1")
    n_epochs = rec.epochs if epochs is None else int(epochs)
    X = apply_transform(rec.input_transform, f, scaling)
    T = scaling.scale_targets(t)
    fp = data_fingerprint(f, t)
    t0 = time.perf_counter()
    if rec.engine == "online":
        sig = rec.output_activation == "sigmoid"
        heads = train_online_backprop(
            X,
            (T + 1.0) / 2.0 if sig else T,
            hidden=rec.hidden[0],
            output_activation=rec.output_activation,
            runs=runs,
            seed=seed,
            epochs=n_epochs,
            lr=rec.lr,
            momentum=rec.momentum,
            init=rec.init,
            progress=progress,
        )
        if sig:
            # back from [0, 1] to the [-1, 1] target scaling: y -> 2 y - 1, exactly, as a last layer
            heads = [
                MLPHead(
                    axes=h.axes,
                    weights=[*h.weights, np.array([[2.0]])],
                    biases=[*h.biases, np.array([-1.0])],
                    activations=[*h.activations, "linear"],
                )
                for h in heads
            ]
        per_model = [[heads[r * 3 : (r + 1) * 3]] for r in range(runs)]
    elif rec.engine == "torch":
        init_heads = None
        if init_model is not None:
            if init_model.input_transform != rec.input_transform:
                raise ValueError(f"recipe {rec.name}: the model to continue uses input transform "
                                 f"'{init_model.input_transform}', the recipe '{rec.input_transform}'")
            init_heads = [h for member in init_model.members for h in member]
        per_model = _train_torch(rec, X, T, runs, seed, n_epochs, progress, init_heads)
    else:
        raise ValueError(f"recipe {rec.name}: unknown engine '{rec.engine}'")
    train_s = time.perf_counter() - t0
    recipe_dict = {**rec.to_dict(), "epochs": n_epochs}
    models = []
    for r, members in enumerate(per_model):
        models.append(
            LocaliserModel(
                members=members,
                scaling=scaling,
                input_transform=rec.input_transform,
                recipe={**recipe_dict, "seed": int(seed), "run": r},
                data_fingerprint=fp,
                meta={"n_train": int(f.shape[0]), "train_seconds_all_runs": train_s, "runs_trained_together": runs},
            )
        )
    log.info("recipe %s: %d run(s) trained in %.1f s", rec.name, runs, train_s)
    return models
