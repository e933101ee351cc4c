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
class SigmaCalibration:
    """How the ensemble spread becomes a calibrated per-axis sigma, and sigma a 3-D radius.

    ``sigma_a = sqrt((scale_a * spread_a)^2 + floor_a^2)`` per axis a (``spread``: the sample standard
    deviation over members, zero for a single network, which then gets the floor alone), and
    ``radius = radius_factor * |sigma|``, the sphere that held ``radius_level`` of the errors.
    ``fitted_on`` records the data the factors were fitted on (held-out reference-point folds of
    the training set) and the coverage they gave there.
    """

    scale: np.ndarray  # (3,), dimensionless
    floor_m: np.ndarray  # (3,), metres
    radius_factor: float
    radius_level: float = 0.95
    method: str = "rp-fold-cv variance scaling"
    fitted_on: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.scale = np.asarray(self.scale, dtype=np.float64).reshape(3)
        self.floor_m = np.asarray(self.floor_m, dtype=np.float64).reshape(3)
        if np.any(self.scale < 0) or np.any(self.floor_m < 0) or not self.radius_factor > 0:
            raise ValueError("SigmaCalibration: scale and floor must be >= 0, radius_factor > 0")

    def sigma_m(self, spread_m: np.ndarray | None, n_rows: int) -> np.ndarray:
        """(N, 3) calibrated sigma from the (N, 3) spread (None for a single network)."""
        if spread_m is None:
            return np.broadcast_to(self.floor_m, (n_rows, 3)).copy()
        s = spread_m * self.scale
        return np.sqrt(s * s + self.floor_m * self.floor_m)

    def radius_m(self, sigma_m: np.ndarray) -> np.ndarray:
        return self.radius_factor * np.sqrt((sigma_m * sigma_m).sum(axis=-1))

    def to_dict(self) -> dict:
        return {
            "scale": [float(v) for v in self.scale],
            "floor_m": [float(v) for v in self.floor_m],
            "radius_factor": float(self.radius_factor),
            "radius_level": float(self.radius_level),
            "method": self.method,
            "fitted_on": self.fitted_on,
        }

    @classmethod
    def from_dict(cls, d: dict) -> SigmaCalibration:
        try:
            return cls(
                scale=np.array(d["scale"], dtype=np.float64),
                floor_m=np.array(d["floor_m"], dtype=np.float64),
                radius_factor=float(d["radius_factor"]),
                radius_level=float(d.get("radius_level", 0.95)),
                method=str(d.get("method", "")),
                fitted_on=dict(d.get("fitted_on", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"uncertainty calibration is not valid ({exc})") from None


@dataclass
class LocaliserModel:
    """Everything needed to go from 21 raw features to metres (and an uncertainty for ensembles)."""

    members: list[list[MLPHead]]
    scaling: ScalingLimits
    input_transform: str = "scaled21"  # name in calibrationless.transforms.INPUT_TRANSFORMS
    recipe: dict = field(default_factory=dict)
    data_fingerprint: str = ""
    meta: dict = field(default_factory=dict)  # robot profile, dataset source, metrics, ...
    calibration: SigmaCalibration | None = None  # calibrated sigma; None: the raw ensemble spread only

    def __post_init__(self) -> None:
        if not self.members:
            raise ValueError("LocaliserModel: at least one member")
        for m in self.members:
            covered = sorted(a for h in m for a in h.axes)
            if covered != [0, 1, 2]:
                raise ValueError(f"LocaliserModel: a member's heads cover axes {covered}, need [0, 1, 2]")
