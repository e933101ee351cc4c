"""The paper's 21-value feature vector, its readable names, and scaling to [-1, 1] with fixed limits.

Order (as in the paper's Table I): per image (left, then right) the object's centre x, y, its
bounding-box upper-left corner x, y, width and height in pixels; then the 9 joint encoders in
degrees: neck pitch, roll, yaw, eyes tilt, version, vergence, torso yaw, roll, pitch.

Scaling is affine with *fixed* limits (not fitted to the data), so a model carries its limits and
any value outside them is reported as extrapolation rather than silently clipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drivers.description.names import FEATURE_JOINT_NAMES

IMAGE_FIELDS = ("cx_px", "cy_px", "x_px", "y_px", "w_px", "h_px")
JOINT_NAMES = FEATURE_JOINT_NAMES
FEATURE_NAMES: tuple[str, ...] = (
    tuple(f"left_{f}" for f in IMAGE_FIELDS)
    + tuple(f"right_{f}" for f in IMAGE_FIELDS)
    + tuple(f"{j}_deg" for j in JOINT_NAMES)
)
N_FEATURES = len(FEATURE_NAMES)
assert N_FEATURES == 21
TARGET_NAMES = ("x_m", "y_m", "z_m")
AXES = ("x", "y", "z")

IMAGE_WIDTH_PX = 640
IMAGE_HEIGHT_PX = 480
_IMAGE_MAX = (IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX)


@dataclass(frozen=True)
class ScalingLimits:
    """Fixed per-feature and per-axis limits that map values to [-1, 1]."""

    name: str
    feature_min: tuple[float, ...]
    feature_max: tuple[float, ...]
    target_min_m: tuple[float, float, float]
    target_max_m: tuple[float, float, float]
    feature_names: tuple[str, ...] = field(default=FEATURE_NAMES)

    def __post_init__(self) -> None:
        n = len(self.feature_names)
        if len(self.feature_min) != n or len(self.feature_max) != n:
            raise ValueError(f"scaling '{self.name}': need {n} feature limits")
        for i, (lo, hi) in enumerate(zip(self.feature_min, self.feature_max, strict=True)):
            if not hi > lo:
                raise ValueError(f"scaling '{self.name}': feature {self.feature_names[i]} has max <= min")
        if len(self.target_min_m) != 3 or len(self.target_max_m) != 3:
            raise ValueError(f"scaling '{self.name}': need 3 target limits")
        limits = (*self.feature_min, *self.feature_max, *self.target_min_m, *self.target_max_m)
        if not all(math.isfinite(v) for v in limits):
            raise ValueError(f"scaling '{self.name}': limits must be finite numbers")
        for lo, hi in zip(self.target_min_m, self.target_max_m, strict=True):
            if not hi > lo:
                raise ValueError(f"scaling '{self.name}': a target axis has max <= min")
        # scaling computes 2 * (value - min): a span whose double overflows turns values into infinity
        lows, highs = (*self.feature_min, *self.target_min_m), (*self.feature_max, *self.target_max_m)
        if not all(math.isfinite(2.0 * (hi - lo)) for lo, hi in zip(lows, highs, strict=True)):
            raise ValueError(f"scaling '{self.name}': a limit span is not finite")

    # numpy views, cached lazily (frozen dataclass: set through object.__setattr__)
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cached = self.__dict__.get("_cache")
        if cached is None:
            fmin = np.asarray(self.feature_min, dtype=np.float64)
            fmax = np.asarray(self.feature_max, dtype=np.float64)
            tmin = np.asarray(self.target_min_m, dtype=np.float64)
            tmax = np.asarray(self.target_max_m, dtype=np.float64)
            cached = (fmin, fmax, tmin, tmax)
            object.__setattr__(self, "_cache", cached)
        return cached

    def scale_features(self, features: np.ndarray) -> np.ndarray:
        fmin, fmax, _, _ = self._arrays()
        return 2.0 * (np.asarray(features, dtype=np.float64) - fmin) / (fmax - fmin) - 1.0

    def extrapolation_mask(self, features: np.ndarray) -> np.ndarray:
        """True per row where any feature lies outside the limits."""
        fmin, fmax, _, _ = self._arrays()
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        return np.any((f < fmin) | (f > fmax), axis=1)

    def scale_targets(self, targets_m: np.ndarray) -> np.ndarray:
        _, _, tmin, tmax = self._arrays()
        return 2.0 * (np.asarray(targets_m, dtype=np.float64) - tmin) / (tmax - tmin) - 1.0

    def unscale_targets(self, scaled: np.ndarray) -> np.ndarray:
        _, _, tmin, tmax = self._arrays()
        return (np.asarray(scaled, dtype=np.float64) + 1.0) * 0.5 * (tmax - tmin) + tmin

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "feature_names": list(self.feature_names),
            "feature_min": list(self.feature_min),
            "feature_max": list(self.feature_max),
            "target_min_m": list(self.target_min_m),
            "target_max_m": list(self.target_max_m),
        }

    @classmethod
    def from_dict(cls, d: dict) -> ScalingLimits:
        def numbers(key: str) -> tuple[float, ...]:
            values = d[key]
            if not isinstance(values, (list, tuple)) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
                raise ValueError(f"'{key}' must be a list of numbers")
            return tuple(float(v) for v in values)

        try:
            return cls(
                name=str(d["name"]),
                feature_min=numbers("feature_min"),
                feature_max=numbers("feature_max"),
                target_min_m=numbers("target_min_m"),  # type: ignore[arg-type]
                target_max_m=numbers("target_max_m"),  # type: ignore[arg-type]
                feature_names=tuple(str(n) for n in d.get("feature_names", FEATURE_NAMES)),
            )
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"scaling limits: bad or missing field ({exc})") from exc


# The paper's Table I: image sizes, joint ranges of motion, and location limits.
PAPER_TABLE_I = ScalingLimits(
    name="paper",
    feature_min=(0.0,) * 12 + (-25.0, -25.0, -10.0, -20.0, -15.0, 0.0, -20.0, -20.0, 0.0),
    feature_max=tuple(float(v) for v in _IMAGE_MAX * 2) + (25.0, 25.0, 10.0, 20.0, 15.0, 5.0, 20.0, 20.0, 50.0),
    target_min_m=(0.1, -0.7, -1.2),
    target_max_m=(0.6, 0.3, -0.2),
)

# The authors' training script (data card): other joint ranges and target limits in the Katana frame.
AUTHORS_SCRIPT = ScalingLimits(
    name="authors",
    feature_min=(0.0,) * 12 + (-40.0, -10.0, -10.0, -25.0, -25.0, -10.0, -20.0, -15.0, 0.0),
    feature_max=tuple(float(v) for v in _IMAGE_MAX * 2) + (10.0, 10.0, 10.0, 25.0, 25.0, 10.0, 20.0, 15.0, 50.0),
    target_min_m=(0.100, -0.550, -0.300),
    target_max_m=(0.600, 0.300, 0.200),
)

PRESETS: dict[str, ScalingLimits] = {s.name: s for s in (PAPER_TABLE_I, AUTHORS_SCRIPT)}


def register_preset(limits: ScalingLimits) -> None:
    """Make another named preset available (a robot profile brings its own joint ranges)."""
    PRESETS[limits.name] = limits


def preset(name: str) -> ScalingLimits:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown scaling preset '{name}' (known: {', '.join(sorted(PRESETS))})") from None


def feature_vector(
    left_box: tuple[float, float, float, float, float, float],
    right_box: tuple[float, float, float, float, float, float],
    joints_deg: dict[str, float],
) -> np.ndarray:
    """Assemble the 21 values from two detections (cx, cy, x, y, w, h) and named joint angles."""
    missing = [j for j in JOINT_NAMES if j not in joints_deg]
    if missing:
        raise ValueError(f"feature vector: missing joints {missing}")
    return np.array(
        [*left_box, *right_box, *(float(joints_deg[j]) for j in JOINT_NAMES)],
        dtype=np.float64,
    )
