"""Training the localiser: the paper's recipe exactly, and better recipes.

``recipes`` (what to train), ``online`` (the paper's exact per-sample engine, numpy), ``torch_trainer`` (the
better recipes' full-batch engine), ``fitting`` (``fit``: one recipe on a dataset), ``predict`` and ``sweep``
(the paper's Fig. 4). The metrics live in ``calibrationless.evaluate``; they are re-exported here for old callers.
"""

from __future__ import annotations

from calibrationless.evaluate import coverage, mae_mm
from calibrationless.train.fitting import _check_xy, data_fingerprint, fit
from calibrationless.train.online import (
    _CHUNK_UNITS,
    _net_rng,
    _online_chunked,
    _online_core,
    _order_rng,
    _pybrain_init,
    train_online_backprop,
)
from calibrationless.train.predict import predict, predict_members, predict_torch
from calibrationless.train.recipes import (
    BEST,
    OFFLINE_CHOICES,
    PAPER,
    PAPER_SIGMOID_OUT,
    RECIPES,
    Recipe,
    resolve_recipe,
)
from calibrationless.train.sweep import hidden_sweep
from calibrationless.train.torch_trainer import _torch_threads, _train_torch

__all__ = [
    "BEST",
    "OFFLINE_CHOICES",
    "PAPER",
    "PAPER_SIGMOID_OUT",
    "RECIPES",
    "_CHUNK_UNITS",
    "Recipe",
    "_check_xy",
    "_net_rng",
    "_online_chunked",
    "_online_core",
    "_order_rng",
    "_pybrain_init",
    "_torch_threads",
    "_train_torch",
    "coverage",
    "data_fingerprint",
    "fit",
    "hidden_sweep",
    "mae_mm",
    "predict",
    "predict_members",
    "predict_torch",
    "resolve_recipe",
    "train_online_backprop",
]
