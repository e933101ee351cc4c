"""Gaze: keep an object in view by moving the eyes and the neck toward its detection.

More in ``docs/modules.md`` (section ``controller.gaze``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from drivers.description.camera import NOMINAL_CAMERA, CameraIntrinsics
from drivers.description.gaze import look_at as fixate
from drivers.description.humanoid import NOMINAL_HUMANOID, HumanoidGeometry, eye_pose
from drivers.description.limits import HUMANOID_JOINT_LIMITS_DEG
from drivers.description.names import GAZE_JOINTS, HUMANOID_JOINT_NAMES

__all__ = ["GAZE_JOINTS", "GazeConfig", "GazeServo", "look_at"]


@dataclass(frozen=True)
class GazeConfig:
    """Gains (1/s: the share of the angle error corrected per second), speed limits and dead band."""

    eye_gain_per_s: float = 4.0
    vergence_gain_per_s: float = 3.0
    neck_gain_per_s: float = 1.2
    max_eye_speed_deg_s: float = 60.0
    max_neck_speed_deg_s: float = 25.0
    deadband_px: float = 2.0
    hold_s: float = 0.25  # a detection older than this no longer drives the head
    limit_margin_deg: float = 1.0
    neck_share: float = 0.7  # the neck takes over this share of the eyes' version and tilt

    def validate(self) -> GazeConfig:
        for name in ("eye_gain_per_s", "vergence_gain_per_s", "neck_gain_per_s", "max_eye_speed_deg_s",
                     "max_neck_speed_deg_s", "hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"GazeConfig.{name}: must be finite and > 0 (got {v})")
        for name in ("deadband_px", "limit_margin_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"GazeConfig.{name}: must be finite and >= 0 (got {v})")
        if not 0.0 <= self.neck_share <= 1.0:
            raise ValueError(f"GazeConfig.neck_share: must lie in [0, 1] (got {self.neck_share})")
        return self


def _axis_signs(geom: HumanoidGeometry) -> dict[str, float]:
    """How each gaze joint turns the left eye's optical axis (+1 / -1): toward the image's right
    (+x of the eye frame) for pan-like joints, toward the image's top (-y) for tilt-like joints."""
    base = {n: 0.0 for n in HUMANOID_JOINT_NAMES}
    t0 = eye_pose(geom, base, "left")
    x0, y0, z0 = t0[:3, 0], t0[:3, 1], t0[:3, 2]
    signs = {}
    for name, image_axis in (("eyes_version", x0), ("neck_yaw", x0), ("eyes_tilt", -y0), ("neck_pitch", -y0)):
        j = dict(base)
        j[name] = 1.0
        z1 = eye_pose(geom, j, "left")[:3, 2]
        d = float(np.dot(z1 - z0, image_axis))
        if abs(d) < 1e-6:
            raise ValueError(f"gaze: joint {name} does not move the eye's optical axis in the nominal model")
        signs[name] = 1.0 if d > 0 else -1.0
    # vergence: a positive vergence turns the left eye as a positive pan would (left = version + vergence/2)
    j = dict(base)
    j["eyes_vergence"] = 1.0
    z1 = eye_pose(geom, j, "left")[:3, 2]
    signs["eyes_vergence"] = 1.0 if float(np.dot(z1 - z0, x0)) > 0 else -1.0
    return signs


class GazeServo:
    """Image-based gaze servo over neck pitch/yaw and eye tilt/version/vergence (see the module doc)."""

    def __init__(
        self,
        config: GazeConfig | None = None,
        limits_deg: Mapping[str, tuple[float, float]] | None = None,
        camera: CameraIntrinsics = NOMINAL_CAMERA,
        geom: HumanoidGeometry = NOMINAL_HUMANOID,
    ) -> None:
        self.config = (config or GazeConfig()).validate()
        lim = dict(HUMANOID_JOINT_LIMITS_DEG)
        if limits_deg:
            lim.update({k: (float(v[0]), float(v[1])) for k, v in limits_deg.items()})
        m = self.config.limit_margin_deg
        self.limits_deg = {n: (lim[n][0] + m, lim[n][1] - m) for n in GAZE_JOINTS}
        self.camera = camera
        self.signs = _axis_signs(geom)
        self.velocity_deg_s = dict.fromkeys(GAZE_JOINTS, 0.0)
        self._t_detection: float | None = None
        self._setpoint: dict[str, float] | None = None
        self.last_error_px: tuple[float, float, float] | None = None

    # ----------------------------------------------------------------------------------------------

    def angles(self, uv_px: Sequence[float]) -> tuple[float, float]:
        """(horizontal, vertical) angle in degrees of a pixel from the optical axis (nominal camera)."""
        c = self.camera
        return (math.degrees(math.atan2(float(uv_px[0]) - c.cx_px, c.fx_px)),
                math.degrees(math.atan2(float(uv_px[1]) - c.cy_px, c.fy_px)))

    def update(
        self,
        left_px: Sequence[float] | None,
        right_px: Sequence[float] | None,
        joints_deg: Mapping[str, float],
        t_s: float,
    ) -> None:
        """New detection(s) (pixel centres; ``None`` for an eye that does not see the object)."""
        if left_px is None and right_px is None:
            return
        cfg = self.config
        seen = [uv for uv in (left_px, right_px) if uv is not None]
        ang = [self.angles(uv) for uv in seen]
        a_h = float(np.mean([a[0] for a in ang]))
        a_v = float(np.mean([a[1] for a in ang]))
        c = self.camera
        err_px = (float(np.mean([uv[0] for uv in seen])) - c.cx_px, float(np.mean([uv[1] for uv in seen])) - c.cy_px)
        disparity = 0.0
        if left_px is not None and right_px is not None:
            disparity = self.angles(left_px)[0] - self.angles(right_px)[0]
            self.last_error_px = (*err_px, float(left_px[0]) - float(right_px[0]))
        else:
            self.last_error_px = (*err_px, 0.0)
        db = math.degrees(math.atan2(cfg.deadband_px, c.fx_px))
        a_h = 0.0 if abs(a_h) < db else a_h
        a_v = 0.0 if abs(a_v) < db else a_v
        disparity = 0.0 if abs(disparity) < db else disparity
        s = self.signs
        ve = cfg.max_eye_speed_deg_s
        vn = cfg.max_neck_speed_deg_s
        # object right of centre (a_h > 0) -> turn the view right; below centre (a_v > 0) -> turn it down
        v_version = s["eyes_version"] * cfg.eye_gain_per_s * a_h
        v_tilt = -s["eyes_tilt"] * cfg.eye_gain_per_s * a_v
        v_verg = s["eyes_vergence"] * cfg.vergence_gain_per_s * disparity
        # the neck takes over the eyes' deviation; the eyes counter-rotate by what the neck turns
        version = float(joints_deg.get("eyes_version", 0.0))
        tilt = float(joints_deg.get("eyes_tilt", 0.0))
        view_yaw = s["eyes_version"] * version * cfg.neck_share  # deg of view the neck should take
        view_pitch = s["eyes_tilt"] * tilt * cfg.neck_share
        v_neck_yaw = self._room("neck_yaw", joints_deg, float(np.clip(s["neck_yaw"] * cfg.neck_gain_per_s * view_yaw,
                                                                      -vn, vn)))
        v_neck_pitch = self._room("neck_pitch", joints_deg,
                                  float(np.clip(s["neck_pitch"] * cfg.neck_gain_per_s * view_pitch, -vn, vn)))
        v_version -= s["eyes_version"] * s["neck_yaw"] * v_neck_yaw
        v_tilt -= s["eyes_tilt"] * s["neck_pitch"] * v_neck_pitch
        self.velocity_deg_s = {
            "neck_pitch": v_neck_pitch,
            "neck_yaw": v_neck_yaw,
            "eyes_tilt": float(np.clip(v_tilt, -ve, ve)),
            "eyes_version": float(np.clip(v_version, -ve, ve)),
            "eyes_vergence": float(np.clip(v_verg, -ve, ve)),
        }
        self._t_detection = float(t_s)

    def _room(self, name: str, joints_deg: Mapping[str, float], v: float) -> float:
        """``v``, or 0 when the joint is at its limit and ``v`` pushes it further (the eyes must then
        not counter-rotate for a neck motion that does not happen)."""
        lo, hi = self.limits_deg[name]
        q = float(joints_deg.get(name, 0.0))
        if (v > 0 and q >= hi - 0.05) or (v < 0 and q <= lo + 0.05):
            return 0.0
        return v

    def reset(self, joints_deg: Mapping[str, float] | None = None) -> None:
        """Forget the velocities (and the set point, re-read from ``joints_deg`` at the next step)."""
        self.velocity_deg_s = dict.fromkeys(GAZE_JOINTS, 0.0)
        self._t_detection = None
        self._setpoint = None if joints_deg is None else {n: float(joints_deg[n]) for n in GAZE_JOINTS}

    def step(self, joints_deg: Mapping[str, float], t_s: float, dt_s: float) -> dict[str, float] | None:
        """The next set points of the gaze joints, or ``None`` when the head should stay where it is."""
        if self._t_detection is None or t_s - self._t_detection > self.config.hold_s:
            self.velocity_deg_s = dict.fromkeys(GAZE_JOINTS, 0.0)
            self._setpoint = None
            return None
        if all(v == 0.0 for v in self.velocity_deg_s.values()):
            self._setpoint = None
            return None
        if self._setpoint is None:
            self._setpoint = {n: float(joints_deg[n]) for n in GAZE_JOINTS}
        out = {}
        for n in GAZE_JOINTS:
            lo, hi = self.limits_deg[n]
            v = self.velocity_deg_s[n]
            cur = self._setpoint[n]
            # within the limits (less the margin); a joint already outside may only come back in
            out[n] = float(np.clip(cur + v * dt_s, min(lo, cur), max(hi, cur)))
        self._setpoint = out
        return dict(out)


# --------------------------------------------------------------------------------------------------
# open-loop fixation with the nominal model


def look_at(
    point_root_m: Sequence[float],
    joints_deg: Mapping[str, float],
    geom: HumanoidGeometry = NOMINAL_HUMANOID,
    neck_share: float = 0.7,
    limits_deg: Mapping[str, tuple[float, float]] | None = None,
    iterations: int = 10,
) -> dict[str, float]:
    """Head angles (the five gaze joints) that fixate a root-frame point with both eyes (nominal model).

    The neck pitch and yaw take ``neck_share`` of the turn that would centre the point between the
    eyes with the eyes straight; the eyes (tilt, version, vergence) then centre it in both images.
    Torso and neck roll stay as given; every angle within the joint limits
    (:func:`drivers.description.gaze.look_at`).
    """
    base = {n: float(joints_deg.get(n, 0.0)) for n in HUMANOID_JOINT_NAMES}
    j = fixate(geom, base, point_root_m, neck_share, limits_deg=limits_deg, limit_margin_deg=0.0,
               iterations=iterations)
    return {n: j[n] for n in GAZE_JOINTS}
