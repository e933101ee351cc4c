"""Where the humanoid looks: the neck and eye angles that fixate a point with both eyes, on the
nominal (or any given) humanoid geometry, and the nominal projection of a point into both images.

Two solutions of the same fixation, checked against each other by the tests:

* :func:`look_at`: Gauss-Newton on the point's normalised image coordinates, first for the neck
  (the point centred between the eyes, eyes straight), then for the eyes (centred in both images);
  every angle clamped inside the joint limits. General (any geometry, offsets included).
* :class:`GazeSolver`: the eyes in closed form (both eye centres lie on the tilt axis), the neck by
  a chord method on the eye angles fixation would need; fast, for planners that solve many gazes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from drivers.description.camera import NOMINAL_CAMERA, CameraIntrinsics
from drivers.description.chains import dh_transform
from drivers.description.humanoid import NOMINAL_HUMANOID, HumanoidGeometry, eye_pose, head_center_pose
from drivers.description.limits import HUMANOID_JOINT_LIMITS_DEG
from drivers.description.names import (
    EYE_JOINT_NAMES,
    EYE_OFFSET_NAMES,
    HUMANOID_JOINT_NAMES,
    NECK_JOINT_NAMES,
    TORSO_JOINT_NAMES,
)

_GAZE_NECK = ("neck_pitch", "neck_yaw")  # the neck joints a gaze turns (the roll stays)
_EYE_HALF_BASELINE_M = 0.034  # half the distance between the eyes (the eye tilt links' d)
BLOCK_HALF_M = 0.02  # the block is a 4 cm cube
# Solved angles stay this far inside the limits by default, so that encoder noise on a joint at its
# limit never reads outside the limits (which a fixed feature scaling would flag as extrapolation).
LIMIT_MARGIN_DEG = 0.05


def eye_normalised(geom: HumanoidGeometry, joints_deg: Mapping[str, float], p_root: np.ndarray) -> np.ndarray:
    """Normalised image coordinates ``[x_l, y_l, x_r, y_r]`` (x/z, y/z) of a root point in both eyes."""
    out = np.empty(4)
    for k, eye in enumerate(("left", "right")):
        t = eye_pose(geom, joints_deg, eye)
        pe = t[:3, :3].T @ (p_root - t[:3, 3])
        z = pe[2] if pe[2] > 1e-6 else 1e-6  # behind the eye: keep the residual finite and large
        out[2 * k] = pe[0] / z
        out[2 * k + 1] = pe[1] / z
    return out


def _limits(limits_deg: Mapping[str, tuple[float, float]] | None) -> dict[str, tuple[float, float]]:
    lim = dict(HUMANOID_JOINT_LIMITS_DEG)
    if limits_deg:
        lim.update({k: (float(v[0]), float(v[1])) for k, v in limits_deg.items()})
    return lim


def _clamp(lim: Mapping[str, tuple[float, float]], name: str, value_deg: float, margin_deg: float) -> float:
    lo, hi = lim[name]
    return float(min(max(value_deg, lo + margin_deg), hi - margin_deg))


def solve_joints(
    joints_deg: Mapping[str, float],
    names: Sequence[str],
    residual: Callable[[dict[str, float]], np.ndarray],
    limits_deg: Mapping[str, tuple[float, float]] | None = None,
    limit_margin_deg: float = LIMIT_MARGIN_DEG,
    iterations: int = 8,
    h_deg: float = 0.05,
) -> dict[str, float]:
    """Gauss-Newton on ``residual(joints)`` over the named joints (forward-difference Jacobian,
    steps of at most 20 deg), each clamped ``limit_margin_deg`` inside its limits."""
    lim = _limits(limits_deg)
    j = dict(joints_deg)
    for _ in range(iterations):
        r = residual(j)
        jac = np.empty((r.size, len(names)))
        for c, name in enumerate(names):
            jj = dict(j)
            jj[name] += h_deg
            jac[:, c] = (residual(jj) - r) / h_deg
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        step = np.clip(step, -20.0, 20.0)
        for c, name in enumerate(names):
            j[name] = _clamp(lim, name, j[name] + step[c], limit_margin_deg)
        if np.max(np.abs(step)) < 1e-3:
            break
    return j


def look_at(
    geom: HumanoidGeometry,
    base_joints_deg: Mapping[str, float],
    fixation_root: Sequence[float] | np.ndarray,
    neck_share: float = 1.0,
    neck_jitter_deg: tuple[float, float] = (0.0, 0.0),
    limits_deg: Mapping[str, tuple[float, float]] | None = None,
    limit_margin_deg: float = LIMIT_MARGIN_DEG,
    iterations: int = 8,
) -> dict[str, float]:
    """Joint angles that fixate ``fixation_root`` with both eyes, from ``base_joints_deg``'s torso.

    The neck pitch and yaw first turn the head, from where they are in ``base_joints_deg`` (0 when
    absent), to centre the point between the eyes (eyes straight, vergence for the point's distance
    from the head there); the neck keeps ``neck_share`` of that (plus
    ``neck_jitter_deg`` (pitch, yaw)), and the eye tilt, version and vergence then centre the point in
    both eyes. Every solved angle stays ``limit_margin_deg`` inside ``limits_deg`` (default: the real
    robot's). Returns the torso and head joints plus whatever else ``base_joints_deg`` holds.
    """
    lim = _limits(limits_deg)

    def clamp(name: str, value_deg: float) -> float:
        return _clamp(lim, name, value_deg, limit_margin_deg)

    def solve(joints: dict[str, float], names: Sequence[str], residual) -> dict[str, float]:
        return solve_joints(joints, names, residual, lim, limit_margin_deg, iterations)

    p = np.asarray(fixation_root, dtype=float).reshape(3)
    j = {n: 0.0 for n in TORSO_JOINT_NAMES + NECK_JOINT_NAMES + EYE_JOINT_NAMES}
    j.update(base_joints_deg)
    j["eyes_tilt"] = j["eyes_version"] = 0.0
    # the neck starts where it is (straight when the base joints do not name it)
    head = head_center_pose(geom, j)[:3, 3]
    dist = float(np.linalg.norm(p - head))
    j["eyes_vergence"] = clamp("eyes_vergence", math.degrees(2.0 * math.atan2(_EYE_HALF_BASELINE_M, max(dist, 1e-3))))

    def cyclopean(jj: dict[str, float]) -> np.ndarray:
        e = eye_normalised(geom, jj, p)
        return np.array([0.5 * (e[0] + e[2]), 0.5 * (e[1] + e[3])])

    full = solve(j, _GAZE_NECK, cyclopean)
    for n, jit in zip(_GAZE_NECK, neck_jitter_deg, strict=True):
        j[n] = clamp(n, neck_share * full[n] + jit)
    return solve(j, EYE_JOINT_NAMES, lambda jj: eye_normalised(geom, jj, p))


class GazeSolver:
    """Neck and eye angles that look at a point, on a nominal humanoid geometry.

    The eyes are solved in closed form: both eye centres lie on the tilt axis (the z axis of the
    frame after the neck yaw, at ``d = -/+ 0.034`` m), and with the iCub's DH conventions the optical
    axis in that frame is ``(-cos pan cos tilt, -cos pan sin tilt, sin pan)``, so
    ``tilt = atan2(-u_y, -u_x)`` (the same for both eyes) and ``pan = asin(u_z)`` for the unit
    direction ``u`` from each eye centre to the point. The neck is found by Gauss-Newton on the eye
    angles that fixation would need (tilt and version toward zero), with the torso part of the chain
    computed once. ``limits_deg`` bound every solved joint (defaults: the real robot's).
    """

    def __init__(
        self,
        geom: HumanoidGeometry = NOMINAL_HUMANOID,
        camera: CameraIntrinsics = NOMINAL_CAMERA,
        limits_deg: Mapping[str, tuple[float, float]] | None = None,
    ) -> None:
        self.geom = geom
        self.camera = camera
        self.limits = dict(HUMANOID_JOINT_LIMITS_DEG)
        if limits_deg:
            self.limits.update({k: (float(v[0]), float(v[1])) for k, v in limits_deg.items()})
        self._h0 = geom.h0_matrix()
        self._chain_links = [*geom.torso_links, geom.eye_torso_yaw_link, *geom.neck_links]
        self._eye_links = {"left": geom.left_eye_links, "right": geom.right_eye_links}
        o = geom.offset_deg
        self._off = {n: o(n) for n in (*HUMANOID_JOINT_NAMES, *EYE_OFFSET_NAMES)}
        self._eye_d = {eye: float(links[0].d_m) for eye, links in self._eye_links.items()}

    # chain pieces -------------------------------------------------------------------------------

    def _torso_frame(self, j: Mapping[str, float]) -> np.ndarray:
        t = self._h0
        for link, n in zip(self._chain_links[:3], TORSO_JOINT_NAMES, strict=True):
            t = t @ dh_transform(link, math.radians(j.get(n, 0.0) + self._off[n]))
        return t

    def _head_from_torso(self, torso: np.ndarray, j: Mapping[str, float]) -> np.ndarray:
        t = torso
        for link, n in zip(self._chain_links[3:], NECK_JOINT_NAMES, strict=True):
            t = t @ dh_transform(link, math.radians(j.get(n, 0.0) + self._off[n]))
        return t

    def head_frame(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        """``root_T_head``: the frame after the neck yaw (where both eye chains branch off)."""
        return self._head_from_torso(self._torso_frame(joints_deg), joints_deg)

    def eye_poses(self, head: np.ndarray, joints_deg: Mapping[str, float]) -> dict[str, np.ndarray]:
        """``root_T_eye`` of both eyes given the head frame and the eye joints."""
        j = joints_deg
        o = self._off
        out = {}
        for eye, sign in (("left", 1.0), ("right", -1.0)):
            tilt = j.get("eyes_tilt", 0.0) + o["eyes_tilt"] + o[f"{eye}_eye_tilt"]
            pan = (j.get("eyes_version", 0.0) + sign * 0.5 * j.get("eyes_vergence", 0.0) + o["eyes_version"]
                   + sign * 0.5 * o["eyes_vergence"] + o[f"{eye}_eye_pan"])
            l_tilt, l_pan = self._eye_links[eye]
            out[eye] = head @ dh_transform(l_tilt, math.radians(tilt)) @ dh_transform(l_pan, math.radians(pan))
        return out

    def eye_angles(self, head: np.ndarray, p_root: np.ndarray) -> dict[str, float]:
        """Tilt, version and vergence (commanded degrees) that fixate ``p_root`` from ``head``."""
        r = head[:3, :3]
        q = r.T @ (np.asarray(p_root, dtype=float) - head[:3, 3])
        qx, qy, qz = float(q[0]), float(q[1]), float(q[2])
        o = self._off
        pans = {}
        tilt_sum = 0.0
        for eye in ("left", "right"):
            uz = qz - self._eye_d[eye]
            norm = math.sqrt(qx * qx + qy * qy + uz * uz) or 1e-9
            tilt_sum += math.degrees(math.atan2(-qy, -qx)) - o[f"{eye}_eye_tilt"]
            pans[eye] = math.degrees(math.asin(max(-1.0, min(1.0, uz / norm)))) - o[f"{eye}_eye_pan"]
        tilt = 0.5 * tilt_sum - o["eyes_tilt"]
        tilt = (tilt + 180.0) % 360.0 - 180.0
        version = 0.5 * (pans["left"] + pans["right"]) - o["eyes_version"]
        vergence = (pans["left"] - pans["right"]) - o["eyes_vergence"]
        return {"eyes_tilt": tilt, "eyes_version": version, "eyes_vergence": vergence}

    # solving ------------------------------------------------------------------------------------

    def look_at(
        self,
        base_joints_deg: Mapping[str, float],
        fixation_root: Sequence[float] | np.ndarray,
        neck_share: float = 1.0,
        neck_jitter_deg: tuple[float, float] = (0.0, 0.0),
        iterations: int = 10,
    ) -> dict[str, float]:
        """Every humanoid joint: ``base_joints_deg`` (torso, neck roll, arm) plus the neck pitch and
        yaw (``neck_share`` of the head turn that brings the eyes' tilt and version to zero, plus
        jitter, within the limits) and the eye tilt, version and vergence that fixate
        ``fixation_root`` (NOT clipped: the caller checks them against the limits)."""
        p = np.asarray(fixation_root, dtype=float).reshape(3)
        j = dict.fromkeys(HUMANOID_JOINT_NAMES, 0.0)
        j.update({k: float(v) for k, v in base_joints_deg.items()})
        torso = self._torso_frame(j)
        neck = np.array([0.0, 0.0])

        def residual(v: np.ndarray) -> np.ndarray:
            jj = {**j, "neck_pitch": float(v[0]), "neck_yaw": float(v[1])}
            e = self.eye_angles(self._head_from_torso(torso, jj), p)
            return np.array([e["eyes_tilt"], e["eyes_version"]])

        # Chord method: the Jacobian once at the start (the map is close to linear), then one
        # evaluation per step.
        h = 0.05
        r = residual(neck)
        jac = np.empty((2, 2))
        for c in range(2):
            dv = neck.copy()
            dv[c] += h
            jac[:, c] = (residual(dv) - r) / h
        try:
            jinv = np.linalg.inv(jac)
        except np.linalg.LinAlgError:
            jinv = -np.eye(2)
        for _ in range(iterations):
            step = np.clip(-(jinv @ r), -30.0, 30.0)
            neck = neck + step
            for c, n in enumerate(_GAZE_NECK):
                neck[c] = float(np.clip(neck[c], *self.limits[n]))
            if float(np.max(np.abs(step))) < 1e-3:
                break
            r = residual(neck)
        for c, (n, jit) in enumerate(zip(_GAZE_NECK, neck_jitter_deg, strict=True)):
            j[n] = float(np.clip(neck_share * neck[c] + jit, *self.limits[n]))
        j.update(self.eye_angles(self._head_from_torso(torso, j), p))
        return j

    def project(self, joints_deg: Mapping[str, float], points_root: np.ndarray) -> dict[str, np.ndarray]:
        """Nominal pixel coordinates (N,2) of root points in each eye (NaN behind the camera)."""
        pts = np.asarray(points_root, dtype=float).reshape(-1, 3)
        eyes = self.eye_poses(self.head_frame(joints_deg), joints_deg)
        out = {}
        for eye, t in eyes.items():
            pe = (pts - t[:3, 3]) @ t[:3, :3]
            behind = pe[:, 2] <= 1e-3
            pe[behind, 2] = 1.0
            uv = self.camera.project(pe)
            uv[behind] = np.nan
            out[eye] = uv
        return out

    def block_in_view(self, joints_deg: Mapping[str, float], p_root: Sequence[float] | np.ndarray,
                      margin_px: float) -> bool:
        """True when the 8 corners of the block at ``p_root`` project at least ``margin_px`` inside
        both nominal images."""
        c = np.asarray(p_root, dtype=float).reshape(3)
        corners = c + BLOCK_HALF_M * _CUBE
        w, h = self.camera.width_px, self.camera.height_px
        for uv in self.project(joints_deg, corners).values():
            if not np.all(np.isfinite(uv)):
                return False
            if (uv[:, 0].min() < margin_px or uv[:, 0].max() > w - 1 - margin_px or uv[:, 1].min() < margin_px
                    or uv[:, 1].max() > h - 1 - margin_px):
                return False
        return True


_CUBE = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
