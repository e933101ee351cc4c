"""Small synthetic data and hand-made models for the runtime, model-file, ONNX, reachability,
command-line and report tests."""

from __future__ import annotations

import math

import numpy as np

from calibrationless.dataset import Dataset
from calibrationless.features import PRESETS, ScalingLimits
from calibrationless.model import LocaliserModel, MLPHead

SCALING = PRESETS["paper"]
# the synthetic robot's workspace, in metres (inside the paper's Table I target limits)
BOX_MIN_M = np.array([0.20, -0.40, -0.90])
BOX_MAX_M = np.array([0.50, 0.10, -0.50])


def synthetic_dataset(n: int = 240, n_rp: int = 24, seed: int = 0, reachable_centre=None) -> Dataset:
    """Stereo-like features of targets in a box: image positions from a pinhole-like projection,
    disparity and box size shrinking with depth, a few joints moving the image. Learnable and smooth."""
    rng = np.random.default_rng(seed)
    rp_targets = rng.uniform(BOX_MIN_M, BOX_MAX_M, size=(n_rp, 3))
    rp = np.concatenate([np.arange(n_rp), rng.integers(0, n_rp, n - n_rp)])
    t = rp_targets[rp]
    depth = t[:, 0] + 0.3
    version = rng.uniform(-8.0, 8.0, n)
    neck_pitch = rng.uniform(-20.0, 0.0, n)
    torso_yaw = rng.uniform(-5.0, 5.0, n)
    f = np.zeros((n, 21))
    for k, sign in ((0, 1.0), (6, -1.0)):
        cx = 320 + 260 * (t[:, 1] + 0.15 + sign * 0.034) / depth - 6.0 * version - 4.0 * torso_yaw
        cy = 240 - 200 * (t[:, 2] + 0.7) / depth + 5.0 * neck_pitch + 40
        w = 30.0 / depth
        h = 24.0 / depth
        f[:, k] = cx
        f[:, k + 1] = cy
        f[:, k + 2] = cx - w / 2
        f[:, k + 3] = cy - h / 2
        f[:, k + 4] = w
        f[:, k + 5] = h
    f[:, 12] = neck_pitch
    f[:, 16] = version
    f[:, 18] = torso_yaw
    f[:, 20] = 20.0
    f[:, :12] += rng.normal(0.0, 0.3, size=(n, 12))
    reach = np.full(n, math.nan)
    if reachable_centre is not None:
        reach = (np.linalg.norm(t - np.asarray(reachable_centre), axis=1) < 0.60).astype(float)
    return Dataset(
        features=f,
        targets_m=t,
        rp_id=rp.astype(np.int64),
        sample_id=np.arange(n, dtype=np.int64),
        t_s=np.arange(n, dtype=float) * 0.1,
        reachable=reach,
        meta={"frame": "root", "source": "synthetic"},
        source="synthetic",
    )


def random_head(rng, axes, sizes, acts) -> MLPHead:
    ws = [rng.normal(size=(a, b)) * 0.5 for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
    bs = [rng.normal(size=b) * 0.1 for b in sizes[1:]]
    return MLPHead(tuple(axes), ws, bs, list(acts))


def paper_like_model(seed: int = 0, members: int = 1, scaling: ScalingLimits = SCALING,
                     transform: str = "scaled21", n_in: int = 21) -> LocaliserModel:
    """Per-axis 21-10-1 sigmoid/linear heads (axes stored out of order on purpose)."""
    rng = np.random.default_rng(seed)
    mem = [[random_head(rng, [a], [n_in, 10, 1], ["sigmoid", "linear"]) for a in (2, 0, 1)] for _ in range(members)]
    return LocaliserModel(members=mem, scaling=scaling, input_transform=transform,
                          recipe={"name": "hand-made"}, data_fingerprint="0" * 64, meta={"note": "random weights"})


def mixed_model(seed: int = 0) -> LocaliserModel:
    """Two members of different shapes and activations, one with a head covering two axes."""
    rng = np.random.default_rng(seed)
    m0 = [random_head(rng, [0, 1], [21, 8, 2], ["tanh", "linear"]),
          random_head(rng, [2], [21, 5, 5, 1], ["relu", "silu", "tanh"])]
    m1 = [random_head(rng, [0, 1, 2], [21, 16, 3], ["sigmoid", "softplus"])]
    m2 = [random_head(rng, [0, 1, 2], [21, 16, 3], ["sigmoid", "linear"])]
    return LocaliserModel(members=[m0, m1, m2], scaling=SCALING, recipe={"name": "mixed"})


def reference_members(model: LocaliserModel, features: np.ndarray) -> np.ndarray:
    """Plain evaluation from the heads: (N, members, 3) metres."""
    from calibrationless.transforms import apply_transform

    x = apply_transform(model.input_transform, features, model.scaling)
    out = []
    for m in model.members:
        y = np.zeros((x.shape[0], 3))
        for h in m:
            y[:, list(h.axes)] = h.forward(x)
        out.append(model.scaling.unscale_targets(y))
    return np.stack(out, axis=1)


def inside_features(n: int, seed: int = 1, scaling: ScalingLimits = SCALING) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(np.array(scaling.feature_min), np.array(scaling.feature_max), size=(n, 21))


def replay_collection(learner, ds: Dataset, rps) -> None:
    """Feed ``learner`` the samples of each reference point in ``rps`` in turn, as a collection would,
    waiting for each update."""
    for rp in rps:
        for i in np.flatnonzero(ds.rp_id == rp):
            learner.add_sample(ds.features[i], ds.targets_m[i], rp)
        learner.reference_point_done()
        assert learner.wait_idle(120.0)
