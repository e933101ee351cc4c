"""A small per-robot correction of a frozen pretrained localiser: an offset and gain on every network
input (a joint's zero error, a camera's principal point and focal length) and an affine map of the
output (the label frame), fitted by torch and folded into the weights."""

from __future__ import annotations

import dataclasses

import numpy as np

from calibrationless.model import LocaliserModel, MLPHead
from calibrationless.transforms import apply_transform


def _fold(head: MLPHead, offset: np.ndarray, log_gain: np.ndarray, out_map: np.ndarray,
          out_offset: np.ndarray) -> MLPHead:
    """The head reading ``x * exp(log_gain) + offset`` and writing ``y @ out_map + out_offset`` (its own
    axes' block of ``out_map``: a head of all three axes takes the whole map, one of one axis its gain)."""
    w, b = [np.array(v, dtype=np.float64) for v in head.weights], [np.array(v, dtype=np.float64) for v in head.biases]
    b[0] = b[0] + offset @ w[0]
    w[0] = w[0] * np.exp(log_gain)[:, None]
    cols = list(head.axes)
    m = out_map[np.ix_(cols, cols)]
    w[-1] = w[-1] @ m
    b[-1] = b[-1] @ m + out_offset[cols]
    return dataclasses.replace(head, weights=w, biases=b)


def correct_inputs(model: LocaliserModel, features_raw: np.ndarray, targets_m: np.ndarray, penalty: float = 1e-2,
                   steps: int = 300, lr: float = 1e-2, seed: int = 0) -> LocaliserModel:
    """Fit one input offset and gain per network input and one output offset and gain per axis (shared
    by every member), squared error in the scaled target units plus ``penalty`` times their squared
    size; the pretrained weights stay as they are. Returns the corrected model (plain heads)."""
    import torch

    from calibrationless.nets import torch_activation
    from calibrationless.train import _torch_threads

    if any(h.activations[-1] != "linear" for m in model.members for h in m):
        raise ValueError("an output correction needs linear output layers")
    _torch_threads()
    torch.manual_seed(seed)
    X = apply_transform(model.input_transform, np.asarray(features_raw, dtype=np.float64), model.scaling)
    T = model.scaling.scale_targets(np.asarray(targets_m, dtype=np.float64))
    d = X.shape[1]
    # inputs whose first-layer weights are all zero are pinned (still joints): no correction there
    live = np.any(np.stack([h.weights[0] for m in model.members for h in m]) != 0.0, axis=(0, 2))
    xt = torch.as_tensor(X, dtype=torch.float64)
    tt = torch.as_tensor(T, dtype=torch.float64)
    mask = torch.as_tensor(live.astype(np.float64))
    offset = torch.zeros(d, dtype=torch.float64, requires_grad=True)
    log_gain = torch.zeros(d, dtype=torch.float64, requires_grad=True)
    # the output map mixes axes only when every head writes all three (a rotation of the label frame)
    full = all(len(h.axes) == 3 for m in model.members for h in m)
    out_delta = torch.zeros((3, 3), dtype=torch.float64, requires_grad=True)  # out_map = I + delta
    out_mask = torch.ones((3, 3), dtype=torch.float64) if full else torch.eye(3, dtype=torch.float64)
    out_offset = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    heads = [(h, [torch.as_tensor(w, dtype=torch.float64) for w in h.weights],
              [torch.as_tensor(b, dtype=torch.float64) for b in h.biases]) for m in model.members for h in m]
    n_members = len(model.members)

    def predict() -> torch.Tensor:
        x = xt * torch.exp(log_gain * mask) + offset * mask
        y = torch.zeros((xt.shape[0], 3), dtype=torch.float64)
        for h, ws, bs in heads:
            z = x
            for w, b, a in zip(ws, bs, h.activations, strict=True):
                z = torch_activation(a, z @ w + b)
            y[:, list(h.axes)] = y[:, list(h.axes)] + z / n_members
        return y @ (torch.eye(3, dtype=torch.float64) + out_delta * out_mask) + out_offset

    params = [offset, log_gain, out_delta, out_offset]
    opt = torch.optim.Adam(params, lr=lr)
    for _ in range(steps):
        opt.zero_grad(set_to_none=True)
        loss = (predict() - tt).pow(2).mean() + penalty * sum(p.pow(2).sum() for p in params) / (2 * d + 12)
        loss.backward()
        opt.step()
    vals = [p.detach().numpy().copy() for p in params]
    off, lg = vals[0] * live, vals[1] * live
    out_map = np.eye(3) + vals[2] * out_mask.numpy()
    members = [[_fold(h, off, lg, out_map, vals[3]) for h in m] for m in model.members]
    return dataclasses.replace(model, members=members, calibration=None, meta=dict(model.meta))
