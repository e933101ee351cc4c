"""Placer-to-humanoid registration: where the placer's base stands in the humanoid's root frame.

Labels come from the placer's encoders in the placer's own frame; a registration maps them into the
humanoid's root frame. Two methods, both usable on a real robot: ``profile`` (the profile's measured
``[placer_base]``, a tape-and-level measurement) and ``hand-marker`` (estimated from data).

``hand-marker``: the humanoid holds its hand at a few poses (planned with the nominal arm model),
looks at the marker on its palm, and a localiser trained in the PLACER's frame places the marker
there; the nominal arm kinematics place the same marker in the root frame; a rigid fit (Kabsch)
relates the two. Targets registered this way land where the nominal arm model puts the hand, which
is the frame the reach controller steers in: the arm model's error, shared by the marker and the
reach, partly cancels. A fit needs at least 3 well spread poses; its residuals are recorded.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from drivers import description as desc

METHODS: tuple[str, ...] = ("profile", "hand-marker")
LABEL_FRAMES: tuple[str, ...] = ("root", "placer")


class RegistrationError(ValueError):
    """A registration cannot be made or read (too few poses, a degenerate spread, a bad record)."""


class PointLocaliser(Protocol):
    def predict(self, features: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Registration:
    """``root_T_placer_base`` (4,4) and how it was obtained (``method`` and its details)."""

    method: str
    root_T_placer_base: np.ndarray
    details: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise RegistrationError(f"registration method must be one of {', '.join(METHODS)}, not {self.method!r}")
        t = np.asarray(self.root_T_placer_base, dtype=float)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise RegistrationError("registration: root_T_placer_base must be a finite 4x4 matrix")
        if not np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-6) or not np.allclose(t[3], (0, 0, 0, 1)):
            raise RegistrationError("registration: root_T_placer_base is not a rigid transform")

    def to_root(self, p_placer_m: np.ndarray) -> np.ndarray:
        """Placer-frame points (N,3) or (3,) in the root frame."""
        t = np.asarray(self.root_T_placer_base, dtype=float)
        p = np.asarray(p_placer_m, dtype=float)
        return p @ t[:3, :3].T + t[:3, 3]

    def to_meta(self) -> dict[str, Any]:
        return {"method": self.method, "root_T_placer_base": np.asarray(self.root_T_placer_base).tolist(),
                **self.details}

    @classmethod
    def from_meta(cls, data: Any, source: str = "meta.json") -> Registration:
        if not isinstance(data, Mapping):
            raise RegistrationError(f"{source}: field 'registration' must be an object")
        if "method" not in data or "root_T_placer_base" not in data:
            raise RegistrationError(f"{source}: field 'registration' needs 'method' and 'root_T_placer_base'")
        try:
            t = np.asarray(data["root_T_placer_base"], dtype=float)
        except (TypeError, ValueError):
            raise RegistrationError(f"{source}: field 'registration.root_T_placer_base' is not a matrix") from None
        details = {k: v for k, v in data.items() if k not in ("method", "root_T_placer_base")}
        try:
            return cls(str(data["method"]), t, details)
        except RegistrationError as exc:
            raise RegistrationError(f"{source}: {exc}") from None


def from_profile(root_T_placer_base: np.ndarray, source: str = "profile [placer_base]") -> Registration:
    """The measured base of a device profile."""
    return Registration("profile", np.asarray(root_T_placer_base, dtype=float).copy(), {"source": source})


def rigid_fit(p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
    """``to_T_from`` (4,4), the rotation and translation that best map ``p_from`` onto ``p_to`` (least
    squares, Kabsch with the reflection guard)."""
    a, b = np.asarray(p_from, dtype=float), np.asarray(p_to, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise RegistrationError(f"rigid fit: need two (N,3) point sets of one size, got {a.shape} and {b.shape}")
    if a.shape[0] < 3:
        raise RegistrationError(f"rigid fit: need at least 3 point pairs, got {a.shape[0]}")
    sv = np.linalg.svd(a - a.mean(axis=0), compute_uv=False)
    if sv[1] < 1e-3 * math.sqrt(a.shape[0]):
        raise RegistrationError("rigid fit: the points are (nearly) on a line; spread the poses out")
    return desc.kabsch(a, b)


def marker_root_m(joints_deg: Mapping[str, float], geom: desc.HumanoidGeometry = desc.NOMINAL_HUMANOID,
                  marker: desc.HandMarker = desc.NOMINAL_HAND_MARKER) -> np.ndarray:
    """The hand marker's centre in the root frame by the (nominal) arm kinematics."""
    palm = desc.palm_pose(geom, dict(joints_deg))
    return palm[:3, :3] @ np.asarray(marker.centre_palm_m) + palm[:3, 3]


@dataclass(frozen=True)
class MarkerObservation:
    """One pose of the hand-marker procedure: the marker's features (as the localiser takes them:
    both boxes and the encoders) and the humanoid's encoder readings (deg) at that pose."""

    features: np.ndarray
    joints_deg: Mapping[str, float]


def fit_hand_marker(localiser_placer: PointLocaliser, observations: Sequence[MarkerObservation],
                    geom: desc.HumanoidGeometry = desc.NOMINAL_HUMANOID,
                    marker: desc.HandMarker = desc.NOMINAL_HAND_MARKER) -> Registration:
    """The ``hand-marker`` registration from observations (see the module docstring)."""
    if len(observations) < 3:
        raise RegistrationError(f"hand-marker registration: need at least 3 marker poses, got {len(observations)}")
    feats = np.stack([np.asarray(o.features, dtype=float) for o in observations])
    p_placer = np.asarray(localiser_placer.predict(feats), dtype=float).reshape(-1, 3)
    p_root = np.stack([marker_root_m(o.joints_deg, geom, marker) for o in observations])
    t = rigid_fit(p_placer, p_root)
    resid = np.linalg.norm(p_placer @ t[:3, :3].T + t[:3, 3] - p_root, axis=1)
    return Registration("hand-marker", t, {
        "poses": len(observations),
        "residual_rms_mm": float(1e3 * math.sqrt(float(np.mean(resid**2)))),
        "residual_max_mm": float(1e3 * resid.max()),
        "marker_root_m": p_root.tolist(),
        "marker_placer_m": p_placer.tolist(),
    })


def registration_error(estimate: np.ndarray, reference: np.ndarray,
                       points_root_m: np.ndarray | None = None) -> tuple[float, float]:
    """(mm, deg) between two ``root_T_placer_base``: the mean displacement of placer points that sit
    at ``points_root_m`` (default: the corners of the nominal block workspace) and the rotation angle."""
    e, r = np.asarray(estimate, dtype=float), np.asarray(reference, dtype=float)
    if points_root_m is None:
        lo, hi = desc.NOMINAL_LAYOUT.block_workspace_min_m, desc.NOMINAL_LAYOUT.block_workspace_max_m
        points_root_m = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pts = np.asarray(points_root_m, dtype=float)
    ref_inv = desc.invert_transform(r)
    p_placer = pts @ ref_inv[:3, :3].T + ref_inv[:3, 3]
    moved = p_placer @ e[:3, :3].T + e[:3, 3]
    mm = float(1e3 * np.mean(np.linalg.norm(moved - pts, axis=1)))
    cos = (np.trace(e[:3, :3].T @ r[:3, :3]) - 1.0) / 2.0
    return mm, float(math.degrees(math.acos(max(-1.0, min(1.0, cos)))))


# the default hand-marker poses: grasp-point targets on a 3 x 3 x 3 grid in the part of the block
# workspace the left arm reaches, the torso slightly forward
MARKER_GRID_MIN_M: tuple[float, float, float] = (-0.42, -0.24, 0.0)
MARKER_GRID_MAX_M: tuple[float, float, float] = (-0.28, -0.04, 0.16)
MARKER_TORSO_DEG: dict[str, float] = {"torso_pitch": 12.0, "torso_roll": 0.0, "torso_yaw": 0.0}


def marker_grid(n_per_axis: int = 3, lo: Sequence[float] = MARKER_GRID_MIN_M,
                hi: Sequence[float] = MARKER_GRID_MAX_M) -> np.ndarray:
    axes = [np.linspace(a, b, n_per_axis) for a, b in zip(lo, hi, strict=True)]
    return np.array([[x, y, z] for x in axes[0] for y in axes[1] for z in axes[2]])


def plan_marker_poses(points_root_m: np.ndarray | None = None,
                      base_deg: Mapping[str, float] | None = None) -> list[dict[str, float]]:
    """Humanoid poses (encoder angles) for the hand-marker procedure, from the NOMINAL model: the arm
    puts its grasp point at each point (where it can), and the eyes fixate the marker."""
    from controller.gaze import look_at
    from controller.reach import solve_ik

    pts = marker_grid() if points_root_m is None else np.asarray(points_root_m, dtype=float)
    base = {**desc.HUMANOID_HOME_DEG, **MARKER_TORSO_DEG, **dict(base_deg or {})}
    poses = []
    for p in pts:
        res = solve_ik(tuple(float(v) for v in p), base)
        if not res.converged:
            continue
        pose = {**base, **res.as_dict()}
        pose.update(look_at(marker_root_m(pose), pose))
        poses.append(pose)
    return poses
