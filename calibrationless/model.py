"""The learned localiser as plain numpy data: ensembles of small MLP heads over the scaled features.

This is the hand-over between training (torch) and the runtime (numpy only): training produces a
``LocaliserModel``; ``calibrationless.runtime`` saves, loads and evaluates it without torch.
Each ensemble member is a list of heads that together cover the three target axes (the paper's
recipe: three 21-10-1 heads, one per axis; a multi-output recipe: one head for all three).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibrationless.features import ScalingLimits

ACTIVATIONS = ("linear", "sigmoid", "tanh", "relu", "silu", "softplus")


def activate(name: str, x: np.ndarray) -> np.ndarray:
    if name == "linear":
        return x
    if name == "sigmoid":
        return 1.0 / (1.0 + np.exp(-x))
    if name == "tanh":
        return np.tanh(x)
    if name == "relu":
        return np.maximum(x, 0.0)
    if name == "silu":
        return x / (1.0 + np.exp(-x))
    if name == "softplus":
        return np.logaddexp(0.0, x)
    raise ValueError(f"unknown activation '{name}' (known: {', '.join(ACTIVATIONS)})")


@dataclass
class MLPHead:
    """A fully connected network: ``x @ W_k + b_k`` then ``activations[k]``, layer by layer."""

    axes: tuple[int, ...]  # which target axes (0 x, 1 y, 2 z) the outputs are, in order
    weights: list[np.ndarray]  # W_k with shape (n_in, n_out)
    biases: list[np.ndarray]  # b_k with shape (n_out,)
    activations: list[str]

    def __post_init__(self) -> None:
        if not (len(self.weights) == len(self.biases) == len(self.activations)):
            raise ValueError("MLPHead: weights, biases and activations must have one entry per layer")
        for a in self.activations:
            if a not in ACTIVATIONS:
                raise ValueError(f"MLPHead: unknown activation '{a}'")
        if self.weights[-1].shape[1] != len(self.axes):
            raise ValueError("MLPHead: last layer width must equal the number of axes")

    def forward(self, x: np.ndarray) -> np.ndarray:
        h = x
        for w, b, a in zip(self.weights, self.biases, self.activations, strict=True):
            h = activate(a, h @ w + b)
        return h


@dataclass
class LocaliserModel:
    """Everything needed to go from 21 raw features to metres (and an uncertainty for ensembles)."""

    members: list[list[MLPHead]]
    scaling: ScalingLimits
    input_transform: str = "scaled21"  # name in calibrationless.transforms.INPUT_TRANSFORMS
    recipe: dict = field(default_factory=dict)
    data_fingerprint: str = ""
    meta: dict = field(default_factory=dict)  # robot profile, dataset source, metrics, ...

    def __post_init__(self) -> None:
        if not self.members:
            raise ValueError("LocaliserModel: at least one member")
        for m in self.members:
            covered = sorted(a for h in m for a in h.axes)
            if covered != [0, 1, 2]:
                raise ValueError(f"LocaliserModel: a member's heads cover axes {covered}, need [0, 1, 2]")
