"""Predicting with a trained localiser: per member, the ensemble mean and spread, and torch's answer.

The numpy path (``predict``, ``predict_members``) is the deployed computation; ``predict_torch`` is the
same model evaluated by torch, to check the two agree.
"""

from __future__ import annotations

import numpy as np

from calibrationless.model import LocaliserModel
from calibrationless.transforms import apply_transform


def predict_members(model: LocaliserModel, features_raw: np.ndarray) -> np.ndarray:
    """Per-member predictions in metres, shape (n_members, N, 3) (numpy, from the heads)."""
    X = apply_transform(model.input_transform, features_raw, model.scaling)
    out = np.empty((len(model.members), X.shape[0], 3))
    for m, heads in enumerate(model.members):
        scaled = np.empty((X.shape[0], 3))
        for h in heads:
            scaled[:, list(h.axes)] = h.forward(X)
        out[m] = model.scaling.unscale_targets(scaled)
    return out


def predict(model: LocaliserModel, features_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ensemble mean and standard deviation across members, metres, each (N, 3)."""
    p = predict_members(model, features_raw)
    return p.mean(axis=0), (p.std(axis=0, ddof=1) if p.shape[0] > 1 else np.zeros(p.shape[1:]))


def predict_torch(model: LocaliserModel, features_raw: np.ndarray) -> np.ndarray:
    """The model's estimate (N, 3) in metres computed by torch (``BatchedMLP``), member mean."""
    import torch

    from calibrationless.nets import BatchedMLP

    X = apply_transform(model.input_transform, features_raw, model.scaling)
    xt = torch.as_tensor(X, dtype=torch.float64)
    acc = np.zeros((X.shape[0], 3))
    with torch.no_grad():
        for heads in model.members:
            scaled = np.empty((X.shape[0], 3))
            for h in heads:
                net = BatchedMLP.from_heads([h])
                scaled[:, list(h.axes)] = net(xt)[0].numpy()
            acc += scaled
    return model.scaling.unscale_targets(acc / len(model.members))
