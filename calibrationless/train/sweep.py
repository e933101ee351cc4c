"""The paper's Fig. 4: test error on one axis against the hidden-layer size, by the exact online engine.

All sizes and runs train side by side in a few engine calls, every network seeing the same sample orders.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from calibrationless.features import AXES, ScalingLimits
from calibrationless.model import MLPHead
from calibrationless.train.fitting import _check_xy
from calibrationless.train.online import _net_rng, _online_chunked, _pybrain_init
from calibrationless.train.recipes import PAPER
from calibrationless.transforms import apply_transform


def hidden_sweep(
    features_raw: np.ndarray,
    targets_m: np.ndarray,
    scaling: ScalingLimits,
    split,
    sizes: Sequence[int] = range(1, 31),
    runs: int = 10,
    axis: int = 0,
    epochs: int = 500,
    seed: int = 0,
    input_transform: str = "scaled21",
    progress: bool = False,
) -> dict:
    """The paper's Fig. 4: test MAE (mm) on one axis against the hidden-layer size.

    All ``len(sizes) * runs`` networks train side by side in a few online-backprop calls (paper's
    rule, lr 0.35, momentum 0.1, PyBrain init), every one seeing the same sample orders.
    ``split`` is a ``calibrationless.dataset.Split``.
    """
    f, t = _check_xy(features_raw, targets_m, len(scaling.feature_names))
    sizes = [int(s) for s in sizes]
    if not sizes or min(sizes) < 1:
        raise ValueError("hidden_sweep: sizes must be positive integers")
    if axis not in (0, 1, 2):
        raise ValueError("hidden_sweep: axis must be 0, 1 or 2")
    X = apply_transform(input_transform, f, scaling)
    T = scaling.scale_targets(t)
    tr, te = np.asarray(split.train), np.asarray(split.test)
    d = X.shape[1]
    hs, inits = [], []
    for s in sizes:
        for r in range(runs):
            hs.append(s)
            inits.append(_pybrain_init(_net_rng(seed, r, 1000 + s), d, s, "pybrain"))
    t0 = time.perf_counter()
    trained = _online_chunked(
        X[tr],
        np.repeat(T[tr, axis : axis + 1], len(hs), axis=1),
        hs,
        inits,
        output_sigmoid=False,
        seed=seed,
        epochs=epochs,
        lr=PAPER.lr,
        momentum=PAPER.momentum,
        progress=progress,
    )
    lo, hi = scaling.target_min_m[axis], scaling.target_max_m[axis]
    per_size: dict[int, list[float]] = {s: [] for s in sizes}
    for s, (w1, b1, w2, b2) in zip(hs, trained, strict=True):
        head = MLPHead(axes=(axis,), weights=[w1, w2], biases=[b1, b2], activations=["sigmoid", "linear"])
        pred_m = (head.forward(X[te])[:, 0] + 1.0) * 0.5 * (hi - lo) + lo
        per_size[s].append(float(np.mean(np.abs(pred_m - t[te, axis])) * 1000.0))
    res = {
        "axis": AXES[axis],
        "sizes": sizes,
        "runs": runs,
        "epochs": epochs,
        "split": getattr(split, "kind", "?"),
        "split_seed": int(getattr(split, "seed", -1)),
        "n_train": int(tr.size),
        "n_test": int(te.size),
        "mean_mm": [float(np.mean(per_size[s])) for s in sizes],
        "min_mm": [float(np.min(per_size[s])) for s in sizes],
        "max_mm": [float(np.max(per_size[s])) for s in sizes],
        "per_run_mm": [per_size[s] for s in sizes],
        "train_seconds": time.perf_counter() - t0,
    }
    return res
