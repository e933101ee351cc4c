"""The localiser's input features as data (a ``FeatureSet``), the iCub's 21 as the default, and scaling
to [-1, 1] with fixed limits.

A feature set declares each input: its name, kind (an image's object centre, box corner or size,
or a joint encoder), unit, frame and camera or joint. The default, ``ICUB_21``, is the paper's
Table I: per image (left, then right) the object's centre x, y, its bounding-box upper-left corner
x, y, width and height in pixels; then the 9 joint encoders in degrees: neck pitch, roll, yaw, eyes
tilt, version, vergence, torso yaw, roll, pitch. A dataset's ``meta.json`` and a model file record
the set they hold; names follow ``<camera>_<cx|cy|x|y|w|h>_px`` and ``<joint>_deg``.

Scaling is affine with *fixed* limits (not fitted to the data), so a model carries its limits and
any value outside them is reported as extrapolation rather than silently clipped.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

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

# kind of each image field: the object's centre, its box's upper-left corner, its box's size
IMAGE_KINDS: dict[str, str] = {
    "cx_px": "centre_x", "cy_px": "centre_y", "x_px": "box_x", "y_px": "box_y", "w_px": "box_w", "h_px": "box_h",
}
_FIELD_OF_KIND = {kind: f for f, kind in IMAGE_KINDS.items()}
BOX_KINDS = ("box_x", "box_y", "box_w", "box_h")
CENTRE_KINDS = ("centre_x", "centre_y")
FEATURE_KINDS = (*IMAGE_KINDS.values(), "joint")
_WORD = re.compile(r"[a-z][a-z0-9]*(_[a-z0-9]+)*", re.ASCII)
_IMAGE_NAME = re.compile(r"(?P<camera>[a-z][a-z0-9]*)_(?P<field>cx|cy|x|y|w|h)_px", re.ASCII)


@dataclass(frozen=True)
class FeatureSpec:
    """One input: ``name`` (also its ``samples.csv`` column), ``kind`` (one of ``FEATURE_KINDS``),
    ``unit`` (px or deg), ``frame`` (``<camera>_image``: pixels, origin at the upper-left corner,
    x right, y down; ``joint``: the encoder's own zero), and the ``camera`` or ``joint`` it is of."""

    name: str
    kind: str
    unit: str
    frame: str
    camera: str | None = None
    joint: str | None = None

    @classmethod
    def image(cls, camera: str, kind: str) -> FeatureSpec:
        return cls(f"{camera}_{_FIELD_OF_KIND[kind]}", kind, "px", f"{camera}_image", camera=camera)

    @classmethod
    def encoder(cls, joint: str) -> FeatureSpec:
        return cls(f"{joint}_deg", "joint", "deg", "joint", joint=joint)

    @classmethod
    def from_name(cls, name: str) -> FeatureSpec:
        """The spec a conventional name stands for (``left_cx_px``, ``neck_pitch_deg``); ValueError otherwise."""
        m = _IMAGE_NAME.fullmatch(name)
        if m:
            return cls.image(m["camera"], IMAGE_KINDS[f"{m['field']}_px"])
        if name.endswith("_deg") and _WORD.fullmatch(name[:-4]):
            return cls.encoder(name[:-4])
        raise ValueError(f"feature name {name!r:.60} is neither <camera>_<cx|cy|x|y|w|h>_px nor <joint>_deg")

    def to_dict(self) -> dict:
        d = {"name": self.name, "kind": self.kind, "unit": self.unit, "frame": self.frame}
        if self.camera is not None:
            d["camera"] = self.camera
        if self.joint is not None:
            d["joint"] = self.joint
        return d


@dataclass(frozen=True)
class FeatureSet:
    """The ordered inputs of a localiser and the image size their pixels refer to (one size for every camera)."""

    name: str
    features: tuple[FeatureSpec, ...]
    image_width_px: float = float(IMAGE_WIDTH_PX)
    image_height_px: float = float(IMAGE_HEIGHT_PX)

    def __post_init__(self) -> None:
        if not self.features:
            raise ValueError(f"feature set '{self.name}': no features")
        seen: set[str] = set()
        for spec in self.features:
            if spec.name in seen:
                raise ValueError(f"feature set '{self.name}': feature '{spec.name}' declared twice")
            seen.add(spec.name)
            want = FeatureSpec.from_name(spec.name)
            if (spec.kind, spec.unit, spec.camera, spec.joint) != (want.kind, want.unit, want.camera, want.joint):
                raise ValueError(f"feature set '{self.name}': feature '{spec.name}' is declared as {spec.kind} "
                                 f"in {spec.unit}, its name says {want.kind} in {want.unit}")
        for size in (self.image_width_px, self.image_height_px):
            if not (isinstance(size, (int, float)) and math.isfinite(size) and size > 0):
                raise ValueError(f"feature set '{self.name}': image size must be positive, got {size!r}")

    @classmethod
    def from_names(cls, names: Iterable[str], name: str = "",
                   image_size_px: tuple[float, float] = (IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX)) -> FeatureSet:
        names = tuple(names)
        label = name or ("icub-21" if names == FEATURE_NAMES else f"{len(names)} features")
        return cls(label, tuple(FeatureSpec.from_name(n) for n in names),
                   float(image_size_px[0]), float(image_size_px[1]))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.features)

    def __len__(self) -> int:
        return len(self.features)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Cameras with any image feature, in declaration order."""
        return tuple(dict.fromkeys(s.camera for s in self.features if s.camera is not None))

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(s.joint for s in self.features if s.joint is not None)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def missing(self, names: Iterable[str]) -> list[str]:
        """Those of ``names`` this set lacks, in the given order."""
        have = set(self.names)
        return [n for n in names if n not in have]

    def to_dict(self) -> dict:
        return {"name": self.name, "image_width_px": self.image_width_px, "image_height_px": self.image_height_px,
                "features": [s.to_dict() for s in self.features]}

    @classmethod
    def from_dict(cls, d) -> FeatureSet:
        """A declared set (``meta.json`` or a model file); ValueError naming the bad entry."""
        if not isinstance(d, dict):
            raise ValueError(f"feature set must be an object, got {type(d).__name__}")
        feats = d.get("features")
        if not isinstance(feats, list) or not feats:
            raise ValueError("feature set: 'features' must be a non-empty list")
        specs = []
        for i, entry in enumerate(feats):
            if isinstance(entry, str):  # a bare name stands for its conventional spec
                entry = {"name": entry}
            if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
                raise ValueError(f"feature set: entry {i} needs a 'name'")
            try:
                want = FeatureSpec.from_name(entry["name"])
            except ValueError as exc:
                raise ValueError(f"feature set: entry {i}: {exc}") from None
            spec = FeatureSpec(
                name=want.name, kind=str(entry.get("kind", want.kind)), unit=str(entry.get("unit", want.unit)),
                frame=str(entry.get("frame", want.frame)), camera=entry.get("camera", want.camera),
                joint=entry.get("joint", want.joint),
            )
            specs.append(spec)
        width, height = d.get("image_width_px", IMAGE_WIDTH_PX), d.get("image_height_px", IMAGE_HEIGHT_PX)
        for key, v in (("image_width_px", width), ("image_height_px", height)):
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise ValueError(f"feature set: '{key}' must be a number")
        return cls(str(d.get("name", "")) or f"{len(specs)} features", tuple(specs), float(width), float(height))


ICUB_21 = FeatureSet.from_names(FEATURE_NAMES, name="icub-21")
DEFAULT_FEATURE_SET = ICUB_21


def feature_set_of(meta) -> FeatureSet:
    """The set a dataset's ``meta.json`` (or a model header) declares under ``feature_set``; the default without one."""
    declared = meta.get("feature_set") if isinstance(meta, dict) else None
    return DEFAULT_FEATURE_SET if declared is None else FeatureSet.from_dict(declared)


@dataclass(frozen=True)
class ScalingLimits:
    """Fixed per-feature and per-axis limits that map values to [-1, 1]."""

    name: str
    feature_min: tuple[float, ...]
    feature_max: tuple[float, ...]
    target_min_m: tuple[float, float, float]
    target_max_m: tuple[float, float, float]
    feature_names: tuple[str, ...] = field(default=FEATURE_NAMES)
    # the declaration behind ``feature_names`` (units, kinds, image size); None: read from the names
    feature_set: FeatureSet | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.feature_names)
        if self.feature_set is not None and self.feature_set.names != tuple(self.feature_names):
            raise ValueError(f"scaling '{self.name}': its feature names and its feature set differ")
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

    @property
    def features(self) -> FeatureSet:
        """The declared feature set, or the one the conventional names stand for (ValueError if they do not)."""
        if self.feature_set is not None:
            return self.feature_set
        cached = self.__dict__.get("_feature_set")
        if cached is None:
            names = tuple(self.feature_names)
            cached = ICUB_21 if names == FEATURE_NAMES else FeatureSet.from_names(names)
            object.__setattr__(self, "_feature_set", cached)
        return cached

    def select(self, features: FeatureSet) -> ScalingLimits:
        """These limits for ``features``, taken by name (the same object where the names agree);
        ValueError naming the features these limits do not cover."""
        if tuple(features.names) == tuple(self.feature_names):
            return self if features == self.features else replace(self, feature_set=features)
        index = {n: i for i, n in enumerate(self.feature_names)}
        lacking = [n for n in features.names if n not in index]
        if lacking:
            raise ValueError(f"scaling '{self.name}' has no limits for {', '.join(lacking)}")
        idx = [index[n] for n in features.names]
        return replace(self, feature_min=tuple(self.feature_min[i] for i in idx),
                       feature_max=tuple(self.feature_max[i] for i in idx),
                       feature_names=features.names, feature_set=features)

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
