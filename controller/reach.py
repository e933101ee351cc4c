"""Operational-space reaching with the humanoid's left arm, driven by the live localiser.

The controller moves the hand so that a fixed point of it, the *grasp point*, ends at the object's
estimated centre, with the palm facing up under the object:

* **Task.** The grasp point's position (3 rows of the palm Jacobian, shifted to that point) and the
  hand's orientation (3 rows): the palm normal toward ``+z`` of the root frame and the hand's axis
  (wrist -> fingertips) horizontal, pointing from the shoulder toward the target. Orientation rows
  are weighted down (``rotation_weight_m``), so that where both cannot be had the position wins.
* **Damped least squares** on the NOMINAL kinematics (``controller.kinematics``), with the damping
  raised near singularities, a null-space pull toward a preferred posture, and joint limits met by
  saturation in the null space (a joint that would pass its braking-distance limit is fixed at
  that limit and the task is re-solved with the others).
* **Smoothing.** The joint velocity asked by the least squares goes through an online ruckig
  instance (velocity interface, one update per tick) under the profile's acceleration and jerk
  limits; the positions it integrates are streamed to the arm's joint bus in position-direct mode,
  at a fixed control rate on the ``Clock``.
* **Target.** Every tick the controller asks a :class:`TargetSource`. :class:`FixedTarget` gives a
  point directly; :class:`VisualTarget` grabs stereo pairs, detects the object, runs the localiser
  on the features and the encoders, filters the estimates (:class:`TargetFilter`: median, outlier
  gate, alpha-beta tracker), asks the reachability classifier and drives the gaze. Nothing in this
  module knows the true position of anything.
* **Hand correction.** The nominal arm model puts the hand a centimetre or so from where the real
  arm has it, and no arm calibration is assumed. With a marker detector and a
  :class:`HandCorrection`, :class:`VisualTarget` also finds the marker on the hand
  (``drivers.kinematics.HandMarker``, a cube of the block's size), places it with the same
  localiser, and measures the offset between that placement and the nominal forward kinematics of
  the marker. The controller steers the nominal grasp point plus the offset onto the block's
  estimate: the arm model's error cancels, and so does the part of the localiser's error that the
  block and the nearby marker share. The offset is measured at the pre-grasp point (the hand is
  held there until it is) and kept up to date while the marker is in view; when the block hides
  it during the final close-in, the last offset is applied feed-forward.
* **Phases.** ``look`` (hold the arm, keep looking, until the estimate is steady, not an
  extrapolation, classified reachable and feasible for the nominal arm, its pre-grasp and final
  poses clear for the guard) -> ``via`` (to a point well behind and below the target) ->
  ``approach`` (to a pre-grasp point behind and below it) -> [``pregrasp``: held there until the
  hand's offset is measured, with a hand correction] -> ``close`` (slowly in to the target) ->
  ``reached`` when the (corrected) grasp point stays within tolerance of the estimate (with a hand
  correction: and the hand has been seen where it settled, unless it stays hidden); or ``timeout``,
  ``guard_stop`` (the collision guard, on the measured and braking-ahead positions),
  ``unreachable``, ``not_seen``, ``extrapolation``.

Palm-to-block distance (how a reach is scored): the distance between the grasp point (a point fixed
in the palm frame, see :class:`GraspGeometry`) and the block's centre. The grasp point lies above
the palm's surface by half the block's size plus a stand-off of 8 mm: a grasp point at the block's
centre leaves the palm just under the block's bottom face, so the palm touches the block as soon as
the hand errs a little upward and enters it only by what it errs beyond that. Touching the block
with the palm is the goal; the guard gives that pair (and the hand against the gripper right behind
the block) margins of their own, sized from the nominal capsules at the grasp, and keeps every other
pair (the arm against the placer's links, base and the table) at its margin.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from calibrationless.features import JOINT_NAMES, feature_vector
from calibrationless.vision import DetectionStatus
from controller.gaze import GazeServo
from controller.kinematics import HUMANOID_OUTLINE
from drivers.base import Clock, DeviceError
from drivers.kinematics import (
    ARM_JOINT_NAMES,
    HUMANOID_HOME_DEG,
    HUMANOID_JOINT_LIMITS_DEG,
    HUMANOID_JOINT_NAMES,
    HUMANOID_MAX_ACCEL_DEG_S2,
    HUMANOID_MAX_SPEED_DEG_S,
    NOMINAL_HAND_MARKER,
    NOMINAL_HUMANOID,
    NOMINAL_KATANA,
    TORSO_JOINT_NAMES,
    HandMarker,
    HumanoidGeometry,
)

log = logging.getLogger(__name__)

ARM: tuple[str, ...] = ARM_JOINT_NAMES
_UP = np.array([0.0, 0.0, 1.0])


class ReachError(ValueError):
    """Bad reach input (configuration, target, devices); one line naming the problem."""


# --------------------------------------------------------------------------------------------------
# the hand


@dataclass(frozen=True)
class GraspGeometry:
    """Where the object should end up relative to the hand, in the palm frame (metres, unit vectors).

    ``grasp_point_m``: the point that should coincide with the object's centre; ``normal``: the
    palm's normal (the side of the hand that meets the object); ``axis``: the hand's long axis from
    the wrist toward the fingertips.
    """

    grasp_point_m: tuple[float, float, float]
    normal: tuple[float, float, float]
    axis: tuple[float, float, float]

    @classmethod
    def for_block(
        cls,
        geom: HumanoidGeometry = NOMINAL_HUMANOID,
        block_size_m: float = NOMINAL_KATANA.block_size_m,
        along_m: float = 0.045,
        standoff_m: float = 0.008,
        hand_half_thickness_m: float = HUMANOID_OUTLINE["hand_half_m"][1],
    ) -> GraspGeometry:
        """The hand of an iCub-like model (a box from the wrist to just past the palm frame, 3 cm
        thick along the palm frame's y) holding a cube of ``block_size_m`` on the side facing -y of
        the palm frame (up when the hand is flat and forward, as at the home posture).

        The object's centre sits ``along_m`` from the middle of the hand toward the fingertips
        (so the hand does not reach under whatever holds the object from behind), half the block
        plus ``standoff_m`` above the palm's surface: a hand placed exactly leaves the palm that far
        under the block, and one that errs upward touches it before anything else.
        """
        last = geom.left_arm_links[-1]
        wrist = np.array([-last.a_m, 0.0, -last.d_m])  # wrist centre in the palm frame (last DH link)
        axis = -wrist / np.linalg.norm(wrist)
        normal = np.array([0.0, -1.0, 0.0])
        centre = 0.5 * wrist
        g = centre + along_m * axis + (hand_half_thickness_m + 0.5 * block_size_m + standoff_m) * normal
        return cls(tuple(float(v) for v in g), tuple(float(v) for v in normal), tuple(float(v) for v in axis))


def grasp_point_root(root_T_palm: np.ndarray, grasp: GraspGeometry) -> np.ndarray:
    """The grasp point in the root frame for a palm pose (4,4)."""
    return root_T_palm[:3, :3] @ np.asarray(grasp.grasp_point_m) + root_T_palm[:3, 3]


def hand_axes_root(root_T_palm: np.ndarray, grasp: GraspGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(palm normal, hand axis) in the root frame."""
    r = root_T_palm[:3, :3]
    return r @ np.asarray(grasp.normal), r @ np.asarray(grasp.axis)


def desired_axis(shoulder_root_m: np.ndarray, target_root_m: np.ndarray) -> np.ndarray:
    """The hand axis wanted at a target: horizontal, from the shoulder toward the target."""
    d = np.asarray(target_root_m, dtype=float) - np.asarray(shoulder_root_m, dtype=float)
    d[2] = 0.0
    n = float(np.linalg.norm(d))
    if n < 1e-6:
        return np.array([-1.0, 0.0, 0.0])  # straight ahead (root x points backward)
    return d / n


# --------------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class ReachConfig:
    """How the reach behaves. Distances in metres, times in seconds, angles in degrees."""

    rate_hz: float = 50.0
    timeout_s: float = 15.0  # the whole reach, looking included
    look_timeout_s: float = 6.0  # give up if no usable estimate came in this long
    lost_timeout_s: float = 1.5  # after starting, give up when the object is not seen this long
    approach_speed_m_s: float = 0.3
    close_speed_m_s: float = 0.08
    position_gain_per_s: float = 4.0
    rotation_gain_per_s: float = 3.0
    max_angular_speed_rad_s: float = 1.2
    rotation_weight_m: float = 0.08  # 1 rad of orientation error weighs as much as this many metres
    damping_m: float = 0.01  # least-squares damping far from singularities
    damping_max_m: float = 0.06  # ... raised to this at a singularity
    singular_value_threshold: float = 0.04
    null_gain_per_s: float = 0.6  # pull toward the preferred posture, in the null space of the task
    joint_margin_deg: float = 2.0  # distance kept from the joint limits
    velocity_scale: float = 0.9  # share of the joint speed limits the reach uses
    acceleration_scale: float = 0.8
    pregrasp_back_m: float = 0.05  # pre-grasp: this far back along the hand axis ...
    pregrasp_below_m: float = 0.035  # ... and this far below the target
    pregrasp_tolerance_m: float = 0.012
    # The way in: first down beside the workspace (toward root y = side_y_m, left of it for the left
    # arm; None: straight to the next waypoint), then to a point via_below_m under the pre-grasp point,
    # then to the pre-grasp point; neither lower than via_min_z_m (the grasp point's height: the hand
    # is 3.5 cm under it and the table top 10 cm below root).
    side_y_m: float | None = -0.40
    via_below_m: float = 0.03
    via_min_z_m: float = 0.01
    via_tolerance_m: float = 0.03
    tolerance_m: float = 0.003  # nominal grasp point to the estimate, to call the reach done
    orientation_tolerance_deg: float = 25.0
    orientation_deadband_deg: float = 5.0  # closer than this to the wanted orientation is good enough
    settle_s: float = 0.15  # within tolerance and nearly still for this long
    settle_speed_deg_s: float = 2.0
    steady_frames: int = 3  # consecutive usable estimates needed before starting
    feasibility_check: bool = True  # nominal IK check of the target before starting
    # With a hand correction the nominal arm need only come this near the target (the arm model's
    # error that the correction takes out), and waits at the pre-grasp point at most this long for it.
    hand_error_allowance_m: float = 0.015
    pregrasp_hold_s: float = 1.5
    guard_every: int = 1  # guard checks every this many ticks
    placer_period_s: float = 0.05  # how often the placer's measured position is refreshed
    preferred_deg: Mapping[str, float] = field(default_factory=lambda: {n: HUMANOID_HOME_DEG[n] for n in ARM})

    def validate(self) -> ReachConfig:
        positive = (
            "rate_hz", "timeout_s", "look_timeout_s", "lost_timeout_s", "approach_speed_m_s", "close_speed_m_s",
            "position_gain_per_s", "rotation_gain_per_s", "max_angular_speed_rad_s", "damping_m", "damping_max_m",
            "singular_value_threshold", "velocity_scale", "acceleration_scale", "pregrasp_tolerance_m",
            "tolerance_m", "orientation_tolerance_deg", "placer_period_s",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ReachError(f"ReachConfig.{name}: must be a finite number > 0 (got {v!r})")
        for name in ("rotation_weight_m", "null_gain_per_s", "joint_margin_deg", "pregrasp_back_m",
                     "orientation_deadband_deg", "pregrasp_below_m", "settle_s", "settle_speed_deg_s",
                     "via_below_m", "via_tolerance_m", "hand_error_allowance_m", "pregrasp_hold_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ReachError(f"ReachConfig.{name}: must be a finite number >= 0 (got {v!r})")
        if self.velocity_scale > 1 or self.acceleration_scale > 1:
            raise ReachError("ReachConfig.velocity_scale and acceleration_scale: must be <= 1")
        if self.side_y_m is not None and not math.isfinite(self.side_y_m):
            raise ReachError(f"ReachConfig.side_y_m: must be finite or None (got {self.side_y_m!r})")
        if self.steady_frames < 1 or self.guard_every < 1:
            raise ReachError("ReachConfig: steady_frames and guard_every must be >= 1")
        unknown = set(self.preferred_deg) - set(ARM)
        if unknown:
            raise ReachError(f"ReachConfig.preferred_deg: not left-arm joints: {sorted(unknown)}")
        return self


@dataclass(frozen=True)
class ArmLimits:
    """Position, velocity, acceleration and jerk limits of the arm joints (ARM order; deg units)."""

    min_deg: np.ndarray
    max_deg: np.ndarray
    velocity_deg_s: np.ndarray
    acceleration_deg_s2: np.ndarray
    jerk_deg_s3: np.ndarray

    @classmethod
    def from_profile(cls, limits: Mapping[str, Any]) -> ArmLimits:
        """From a profile's / workcell's ``[limits.*]`` tables (``JointLimits`` per joint)."""
        missing = [n for n in ARM if n not in limits]
        if missing:
            raise ReachError(f"profile limits: no [limits.{missing[0]}] table for the left arm")
        rows = np.array([[limits[n].min_deg, limits[n].max_deg, limits[n].max_speed_deg_s, limits[n].max_accel_deg_s2,
                          limits[n].max_jerk_deg_s3] for n in ARM], dtype=float)
        return cls(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4])

    @classmethod
    def nominal(cls) -> ArmLimits:
        """The nominal arm: the real robot's ranges, the simulated servos' speeds and accelerations."""
        lo = np.array([HUMANOID_JOINT_LIMITS_DEG[n][0] for n in ARM])
        hi = np.array([HUMANOID_JOINT_LIMITS_DEG[n][1] for n in ARM])
        v = np.array([HUMANOID_MAX_SPEED_DEG_S[n] for n in ARM])
        a = np.array([HUMANOID_MAX_ACCEL_DEG_S2[n] for n in ARM])
        return cls(lo, hi, v, a, 10.0 * a)


# --------------------------------------------------------------------------------------------------
# damped least squares with joint limits


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of 3-vectors (or rows of (N, 3) arrays); ``np.cross`` is slow on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


class ArmModel:
    """Forward kinematics and palm Jacobian of the arm chain, one configuration at a time.

    The fast path of the control loop (a few tens of microseconds); the same chain as
    ``controller.kinematics.HumanoidKinematics`` (iKin's torso and left-arm DH rows, joint zero
    offsets of the geometry added), checked against it in the tests. Pass a robot's true geometry
    to compute what that robot's hand really does.
    """

    def __init__(self, geom: HumanoidGeometry = NOMINAL_HUMANOID) -> None:
        self.geom = geom
        links = [*geom.torso_links, geom.arm_torso_yaw_link, *geom.left_arm_links]
        names = (*TORSO_JOINT_NAMES, *ARM)
        self._h0 = geom.h0_matrix()
        self._a = [lk.a_m for lk in links]
        self._d = [lk.d_m for lk in links]
        self._ca = [math.cos(lk.alpha_rad) for lk in links]
        self._sa = [math.sin(lk.alpha_rad) for lk in links]
        self._off = [lk.offset_rad + math.radians(geom.offset_deg(n)) for lk, n in zip(links, names, strict=True)]
        self._torso_idx = [HUMANOID_JOINT_NAMES.index(n) for n in TORSO_JOINT_NAMES]

    def torso_deg(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        return np.array([float(joints_deg.get(n, 0.0)) for n in TORSO_JOINT_NAMES])

    def frames(self, torso_deg: Sequence[float], arm_deg: Sequence[float]) -> list[np.ndarray]:
        """11 root frames: H0, after torso pitch, roll, yaw (shoulder base), after each arm joint (last: palm)."""
        q = [*torso_deg, *arm_deg]
        t = self._h0
        out = [t]
        for k in range(10):
            th = math.radians(q[k]) + self._off[k]
            ct, st = math.cos(th), math.sin(th)
            ca, sa, a = self._ca[k], self._sa[k], self._a[k]
            m = np.array(((ct, -st * ca, st * sa, a * ct), (st, ct * ca, -ct * sa, a * st), (0.0, sa, ca, self._d[k]),
                          (0.0, 0.0, 0.0, 1.0)))
            t = t @ m
            out.append(t)
        return out

    def palm_pose(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        return self.frames(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM])[-1]

    def shoulder(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The shoulder's centre (root, m)."""
        return self.frames(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM])[5][:3, 3]

    def task(
        self, torso_deg: Sequence[float], arm_deg: Sequence[float], grasp: GraspGeometry
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(grasp point, palm normal, hand axis, Jacobian (6, 7) of the grasp point per rad, shoulder)."""
        f = self.frames(torso_deg, arm_deg)
        palm = f[-1]
        r = palm[:3, :3]
        g = palm[:3, 3] + r @ np.asarray(grasp.grasp_point_m)
        z = np.array([f[k][:3, 2] for k in range(3, 10)])
        o = np.array([f[k][:3, 3] for k in range(3, 10)])
        jac = np.empty((6, 7))
        jac[:3] = _cross(z, g - o).T  # linear velocity of the grasp point itself
        jac[3:] = z.T
        return g, r @ np.asarray(grasp.normal), r @ np.asarray(grasp.axis), jac, f[5][:3, 3]


def _model(kinematics: ArmModel | HumanoidGeometry | None) -> ArmModel:
    if kinematics is None:
        return ArmModel()
    if isinstance(kinematics, ArmModel):
        return kinematics
    if isinstance(kinematics, HumanoidGeometry):
        return ArmModel(kinematics)
    raise ReachError(f"kinematics: expected an ArmModel or a HumanoidGeometry, got {type(kinematics).__name__}")


def orientation_error(
    n: np.ndarray, a: np.ndarray, n_des: np.ndarray, a_des: np.ndarray, deadband_rad: float = 0.0
) -> np.ndarray:
    """A rotation vector (rad, root frame) that turns (n, a) toward (n_des, a_des).

    With a dead band, an error smaller than ``deadband_rad`` asks for nothing and a larger one only
    for what exceeds it: the orientation is a loose goal, the position is the task.
    """
    e = 0.5 * (_cross(n, n_des) + _cross(a, a_des))
    if deadband_rad > 0.0:
        mag = float(np.linalg.norm(e))
        e = e * (max(0.0, 1.0 - deadband_rad / mag) if mag > 1e-12 else 0.0)
    return e


def dls_solve(
    jac: np.ndarray,
    task: np.ndarray,
    weights: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    damping: float,
    null: np.ndarray | None = None,
) -> np.ndarray:
    """Joint step x minimising ``|W (J x - task)|^2 + damping^2 |x|^2`` with ``lower <= x <= upper``.

    Saturation in the null space: solve; if a joint leaves its box, fix the worst one at its bound,
    take its motion out of the task and solve again with the others. ``null`` (a joint step) is
    added in the null space of the (weighted) task of the free joints.
    """
    n = jac.shape[1]
    jw = jac * weights[:, None]
    tw = task * weights
    free = np.ones(n, dtype=bool)
    fixed = np.zeros(n)
    lam2 = damping * damping
    eye_m = np.eye(jw.shape[0])
    x = np.zeros(n)
    for _ in range(n + 1):
        jf = jw * free[None, :]
        rhs = tw - jw @ fixed
        a = jf @ jf.T + lam2 * eye_m
        y = np.linalg.solve(a, rhs)
        x = fixed + jf.T @ y
        if null is not None:
            z = null * free
            # (I - J^+ J) z with the damped pseudo-inverse of the free columns
            x = x + z - jf.T @ np.linalg.solve(a, jf @ z)
        over = np.maximum(x - upper, 0.0) + np.maximum(lower - x, 0.0)
        over[~free] = 0.0
        if not np.any(over > 1e-12):
            return x
        k = int(np.argmax(over))
        free[k] = False
        fixed[k] = min(max(x[k], lower[k]), upper[k])
        if not free.any():
            break
    return np.clip(x, lower, upper)


def adaptive_damping(jac: np.ndarray, cfg: ReachConfig) -> float:
    """The damping for this Jacobian: ``damping_m`` away from singularities, rising to
    ``damping_max_m`` as the smallest singular value of the position rows goes to zero."""
    s_min = float(np.linalg.svd(jac[:3], compute_uv=False)[-1])
    eps = cfg.singular_value_threshold
    if s_min >= eps:
        return cfg.damping_m
    f = 1.0 - (s_min / eps) ** 2
    return math.sqrt(cfg.damping_m**2 + f * (cfg.damping_max_m**2 - cfg.damping_m**2))


@dataclass
class IKResult:
    """Offline inverse kinematics: the joint angles (deg, ARM order), and how close they came."""

    q_deg: np.ndarray
    position_error_m: float
    orientation_error_deg: float
    iterations: int
    converged: bool

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(ARM, self.q_deg, strict=True)}


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(np.dot(u, v), -1.0, 1.0))))


def solve_ik(
    target_m: Sequence[float],
    base_joints_deg: Mapping[str, float],
    kinematics: ArmModel | HumanoidGeometry | None = None,
    grasp: GraspGeometry | None = None,
    config: ReachConfig | None = None,
    limits: ArmLimits | None = None,
    start_deg: Mapping[str, float] | None = None,
    tolerance_m: float = 0.002,
    orientation_tolerance_deg: float | None = None,
    iterations: int = 120,
    restarts: Sequence[Mapping[str, float]] = (),
) -> IKResult:
    """Arm angles that put the grasp point at ``target_m`` with the reach orientation.

    The same damped least squares as the controller, iterated offline from ``start_deg`` (default:
    the arm joints of ``base_joints_deg``), then from each of ``restarts`` until one converges.
    ``kinematics`` defaults to the nominal model; pass a robot's true geometry to ask whether
    that robot can reach a point. ``converged``: position within ``tolerance_m`` and orientation
    within ``orientation_tolerance_deg`` (default: the config's), inside the joint limits less the
    margin.
    """
    hk = _model(kinematics)
    grasp = grasp or GraspGeometry.for_block()
    cfg = (config or ReachConfig()).validate()
    lim = limits or ArmLimits.nominal()
    tol_deg = cfg.orientation_tolerance_deg if orientation_tolerance_deg is None else orientation_tolerance_deg
    target = np.asarray(target_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(target)):
        raise ReachError(f"solve_ik: target {target.tolist()} is not finite")
    lo = lim.min_deg + cfg.joint_margin_deg
    hi = lim.max_deg - cfg.joint_margin_deg
    base = {n: float(base_joints_deg.get(n, 0.0)) for n in HUMANOID_JOINT_NAMES}
    starts = [start_deg if start_deg is not None else base, *restarts]
    pref = np.array([cfg.preferred_deg.get(n, 0.5 * (lo[i] + hi[i])) for i, n in enumerate(ARM)])
    weights = np.array([1.0, 1.0, 1.0, cfg.rotation_weight_m, cfg.rotation_weight_m, cfg.rotation_weight_m])
    best: IKResult | None = None
    torso = hk.torso_deg(base)
    db = math.radians(cfg.orientation_deadband_deg)
    for s in starts:
        q = np.clip(np.array([float(s.get(n, base[n])) for n in ARM]), lo, hi)
        it = best_it = 0
        best_dist = math.inf
        for it in range(1, iterations + 1):  # noqa: B007 (the count is reported)
            g, nrm, ax, jg, shoulder = hk.task(torso, q, grasp)
            e_p = target - g
            e_r = orientation_error(nrm, ax, _UP, desired_axis(shoulder, target), db)
            dist = float(np.linalg.norm(e_p))
            if dist > 0.05:
                e_p = e_p * (0.05 / dist)
            task = np.concatenate([e_p, np.clip(e_r, -0.3, 0.3)])
            # the posture pull only while far: near the goal it would bias the solution
            null = 0.05 * np.radians(pref - q) if dist > 0.005 else None
            dq = dls_solve(jg, task, weights, np.maximum(np.radians(lo - q), -0.3), np.minimum(np.radians(hi - q), 0.3),
                           adaptive_damping(jg, cfg), null)
            q = np.clip(q + np.degrees(dq), lo, hi)
            if dist < 0.25 * tolerance_m and float(np.max(np.abs(dq))) < 1e-4:
                break
            # stalled far from the goal (a limit or the arm's length in the way): give up on this start
            if dist < best_dist - 5e-4:
                best_dist, best_it = dist, it
            elif it - best_it > 15:
                break
        g, nrm, ax, _, shoulder = hk.task(torso, q, grasp)
        pos_err = float(np.linalg.norm(target - g))
        rot_err = max(_angle_deg(nrm, _UP), _angle_deg(ax, desired_axis(shoulder, target)))
        res = IKResult(q.copy(), pos_err, rot_err, it, pos_err <= tolerance_m and rot_err <= tol_deg)
        if best is None or (res.converged and not best.converged) or (
            res.converged == best.converged and res.position_error_m < best.position_error_m
        ):
            best = res
        if res.converged:
            break
    assert best is not None
    return best


# --------------------------------------------------------------------------------------------------
# the target


@dataclass(frozen=True)
class TargetEstimate:
    """What a target source says at one tick.

    ``status``: "ok" (``position_m`` usable), "not_seen", "extrapolation" (the localiser's input is
    outside its training range), "unsteady" (too few agreeing estimates yet). ``reachable``: the
    classifier's verdict (None: no classifier); ``probability``: its output; ``fresh``: a new
    measurement came in this tick; ``out_of_reach``: the classifier is below its abort threshold;
    ``hand_offset_m``: where the cameras see the hand less where the nominal arm model puts it
    (root frame, m; None until the hand has been seen steadily).
    """

    status: str
    position_m: np.ndarray | None = None
    reachable: bool | None = None
    probability: float | None = None
    fresh: bool = False
    t_s: float = float("nan")
    out_of_reach: bool = False  # the classifier is sure enough that it is out of reach to stop a reach
    hand_offset_m: np.ndarray | None = None  # seen minus nominal hand position (HandCorrection), if known

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.position_m is not None


class TargetSource(Protocol):
    def poll(self, now_s: float, joints_deg: Mapping[str, float]) -> TargetEstimate: ...


class FixedTarget:
    """A target given directly (root frame, m): no vision, no classifier."""

    def __init__(self, position_m: Sequence[float]) -> None:
        p = np.asarray(position_m, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ReachError(f"target must be 3 finite coordinates in metres, got {list(position_m)!r}")
        self.position_m = p

    def poll(self, now_s: float, joints_deg: Mapping[str, float]) -> TargetEstimate:
        return TargetEstimate("ok", self.position_m.copy(), None, None, True, now_s)


class TargetFilter:
    """Robust tracking of a noisy position estimate.

    Each measurement first passes an outlier gate (farther than ``gate_m`` from the prediction is
    rejected, unless ``reset_after`` such rejections come in a row: the object really moved, and
    the filter restarts there); the median of the last ``window`` accepted measurements, each moved
    to the present with the tracked velocity (so that a moving object's median does not lag), then
    feeds an alpha-beta tracker (position and velocity), whose speed is capped at ``max_speed_m_s``.
    ``estimate(t)`` predicts to time ``t``.
    """

    def __init__(
        self,
        window: int = 5,
        gate_m: float = 0.03,
        reset_after: int = 4,
        alpha: float = 0.5,
        beta: float = 0.08,
        max_speed_m_s: float = 0.15,
        min_count: int = 3,
    ) -> None:
        if window < 1 or reset_after < 1 or min_count < 1:
            raise ReachError("TargetFilter: window, reset_after and min_count must be >= 1")
        if not (0 < alpha <= 1 and 0 <= beta < 2 and gate_m > 0 and max_speed_m_s >= 0):
            raise ReachError("TargetFilter: need 0 < alpha <= 1, 0 <= beta < 2, gate_m > 0, max_speed_m_s >= 0")
        self.window, self.gate_m, self.reset_after = int(window), float(gate_m), int(reset_after)
        self.alpha, self.beta = float(alpha), float(beta)
        self.max_speed_m_s, self.min_count = float(max_speed_m_s), int(min_count)
        self.reset()

    def reset(self) -> None:
        self._recent: deque[tuple[float, np.ndarray]] = deque(maxlen=self.window)
        self._rejected: list[tuple[float, np.ndarray]] = []
        self.x: np.ndarray | None = None
        self.v = np.zeros(3)
        self.t: float | None = None
        self.accepted = 0
        self.rejected = 0

    @property
    def count(self) -> int:
        return len(self._recent)

    @property
    def steady(self) -> bool:
        return self.x is not None and len(self._recent) >= self.min_count

    def estimate(self, t_s: float) -> np.ndarray | None:
        if self.x is None or self.t is None:
            return None
        return self.x + self.v * max(0.0, t_s - self.t)

    def update(self, p_m: np.ndarray, t_s: float) -> bool:
        """Feed a measurement; False if it was gated out."""
        p = np.asarray(p_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            return False
        pred = self.estimate(t_s)
        if pred is not None and float(np.linalg.norm(p - pred)) > self.gate_m:
            self._rejected.append((t_s, p))
            self.rejected += 1
            if len(self._rejected) < self.reset_after:
                return False
            # several in a row agree elsewhere: restart from them
            rejected = list(self._rejected)
            self.reset()
            for tq, q in rejected:
                self._recent.append((tq, q))
            self.x = np.median(np.array([q for _, q in rejected]), axis=0)
            self.t = t_s
            self.accepted = len(rejected)
            return True
        self._rejected.clear()
        self._recent.append((t_s, p))
        self.accepted += 1
        med = np.median(np.array([q + self.v * (t_s - tq) for tq, q in self._recent]), axis=0)
        if self.x is None or self.t is None:
            self.x, self.t = med, t_s
            return True
        dt = max(t_s - self.t, 1e-6)
        pred = self.x + self.v * dt
        r = med - pred
        self.x = pred + self.alpha * r
        self.v = self.v + (self.beta / dt) * r
        sp = float(np.linalg.norm(self.v))
        if sp > self.max_speed_m_s > 0:
            self.v *= self.max_speed_m_s / sp
        elif self.max_speed_m_s == 0:
            self.v[:] = 0.0
        self.t = t_s
        return True


class HandCorrection:
    """The nominal arm model's error at the hand, measured by the cameras (no arm calibration).

    The hand carries a marker (:class:`drivers.kinematics.HandMarker`) that the localiser places
    like the block. Each placement, less the nominal forward kinematics of the marker at the arm's
    joint angles when the image was taken, is one sample of the model's error at the hand, the
    *offset* (root frame). The samples are filtered (:class:`TargetFilter`, static: median,
    outlier gate, restart when the error really changed); the controller then steers the nominal
    grasp point plus the offset onto the block's estimate, so that the arm model's error, and the
    part of the localiser's error that the block and the nearby marker share, cancel.

    A sample is taken only while the marker moves slower than ``max_speed_m_s`` (the joint angles
    of an image are interpolated from those recorded at the control ticks, but encoders and images
    are not exactly simultaneous), and only if it is no larger than ``max_offset_m`` (a detection
    of something else). ``record`` is called at every tick, ``update`` with each placement.
    """

    def __init__(
        self,
        kinematics: ArmModel | HumanoidGeometry | None = None,
        marker: HandMarker = NOMINAL_HAND_MARKER,
        *,
        window: int = 3,
        gate_m: float = 0.012,
        reset_after: int = 3,
        min_count: int = 2,
        max_speed_m_s: float = 0.03,
        max_offset_m: float = 0.05,
        history_s: float = 1.0,
    ) -> None:
        if not (max_speed_m_s > 0 and max_offset_m > 0 and history_s > 0):
            raise ReachError("HandCorrection: max_speed_m_s, max_offset_m and history_s must be > 0")
        self.kin = _model(kinematics)
        self.marker = marker
        self._marker_palm = np.asarray(marker.centre_palm_m, dtype=float)
        # a short window: the localiser's error drifts with where the hand is, and what counts is
        # the offset where the hand ends, so the latest samples should rule
        self.filter = TargetFilter(window=window, gate_m=gate_m, reset_after=reset_after, alpha=0.7, beta=0.0,
                                   max_speed_m_s=0.0, min_count=min_count)
        self.max_speed_m_s = float(max_speed_m_s)
        self.max_offset_m = float(max_offset_m)
        self.history_s = float(history_s)
        self._names = (*TORSO_JOINT_NAMES, *ARM)
        self.reset()

    def reset(self) -> None:
        self.filter.reset()
        self._hist: deque[tuple[float, np.ndarray]] = deque()
        self.samples = 0
        self.rejected_moving = 0
        self.rejected_large = 0
        self.last_sample_m: np.ndarray | None = None
        self.t_last: float | None = None

    @property
    def offset_m(self) -> np.ndarray | None:
        """The filtered offset (root, m), or None until ``min_count`` samples agree."""
        if not self.filter.steady or self.filter.x is None:
            return None
        return self.filter.x.copy()

    def nominal_marker(self, joints_deg: Mapping[str, float] | np.ndarray) -> np.ndarray:
        """The marker's centre (root, m) by the nominal model: a joint mapping, or an array of the
        torso then the arm angles (deg)."""
        if isinstance(joints_deg, np.ndarray):
            torso, arm = joints_deg[:3], joints_deg[3:]
        else:
            torso = self.kin.torso_deg(joints_deg)
            arm = [float(joints_deg[n]) for n in ARM]
        palm = self.kin.frames(torso, arm)[-1]
        return palm[:3, :3] @ self._marker_palm + palm[:3, 3]

    def record(self, t_s: float, joints_deg: Mapping[str, float]) -> None:
        """The joint angles measured at a control tick (for the images that come later)."""
        q = np.array([float(joints_deg.get(n, 0.0)) for n in self._names])
        self._hist.append((float(t_s), q))
        while len(self._hist) > 2 and self._hist[0][0] < t_s - self.history_s:
            self._hist.popleft()

    def _joints_at(self, t_s: float) -> tuple[np.ndarray, float] | None:
        """(torso + arm angles at ``t_s`` interpolated from the record, the nominal marker speed m/s)."""
        h = self._hist
        if not h:
            return None
        if t_s <= h[0][0] or len(h) == 1:
            q = h[0][1]
        elif t_s >= h[-1][0]:
            q = h[-1][1]
        else:
            k = next(i for i in range(1, len(h)) if h[i][0] >= t_s)
            (ta, qa), (tb, qb) = h[k - 1], h[k]
            q = qa + (qb - qa) * ((t_s - ta) / max(tb - ta, 1e-9))
        # the speed over the last ~0.1 s of the record around the image
        t_b = min(max(t_s, h[0][0]), h[-1][0])
        older = [e for e in h if e[0] <= t_b - 0.08]
        ref = older[-1] if older else h[0]
        if t_b - ref[0] < 1e-3:
            return q, 0.0
        after = next((e for e in h if e[0] >= t_b), h[-1])
        d = float(np.linalg.norm(self.nominal_marker(after[1]) - self.nominal_marker(ref[1])))
        return q, d / max(after[0] - ref[0], 1e-3)

    def update(self, marker_root_m: np.ndarray, t_image_s: float) -> bool:
        """A placement of the marker from an image taken at ``t_image_s``; True if it was used."""
        jq = self._joints_at(t_image_s)
        if jq is None:
            return False
        q, speed = jq
        if speed > self.max_speed_m_s:
            self.rejected_moving += 1
            return False
        off = np.asarray(marker_root_m, dtype=float).reshape(3) - self.nominal_marker(q)
        if not np.all(np.isfinite(off)) or float(np.linalg.norm(off)) > self.max_offset_m:
            self.rejected_large += 1
            return False
        self.samples += 1
        self.last_sample_m = off
        self.t_last = float(t_image_s)
        return self.filter.update(off, t_image_s)


class PointLocaliser(Protocol):
    def predict(self, features: np.ndarray) -> np.ndarray: ...


class Classifier(Protocol):
    def predict_proba(self, features: np.ndarray) -> np.ndarray: ...


@dataclass
class VisionFrame:
    """The last stereo pair the visual source used (for videos and reports)."""

    t_s: float
    left_bgr: np.ndarray | None  # kept only with ``keep_frames`` (or handed to ``on_frame``)
    left_detection: Any
    right_detection: Any
    measurement_m: np.ndarray | None
    estimate_m: np.ndarray | None
    left_marker: Any = None  # the hand marker's detections (None without a marker detector)
    right_marker: Any = None
    marker_m: np.ndarray | None = None  # the marker's placement by the localiser


@dataclass
class VisionStats:
    frames: int = 0
    used: int = 0
    not_seen: int = 0
    truncated: int = 0
    occluded: int = 0
    extrapolated: int = 0
    gated: int = 0
    hidden_by_hand: int = 0  # pairs where the hand's marker meets the block in an image
    marker_seen: int = 0  # pairs with the hand marker whole in both images
    marker_used: int = 0  # ... whose placement went into the hand correction
    detect_s: float = 0.0
    localise_s: list[float] = field(default_factory=list)


def _touching(a: Any, b: Any, gap_px: float = 2.0) -> bool:
    """Whether two detections' boxes overlap or come within ``gap_px`` of each other."""
    if a.status is DetectionStatus.NOT_FOUND or b.status is DetectionStatus.NOT_FOUND:
        return False
    return (a.x_px < b.x_px + b.w_px + gap_px and b.x_px < a.x_px + a.w_px + gap_px
            and a.y_px < b.y_px + b.h_px + gap_px and b.y_px < a.y_px + a.h_px + gap_px)


class JointHistory:
    """The encoders of the last ``span_s`` (one reading per control tick), read back at any time.

    A stereo pair is exposed some tens of milliseconds before it is processed (the transport
    latency), so the localiser must see the joints of the pair's exposure, not of the tick that
    processes it: ``at(t)`` interpolates linearly between the ticks around ``t`` (before the
    history: the oldest reading; after it: the newest).
    """

    def __init__(self, span_s: float = 1.0) -> None:
        self.span_s = float(span_s)
        self._t: deque[float] = deque()
        self._q: deque[dict[str, float]] = deque()

    def clear(self) -> None:
        self._t.clear()
        self._q.clear()

    def record(self, t_s: float, joints_deg: Mapping[str, float]) -> None:
        if self._t and t_s <= self._t[-1]:
            self._q[-1] = dict(joints_deg)
            return
        self._t.append(float(t_s))
        self._q.append(dict(joints_deg))
        while len(self._t) > 2 and self._t[1] < t_s - self.span_s:
            self._t.popleft()
            self._q.popleft()

    def at(self, t_s: float) -> dict[str, float] | None:
        if not self._t:
            return None
        if t_s >= self._t[-1]:
            return dict(self._q[-1])
        if t_s <= self._t[0]:
            return dict(self._q[0])
        import bisect

        k = bisect.bisect_right(self._t, t_s)
        t0, t1 = self._t[k - 1], self._t[k]
        a, b = self._q[k - 1], self._q[k]
        f = (t_s - t0) / (t1 - t0)
        return {n: v + f * (b.get(n, v) - v) for n, v in a.items()}


class VisualTarget:
    """The object's position from the cameras: detect, localise, filter, classify, and look at it.

    ``stereo``: a ``StereoCamera``-like object (``grab_pair(timeout_s, not_before_s, latest)``,
    ``release``); ``detector``: ``detect(image) -> Detection``; ``localiser``: anything with
    ``predict((N, 21)) -> (N, 3)`` (the numpy runtime, the geometric baseline), used through
    ``predict_one`` and ``extrapolated`` when it has them; ``reachability``: ``predict_proba``
    (optional); ``gaze`` and ``head``: a gaze servo and the joint bus that streams its set points
    (optional: without them the head stays still).

    A detection is used only when both eyes find the object whole (not touching the border) and
    its area has not shrunk well below the recent median (something in front of it). A new pair is
    processed every ``vision_period_s``.

    With a ``marker_detector`` and a ``hand`` (:class:`HandCorrection`) the same pairs are searched
    for the hand's marker; a marker whole in both eyes (and not shrunk, as the block is checked) is
    placed by the same localiser and fed to the correction, whose offset every estimate carries.
    When the block's blob meets the marker's in an image, the marker (nearer the eyes) hides part
    of the block: that block detection is not used and the estimate is held (``hidden_hold_s``),
    unless the object is moving or the detection, its blob as large as before, places it well away
    from the held estimate.
    The gaze then aims ``hand_gaze_weight`` of the way from the block toward the marker in each eye
    that sees both, so that the hand stays in view too.
    """

    def __init__(
        self,
        stereo: Any,
        detector: Any,
        localiser: PointLocaliser,
        *,
        reachability: Classifier | None = None,
        reach_threshold: float | None = None,
        abort_threshold: float | None = None,
        target_filter: TargetFilter | None = None,
        gaze: GazeServo | None = None,
        head: Any | None = None,
        vision_period_s: float = 0.1,
        far_vision_period_s: float | None = None,
        occlusion_ratio: float = 0.6,
        keep_frames: bool = False,
        on_frame: Callable[[VisionFrame], None] | None = None,
        marker_detector: Any | None = None,
        hand: HandCorrection | None = None,
        hand_gaze_weight: float = 0.3,
    ) -> None:
        if not (math.isfinite(vision_period_s) and vision_period_s > 0):
            raise ReachError(f"VisualTarget: vision_period_s must be > 0 (got {vision_period_s})")
        self.stereo = stereo
        self.detector = detector
        self.localiser = localiser
        self.reachability = reachability
        default = float(getattr(reachability, "threshold", 0.5)) if reachability is not None else 0.5
        self.reach_threshold = default if reach_threshold is None else float(reach_threshold)
        self.abort_threshold = 0.4 * self.reach_threshold if abort_threshold is None else float(abort_threshold)
        if not 0.0 <= self.abort_threshold <= self.reach_threshold < 1.0:
            raise ReachError("VisualTarget: need 0 <= abort_threshold <= reach_threshold < 1")
        self.filter = target_filter or TargetFilter()
        self.gaze = gaze
        self.head = head
        self.vision_period_s = float(vision_period_s)
        self.far_vision_period_s = float(far_vision_period_s) if far_vision_period_s else self.vision_period_s
        if not (math.isfinite(self.far_vision_period_s) and self.far_vision_period_s >= self.vision_period_s):
            raise ReachError("VisualTarget: far_vision_period_s must be >= vision_period_s")
        self.occlusion_ratio = float(occlusion_ratio)
        self.phase: Any = None
        self.keep_frames = keep_frames
        self.on_frame = on_frame
        self.stats = VisionStats()
        self.last_frame: VisionFrame | None = None
        self._areas: deque[float] = deque(maxlen=9)
        self._t_last: float | None = None
        self._t_seen: float | None = None
        self._status = "not_seen"
        self._prob: float | None = None
        self._predict_one = getattr(localiser, "predict_one", None)
        self._extrapolated = getattr(localiser, "extrapolated", None)
        self._dt_last = 0.01
        self._t_prev_poll: float | None = None
        if (marker_detector is None) != (hand is None):
            raise ReachError("VisualTarget: a marker detector and a hand correction go together")
        if not 0.0 <= hand_gaze_weight < 1.0:
            raise ReachError("VisualTarget: hand_gaze_weight must lie in [0, 1)")
        self.marker_detector = marker_detector
        self.hand = hand
        self.hand_gaze_weight = float(hand_gaze_weight)
        self._marker_areas: deque[float] = deque(maxlen=9)
        self._joints = JointHistory()
        self._t_hidden: float | None = None
        self._last_boxes: tuple[Any, Any] = (None, None)  # the block's last detections used
        self.hidden_hold_s = 8.0  # how long an estimate is held while the hand hides the block
        # a hidden object's measurement is still used when the tracked object moves faster than
        # this, or lands farther than this from the held estimate (it moved, more than the hand pulls)
        self.hidden_speed_m_s = 0.005
        self.hidden_gate_m = 0.015
        self.hidden_area_ratio = 0.9  # ... and its blob has not shrunk below this share of the recent median

    def reset(self) -> None:
        self.filter.reset()
        self._areas.clear()
        self._marker_areas.clear()
        self._joints.clear()
        self._t_hidden = None
        self._last_boxes = (None, None)
        if self.hand is not None:
            self.hand.reset()
        self._t_last = None
        self._t_seen = None
        self._status = "not_seen"
        self._prob = None
        if self.gaze is not None:
            self.gaze.reset()

    @property
    def seen_s(self) -> float | None:
        """When the object was last used (clock time), or None."""
        return self._t_seen

    def locate(self, features: np.ndarray) -> tuple[np.ndarray, bool]:
        """(position (3,), extrapolated) for one feature vector."""
        if self._predict_one is not None:
            p = np.asarray(self._predict_one(features), dtype=float).reshape(3)
        else:
            p = np.asarray(self.localiser.predict(features[None, :]), dtype=float).reshape(3)
        extra = bool(self._extrapolated(features[None, :])[0]) if self._extrapolated is not None else False
        return p, extra or not bool(np.all(np.isfinite(p)))

    def _process(self, now_s: float, joints_deg: Mapping[str, float]) -> bool:
        pair = self.stereo.grab_pair(timeout_s=0.2, not_before_s=self._t_last, latest=True)
        try:
            left_img = pair.left.image
            right_img = pair.right.image
            t_image = 0.5 * (float(getattr(pair.left, "timestamp", now_s)) + float(getattr(pair.right, "timestamp",
                                                                                             now_s)))
        finally:
            self.stereo.release(pair)
        if not math.isfinite(t_image) or t_image > now_s:
            t_image = now_s
        # the encoders of the pair's exposure (the tick's own are up to a transport latency later)
        joints_deg = self._joints.at(t_image) or joints_deg
        self.stats.frames += 1
        t0 = time.perf_counter()
        dl = self.detector.detect(left_img)
        dr = self.detector.detect(right_img)
        ml = mr = None
        if self.marker_detector is not None:
            ml = self.marker_detector.detect(left_img)
            mr = self.marker_detector.detect(right_img)
        self.stats.detect_s += time.perf_counter() - t0
        measurement = None
        # a truncated blob still says which way to look
        centres = (None if dl.status is DetectionStatus.NOT_FOUND else (dl.cx_px, dl.cy_px),
                   None if dr.status is DetectionStatus.NOT_FOUND else (dr.cx_px, dr.cy_px))
        if ml is not None and mr is not None and self.hand_gaze_weight > 0.0:
            w = self.hand_gaze_weight
            centres = tuple(
                c if c is None or m.status is DetectionStatus.NOT_FOUND else
                (c[0] + w * (m.cx_px - c[0]), c[1] + w * (m.cy_px - c[1]))
                for c, m in zip(centres, (ml, mr), strict=True)
            )
        marker_s, marker_m = 0.0, None
        if ml is not None and mr is not None and ml.found and mr.found:
            t1 = time.thread_time()
            marker_m = self._marker(ml, mr, joints_deg, t_image)
            marker_s = time.thread_time() - t1
        if self.gaze is not None:
            self.gaze.update(centres[0], centres[1], joints_deg, now_s)
        # in an eye that no longer sees the block whole, where it was last seen whole counts
        hidden = ml is not None and mr is not None and any(
            _touching(d if d.found else last, m)
            for d, last, m in zip((dl, dr), self._last_boxes, (ml, mr), strict=True) if last is not None or d.found
        )
        if hidden and dl.found and dr.found and self._t_seen is not None:
            # ... unless the object moves: then a current, if pulled, measurement beats a stale one
            held = self.filter.estimate(now_s)
            moving = float(np.linalg.norm(self.filter.v)) > self.hidden_speed_m_s
            if held is None or moving:
                hidden = False
            else:
                t1 = time.thread_time()
                f = feature_vector(dl.box, dr.box, {n: joints_deg[n] for n in JOINT_NAMES})
                p, extra = self.locate(f)
                # a blob that shrank is cut by the hand, not moved
                med = float(np.median(self._areas)) if self._areas else 0.0
                cut = 0.5 * (dl.area_px + dr.area_px) < self.hidden_area_ratio * med
                hidden = extra or cut or float(np.linalg.norm(p - held)) <= self.hidden_gate_m
                marker_s += time.thread_time() - t1  # localising, too: counted in the tick
        if hidden and self._t_seen is not None:
            # the block's blob meets the hand's marker: the marker (nearer the eyes, on the wrist side
            # of the hand) hides part of the block and would pull its centre; the estimate is held
            self.stats.hidden_by_hand += 1
            self._status = "hidden"
            self._t_hidden = now_s
            self.stats.localise_s.append(marker_s)
        elif not (dl.found and dr.found):
            if DetectionStatus.NOT_FOUND in (dl.status, dr.status):
                self.stats.not_seen += 1
            else:
                self.stats.truncated += 1
            self._status = "not_seen"
        else:
            area = 0.5 * (dl.area_px + dr.area_px)
            med = float(np.median(self._areas)) if len(self._areas) >= 3 else None
            if med is not None and area < self.occlusion_ratio * med:
                self.stats.occluded += 1
                self._status = "not_seen"
            else:
                self._areas.append(area)
                t1 = time.thread_time()
                f = feature_vector(dl.box, dr.box, {n: joints_deg[n] for n in JOINT_NAMES})
                p, extra = self.locate(f)
                if extra:
                    self.stats.extrapolated += 1
                    self._status = "extrapolation"
                else:
                    measurement = p
                    self._last_boxes = (dl, dr)
                    if not self.filter.update(p, t_image):
                        self.stats.gated += 1
                    self.stats.used += 1
                    self._t_seen = now_s
                    self._status = "ok" if self.filter.steady else "unsteady"
                if self.reachability is not None:
                    self._prob = float(self.reachability.predict_proba(f[None, :])[0])
                # the marker's placement is part of this tick's localising
                self.stats.localise_s.append(time.thread_time() - t1 + marker_s)
        est = self.filter.estimate(now_s)
        self.last_frame = VisionFrame(now_s, left_img if self.keep_frames else None, dl, dr, measurement, est,
                                      ml, mr, marker_m)
        if self.on_frame is not None:
            self.on_frame(VisionFrame(now_s, left_img, dl, dr, measurement, est, ml, mr, marker_m))
        return True

    def _marker(self, ml: Any, mr: Any, joints_deg: Mapping[str, float], t_image_s: float) -> np.ndarray | None:
        """Place the hand marker seen whole in both eyes and feed the hand correction."""
        assert self.hand is not None
        self.stats.marker_seen += 1
        area = 0.5 * (ml.area_px + mr.area_px)
        med = float(np.median(self._marker_areas)) if len(self._marker_areas) >= 3 else None
        self._marker_areas.append(area)
        if med is not None and area < self.occlusion_ratio * med:
            return None  # partly hidden (by the block, as the hand goes under it): its centre is off
        f = feature_vector(ml.box, mr.box, {n: joints_deg[n] for n in JOINT_NAMES})
        p, extra = self.locate(f)
        if extra:
            return None
        if self.hand.update(p, t_image_s):
            self.stats.marker_used += 1
        return p

    def set_phase(self, phase: Any) -> None:
        """The reach's phase: while the hand is on its way (``SIDE``, ``VIA``, ``APPROACH``) a static estimate
        needs fewer looks, so pairs come every ``far_vision_period_s`` then."""
        self.phase = phase

    def poll(self, now_s: float, joints_deg: Mapping[str, float]) -> TargetEstimate:
        fresh = False
        self._joints.record(now_s, joints_deg)
        if self.hand is not None:
            self.hand.record(now_s, joints_deg)
        far = self.phase is not None and getattr(self.phase, "name", "") in ("SIDE", "VIA", "APPROACH")
        period = self.far_vision_period_s if far else self.vision_period_s
        if self._t_last is None or now_s - self._t_last >= period - 1e-9:
            try:
                fresh = self._process(now_s, joints_deg)
            except DeviceError as exc:  # a camera timeout: try again next period
                log.info("vision: no stereo pair (%s)", exc)
            self._t_last = now_s
        dt = self._dt_last if self._t_prev_poll is None else max(now_s - self._t_prev_poll, 1e-6)
        self._t_prev_poll = now_s
        self._dt_last = dt
        if self.gaze is not None and self.head is not None:
            cmd = self.gaze.step(joints_deg, now_s, dt)
            if cmd is not None:
                self.head.move_direct(cmd)
        est = self.filter.estimate(now_s)
        reachable = None if self._prob is None else self._prob >= self.reach_threshold
        out_of_reach = self._prob is not None and self._prob < self.abort_threshold
        status = self._status
        if status == "ok" and est is None:
            status = "unsteady"
        if status == "hidden":
            # hidden by the robot's own hand: the last estimate stands (the object was there and the
            # hand is what moved), for a while
            held = est is not None and self._t_seen is not None and now_s - self._t_seen <= self.hidden_hold_s
            status = "ok" if held else "not_seen"
        elif status in ("not_seen", "extrapolation") and est is not None and self._t_seen is not None:
            # a recent good estimate stays usable for a moment (a dropped frame, a passing occlusion)
            if now_s - self._t_seen <= 2.5 * self.vision_period_s:
                status = "ok"
        offset = self.hand.offset_m if self.hand is not None else None
        return TargetEstimate(status, est, reachable, self._prob, fresh, now_s, out_of_reach, offset)


# --------------------------------------------------------------------------------------------------
# the controller


class ReachOutcome(enum.StrEnum):
    REACHED = "reached"
    TIMEOUT = "timeout"
    GUARD_STOP = "guard_stop"
    UNREACHABLE = "unreachable"
    NOT_SEEN = "not_seen"
    EXTRAPOLATION = "extrapolation"
    LOST = "lost"


class Phase(enum.IntEnum):
    LOOK = 0
    SIDE = 1  # down beside the workspace, clear of whatever is in it
    VIA = 2  # across, under the pre-grasp point, so the hand comes at the object from below
    APPROACH = 3  # to the pre-grasp point
    CLOSE = 4
    PREGRASP = 5  # held at the pre-grasp point until the cameras have measured the hand's offset


@dataclass
class ReachResult:
    """How a reach ended, with its trace (one row per tick) and timings."""

    outcome: ReachOutcome
    message: str
    duration_s: float
    ticks: int
    target_m: np.ndarray | None  # the last filtered estimate
    grasp_nominal_m: np.ndarray  # the nominal grasp point at the measured end pose
    nominal_error_m: float  # between the two (what the controller saw)
    q_deg: dict[str, float]
    guard: Any | None = None
    refusals: list[str] = field(default_factory=list)
    trace_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trace_phase: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    trace_target_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    trace_grasp_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # localise + control + trajectory step, CPU time of the control thread (ms; not the time slices
    # other processes take from it)
    tick_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    vision_tick_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the same, on vision ticks
    guard_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reach_started_s: float | None = None
    hand_offset_m: np.ndarray | None = None  # the hand correction applied at the end (None: none)
    hand_samples: int = 0  # marker placements that went into it

    @property
    def reached(self) -> bool:
        return self.outcome is ReachOutcome.REACHED


class ArmBus(Protocol):
    def move_direct(self, targets_deg: Mapping[str, float]) -> None: ...


class JointReader(Protocol):
    def positions(self, names: Sequence[str] | None = None) -> Mapping[str, Any]: ...


def _value(r: Any) -> float:
    return float(getattr(r, "value", r))


class ReachController:
    """Reaches with the left arm (see the module docstring).

    ``joints``: reads every humanoid joint (``positions()`` -> name -> ``Reading``); ``arm``: the
    joint bus of the left arm, in position-direct mode (``move_direct``; the controller switches it
    to DIRECT with ``set_control_mode`` when it has one); ``clock``: the clock to tick on;
    ``limits``: the arm's limits; ``guards``: the collision guard for the approach and the one for
    closing in (``(approach, close)``, or one guard for both, or ``None``); ``placer``: a callable
    returning the placer's measured motor angles (needed with a guard); ``observer``: called as
    ``observer(t_s, phase, joints_deg)`` after every tick (for scoring and videos, never for
    control).
    """

    def __init__(
        self,
        joints: JointReader,
        arm: ArmBus,
        clock: Clock,
        *,
        limits: ArmLimits | None = None,
        config: ReachConfig | None = None,
        kinematics: ArmModel | HumanoidGeometry | None = None,
        grasp: GraspGeometry | None = None,
        guards: Any | tuple[Any, Any] | None = None,
        placer: Callable[[], Mapping[str, float]] | None = None,
        observer: Callable[[float, Phase, Mapping[str, float]], None] | None = None,
    ) -> None:
        self.joints = joints
        self.arm = arm
        self.clock = clock
        self.limits = limits or ArmLimits.nominal()
        self.config = (config or ReachConfig()).validate()
        self.kin = _model(kinematics)
        self.grasp = grasp or GraspGeometry.for_block()
        if guards is None or isinstance(guards, tuple):
            self.guards = guards
        else:
            self.guards = (guards, guards)
        if self.guards is not None and placer is None:
            raise ReachError("ReachController: a collision guard needs the placer's measured position (placer=...)")
        self.placer = placer
        self.observer = observer
        if not callable(getattr(arm, "move_direct", None)):
            raise ReachError("ReachController: the arm's joint bus cannot stream position set points (no move_direct)")
        cfg = self.config
        self.dt_s = 1.0 / cfg.rate_hz
        self._lo = self.limits.min_deg + cfg.joint_margin_deg
        self._hi = self.limits.max_deg - cfg.joint_margin_deg
        if np.any(self._lo >= self._hi):
            raise ReachError("ReachController: joint_margin_deg leaves no range for some arm joint")
        self._vmax = self.limits.velocity_deg_s * cfg.velocity_scale
        self._amax = self.limits.acceleration_deg_s2 * cfg.acceleration_scale
        self._jmax = self.limits.jerk_deg_s3 * cfg.acceleration_scale
        self._pref = np.array([cfg.preferred_deg.get(n, 0.5 * (self._lo[i] + self._hi[i])) for i, n in enumerate(ARM)])
        self._weights = np.array([1.0, 1.0, 1.0, cfg.rotation_weight_m, cfg.rotation_weight_m, cfg.rotation_weight_m])
        self._deadband_rad = math.radians(cfg.orientation_deadband_deg)
        self._arm_cols = np.array([HUMANOID_JOINT_NAMES.index(n) for n in ARM])
        self._otg = Ruckig(len(ARM), self.dt_s)
        self._inp = InputParameter(len(ARM))
        self._out = OutputParameter(len(ARM))
        self._inp.control_interface = ControlInterface.Velocity
        # each joint follows its own velocity: synchronising the velocity interface gains nothing here
        # (the least squares re-aims every tick) and can fail to find a common time
        self._inp.synchronization = Synchronization.No
        self._inp.max_velocity = self._vmax.tolist()
        self._inp.max_acceleration = self._amax.tolist()
        self._inp.max_jerk = self._jmax.tolist()
        self._placer_cache: tuple[float, dict[str, float]] | None = None
        self.last_stream: list[np.ndarray] = []
        self._recording = False

    # helpers ------------------------------------------------------------------------------------

    def read_joints(self) -> dict[str, float]:
        return {n: _value(r) for n, r in self.joints.positions().items()}

    def _placer_now(self, now_s: float) -> dict[str, float]:
        c = self._placer_cache
        if c is None or now_s - c[0] >= self.config.placer_period_s:
            motors = {k: float(v) for k, v in self.placer().items()}  # type: ignore[misc]
            self._placer_cache = (now_s, motors)
            return motors
        return c[1]

    def grasp_point(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The nominal grasp point (root, m) at these joint angles."""
        return grasp_point_root(self.kin.palm_pose(joints_deg), self.grasp)

    def pregrasp(self, target_m: np.ndarray, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The pre-grasp point for ``target_m``: behind and below it, not lower than ``via_min_z_m``."""
        return self._pregrasp_from(np.asarray(target_m, dtype=float), desired_axis(self.kin.shoulder(joints_deg),
                                                                                    target_m))

    def _pregrasp_from(self, target_m: np.ndarray, axis: np.ndarray) -> np.ndarray:
        cfg = self.config
        p = target_m - cfg.pregrasp_back_m * axis - cfg.pregrasp_below_m * _UP
        p[2] = max(p[2], min(cfg.via_min_z_m, target_m[2]))
        return p

    def check_target(
        self, target_m: np.ndarray, joints_deg: Mapping[str, float], allowance_m: float = 0.0
    ) -> tuple[bool, str]:
        """Whether the nominal arm can reach ``target_m`` (and its pre-grasp) from here, to within
        ``allowance_m`` more than the reach's tolerance (the error a hand correction will take out)."""
        target = np.asarray(target_m, dtype=float)
        if not np.all(np.isfinite(target)):
            return False, "target is not finite"
        start = {n: float(joints_deg[n]) for n in ARM}
        checks = (("pre-grasp", self.pregrasp(target, joints_deg), 0.02 + allowance_m, 35.0, 0),
                  ("target", target, max(self.config.tolerance_m, 0.002) + allowance_m,
                   self.config.orientation_tolerance_deg, 1))
        for what, p, tol_m, tol_deg, guard_index in checks:
            res = solve_ik(p, joints_deg, self.kin, self.grasp, self.config, self.limits, start_deg=start,
                           tolerance_m=tol_m, orientation_tolerance_deg=tol_deg,
                           restarts=[{n: self._pref[i] for i, n in enumerate(ARM)}])
            where = f"{what} ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"
            if not res.converged:
                return False, (f"{where} is out of the arm's reach (nominal IK: {res.position_error_m * 1000:.0f} mm, "
                               f"{res.orientation_error_deg:.0f} deg off)")
            start = res.as_dict()
            if self.guards is not None and self.placer is not None:
                h = {n: float(v) for n, v in joints_deg.items() if n in HUMANOID_JOINT_NAMES}
                h.update(start)
                st = self.guards[guard_index].watch(h, self._placer_now(self.clock.now()))
                if st.stop:
                    return False, (f"{where}: the guard would stop the arm there ({st.pair[0]}-{st.pair[1]} at "
                                   f"{st.distance_m * 1000:.0f} mm)")
        return True, ""

    def _guard_check(self, guard: Any, h_meas: Mapping[str, float], q_stop: np.ndarray, placer: Mapping[str, float]):
        """The guard on the measured pose and on where the arm would come to rest if it braked now."""
        from controller.kinematics import humanoid_vector
        from controller.safety import GuardStatus

        h = humanoid_vector({n: v for n, v in h_meas.items() if n in HUMANOID_JOINT_NAMES})
        both = np.stack([h, h])
        both[1, self._arm_cols] = q_stop
        clearance = guard.distances(both, placer) - guard.margins_m
        i, k = np.unravel_index(int(np.argmin(clearance)), clearance.shape)
        if clearance[i, k] >= 0.0:
            return None
        pair = guard.pairs[k]
        guard.stats.stops += 1
        where = "at the measured pose" if i == 0 else "braking ahead"
        log.warning("reach guard stop %s: %s-%s at %.1f mm (margin %.1f mm)", where, *pair,
                    1000 * (clearance[i, k] + guard.margins_m[k]), 1000 * guard.margins_m[k])
        return GuardStatus("stop", pair, float(clearance[i, k] + guard.margins_m[k]), pair)

    def _cartesian_qdot(
        self, torso: np.ndarray, q_ref: np.ndarray, goal: np.ndarray, a_des: np.ndarray | None, speed_m_s: float
    ) -> np.ndarray:
        """Joint velocities (deg/s) that move the grasp point toward ``goal`` at most at ``speed_m_s``
        and turn the hand toward the reach orientation (``a_des`` None: the orientation is free)."""
        cfg = self.config
        g, nrm, ax, jg, _ = self.kin.task(torso, q_ref, self.grasp)
        v_lin = cfg.position_gain_per_s * (goal - g)
        nv = float(np.linalg.norm(v_lin))
        if nv > speed_m_s:
            v_lin *= speed_m_s / nv
        if a_des is None:
            w = np.zeros(3)
            weights = self._weights * np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
        else:
            w = cfg.rotation_gain_per_s * orientation_error(nrm, ax, _UP, a_des, self._deadband_rad)
            nw = float(np.linalg.norm(w))
            if nw > cfg.max_angular_speed_rad_s:
                w *= cfg.max_angular_speed_rad_s / nw
            weights = self._weights
        # joint speed box: the speed limit, and what still lets the joint brake before its limit
        v_hi = np.minimum(self._vmax, np.sqrt(2.0 * self._amax * np.maximum(self._hi - q_ref, 0.0)))
        v_lo = -np.minimum(self._vmax, np.sqrt(2.0 * self._amax * np.maximum(q_ref - self._lo, 0.0)))
        null = cfg.null_gain_per_s * np.radians(self._pref - q_ref)
        return np.degrees(dls_solve(jg, np.concatenate([v_lin, w]), weights, np.radians(v_lo), np.radians(v_hi),
                                    adaptive_damping(jg, cfg), null))

    def _ruckig_step(self, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One online ruckig update toward the joint velocities ``qdot``: the next (position, velocity)."""
        inp, out = self._inp, self._out
        inp.target_velocity = qdot.tolist()
        res = self._otg.update(inp, out)
        if res not in (Result.Working, Result.Finished):
            raise ReachError(f"ReachController: ruckig failed ({res})")
        out.pass_to_input(inp)
        q_new = np.asarray(out.new_position, dtype=float)
        v_new = np.asarray(out.new_velocity, dtype=float)
        # never command beyond the range (ruckig's velocity interface does not know it)
        clipped = np.clip(q_new, self.limits.min_deg + 0.1, self.limits.max_deg - 0.1)
        if np.any(clipped != q_new):
            v_new = np.where(clipped != q_new, 0.0, v_new)
            q_new = clipped
            inp.current_position = q_new.tolist()
            inp.current_velocity = v_new.tolist()
        return q_new, v_new

    def _start_stream(self, q_meas: np.ndarray) -> None:
        inp = self._inp
        n = len(ARM)
        inp.current_position = q_meas.tolist()
        inp.current_velocity = [0.0] * n
        inp.current_acceleration = [0.0] * n
        inp.target_acceleration = [0.0] * n

    def move_hand(
        self, waypoints_m: Sequence[Sequence[float]], *, speed_m_s: float = 0.15, tolerance_m: float = 0.01,
        orientation: bool = False, timeout_s: float = 8.0, guard: Any | None = None,
    ) -> bool:
        """Move the grasp point through ``waypoints_m`` in straight lines (Cartesian DLS, streamed).

        The orientation is free unless ``orientation`` (then the reach orientation toward the last
        waypoint). Stops on the guard (measured and braking-ahead poses; pairs already inside
        their margin at the start may not get closer) and on the timeout; returns whether the
        last waypoint was reached.
        """
        self._set_direct()
        joints = self.read_joints()
        q_meas = np.array([joints[n] for n in ARM])
        self._start_stream(q_meas)
        q_ref, v_ref = q_meas.copy(), np.zeros(len(ARM))
        self._placer_cache = None
        pts = [np.asarray(p, dtype=float).reshape(3) for p in waypoints_m]
        start_d = None
        if guard is not None and self.placer is not None:
            start_d = guard.distances(joints, self._placer_now(self.clock.now()))[0] - guard.margins_m
        t0 = self.clock.now()
        k = 0
        i = 0
        ok = False
        while True:
            now = self.clock.now()
            joints = self.read_joints()
            q_meas = np.array([joints[n] for n in ARM])
            torso = self.kin.torso_deg(joints)
            g_meas = self.kin.task(torso, q_meas, self.grasp)[0]
            last = i == len(pts) - 1
            if float(np.linalg.norm(pts[i] - g_meas)) < (tolerance_m if last else 2.0 * tolerance_m):
                if last:
                    ok = True
                    break
                i += 1
            a_des = desired_axis(self.kin.frames(torso, q_ref)[5][:3, 3], pts[-1]) if orientation else None
            q_new, v_new = self._ruckig_step(self._cartesian_qdot(torso, q_ref, pts[i], a_des, speed_m_s))
            if start_d is not None:
                h = {n: float(v) for n, v in joints.items() if n in HUMANOID_JOINT_NAMES}
                h.update({n: float(v) for n, v in zip(ARM, q_new, strict=True)})
                d = guard.distances(h, self._placer_now(now))[0] - guard.margins_m
                bad = (d < 0.0) & (d < np.minimum(start_d, 0.0) - 0.002)
                if np.any(bad):
                    kk = int(np.argmin(np.where(bad, d, np.inf)))
                    log.info("move_hand stopped by the guard: %s-%s", *guard.pairs[kk])
                    break
            self.arm.move_direct({n: float(v) for n, v in zip(ARM, q_new, strict=True)})
            q_ref, v_ref = q_new, v_new
            k += 1
            if now - t0 >= timeout_s:
                log.info("move_hand: waypoint %d not reached within %.1f s", i, timeout_s)
                break
            self.clock.sleep(max(0.0, t0 + k * self.dt_s - self.clock.now()))
        self._brake(q_ref, v_ref)
        return ok

    def _send(self, q_deg: np.ndarray) -> None:
        self.arm.move_direct({n: float(v) for n, v in zip(ARM, q_deg, strict=True)})
        if self._recording:
            self.last_stream.append(np.array(q_deg, dtype=float))

    def retrace(self, *, guard: Any | None = None, settle_timeout_s: float = 1.0) -> bool:
        """Play the last reach's command stream backward: the arm goes back the way it came.

        The stream was made under the velocity, acceleration and jerk limits, and so is its time
        reversal; the path was clear of everything when the arm came in (the guard watched it),
        so it is the natural way out. With a guard, a pair that gets closer than it was at the
        start (and inside its margin) stops the retrace. Returns False if stopped or if there is
        nothing to retrace from here.
        """
        raw = self.last_stream
        stream = [q for i, q in enumerate(raw) if i == 0 or float(np.max(np.abs(q - raw[i - 1]))) > 1e-9]
        if len(stream) < 2:
            return False
        self._set_direct()
        t_end = self.clock.now() + settle_timeout_s
        while True:  # let the servos settle on the last set point first
            joints = self.read_joints()
            q_meas = np.array([joints[n] for n in ARM])
            if float(np.max(np.abs(q_meas - stream[-1]))) < 0.3 or self.clock.now() >= t_end:
                break
            self.clock.sleep(self.dt_s)
        off = float(np.max(np.abs(q_meas - stream[-1])))
        if off > 2.0:
            log.info("retrace: the arm is %.1f deg from where the reach ended", off)
            return False
        start_d = None
        if guard is not None and self.placer is not None:
            start_d = guard.distances(joints, self._placer_now(self.clock.now()))[0] - guard.margins_m
        self._placer_cache = None
        t0 = self.clock.now()
        for k, q in enumerate(reversed(stream)):
            if start_d is not None and k % self.config.guard_every == 0:
                h = {n: float(v) for n, v in self.read_joints().items() if n in HUMANOID_JOINT_NAMES}
                h.update({n: float(v) for n, v in zip(ARM, q, strict=True)})
                d = guard.distances(h, self._placer_now(self.clock.now()))[0] - guard.margins_m
                bad = (d < 0.0) & (d < np.minimum(start_d, 0.0) - 0.002)
                if np.any(bad):
                    kk = int(np.argmin(np.where(bad, d, np.inf)))
                    log.info("retrace stopped by the guard: %s-%s", *guard.pairs[kk])
                    return False
            self.arm.move_direct({n: float(v) for n, v in zip(ARM, q, strict=True)})
            self.clock.sleep(max(0.0, t0 + (k + 1) * self.dt_s - self.clock.now()))
        return True

    def _set_direct(self) -> None:
        setter = getattr(self.arm, "set_control_mode", None)
        if callable(setter):
            from drivers.can_joints import ControlMode

            setter(ControlMode.DIRECT, list(ARM))

    # the loop -----------------------------------------------------------------------------------

    def reach(self, source: TargetSource) -> ReachResult:
        """Run one reach until it ends (see :class:`ReachOutcome`); the arm is left braked in place."""
        cfg = self.config
        clock = self.clock
        self._set_direct()
        joints = self.read_joints()
        missing = [n for n in ARM if n not in joints]
        if missing:
            raise ReachError(f"ReachController: the joint buses report no '{missing[0]}' (no left-arm bus?)")
        q_meas = np.array([joints[n] for n in ARM])
        inp = self._inp
        n_arm = len(ARM)
        self._start_stream(q_meas)
        q_ref = q_meas.copy()
        v_ref = np.zeros(n_arm)
        a_ref = np.zeros(n_arm)
        self._placer_cache = None
        self.last_stream = [q_meas.copy()]
        self._recording = True
        fixed_source = isinstance(source, FixedTarget)
        set_phase = getattr(source, "set_phase", None)
        corrected = getattr(source, "hand", None) is not None  # the source measures the hand's offset
        allowance = cfg.hand_error_allowance_m if corrected else 0.0
        offset = np.zeros(3)
        offset_known = False
        hold_since: float | None = None
        phase = Phase.LOOK
        t0 = clock.now()
        k = 0
        steady = 0
        refusals: list[str] = []
        last_refused: np.ndarray | None = None
        settle_since: float | None = None
        way_best: tuple[float, float] | None = None
        reach_started: float | None = None
        last_ok: float | None = None
        seen_any = extrapolated_any = unreachable_any = False
        outcome: ReachOutcome | None = None
        message = ""
        guard_status = None
        tr_t: list[float] = []
        tr_ph: list[int] = []
        tr_tg: list[np.ndarray] = []
        tr_g: list[np.ndarray] = []
        tick_ms: list[float] = []
        vision_ms: list[float] = []
        guard_ms: list[float] = []
        target: np.ndarray | None = None
        nan3 = np.full(3, np.nan)
        while outcome is None:
            now = clock.now()
            joints = self.read_joints()
            q_meas = np.array([joints[n] for n in ARM])
            if set_phase is not None:
                set_phase(phase)
            est = source.poll(now, joints)
            c0 = time.thread_time()
            loc_s = 0.0
            if est.fresh and not fixed_source:
                stats = getattr(source, "stats", None)
                if stats is not None and stats.localise_s:
                    loc_s = stats.localise_s[-1]
            seen_any = seen_any or est.status != "not_seen"
            extrapolated_any = extrapolated_any or est.status == "extrapolation"
            if est.ok:
                target = np.asarray(est.position_m, dtype=float)
                last_ok = now
            if est.hand_offset_m is not None:
                offset = np.asarray(est.hand_offset_m, dtype=float)
                offset_known = True
            torso = self.kin.torso_deg(joints)
            plan_s = 0.0
            # phases ---------------------------------------------------------------------------
            if phase is Phase.LOOK:
                if est.reachable is False:
                    unreachable_any = True
                if est.fresh:
                    steady = steady + 1 if est.ok and est.reachable is not False else 0
                if steady >= cfg.steady_frames and target is not None:
                    p0 = time.thread_time()
                    ok, why = True, ""
                    if cfg.feasibility_check:
                        if last_refused is not None and float(np.linalg.norm(target - last_refused)) < 0.01:
                            ok = False  # refused a moment ago at (nearly) the same place
                        else:
                            ok, why = self.check_target(target, joints, allowance)
                    plan_s = time.thread_time() - p0
                    if ok:
                        phase = Phase.SIDE
                        reach_started = now
                        log.info("reach: target (%.3f, %.3f, %.3f) m, approaching", *target)
                    else:
                        if why:
                            refusals.append(why)
                            log.info("reach: %s", why)
                            last_refused = target.copy()
                        unreachable_any = True
                        steady = 0
                        if fixed_source:
                            outcome, message = ReachOutcome.UNREACHABLE, why
                if outcome is None and now - t0 >= cfg.look_timeout_s:
                    if unreachable_any:
                        outcome = ReachOutcome.UNREACHABLE
                        message = refusals[-1] if refusals else "the classifier says the object is out of reach"
                    elif extrapolated_any:
                        outcome, message = ReachOutcome.EXTRAPOLATION, "the localiser's input stays outside its range"
                    elif not seen_any:
                        outcome, message = ReachOutcome.NOT_SEEN, "the object was not seen"
                    else:
                        outcome, message = ReachOutcome.TIMEOUT, "no steady estimate"
            elif est.fresh and est.out_of_reach and phase in (Phase.SIDE, Phase.VIA, Phase.APPROACH):
                # (once at the object the hand is in the cameras' view next to it, and the classifier,
                # which never saw a hand there, no longer judges the object alone)
                log.info("reach: the classifier now says out of reach (p=%.2f): looking again", est.probability)
                phase, steady, reach_started, settle_since, way_best = Phase.LOOK, 0, None, None, None
            elif last_ok is None or now - last_ok > cfg.lost_timeout_s:
                outcome, message = ReachOutcome.LOST, "the object was lost from view"
            # the task -------------------------------------------------------------------------
            qdot = np.zeros(n_arm)
            g_meas = None
            if phase is not Phase.LOOK and target is not None and outcome is None:
                a_des = desired_axis(self.kin.frames(torso, q_ref)[5][:3, 3], target)
                goal = target if phase is Phase.CLOSE else self._pregrasp_from(target, a_des)
                # the nominal grasp point goes where the seen hand should be, less the model's error
                goal = goal - offset
                if phase in (Phase.SIDE, Phase.VIA):
                    goal = goal - cfg.via_below_m * _UP
                    goal[2] = max(goal[2], min(cfg.via_min_z_m, target[2]))
                if phase is Phase.SIDE:
                    if cfg.side_y_m is None or goal[1] <= cfg.side_y_m:
                        phase = Phase.VIA
                    else:
                        goal[1] = cfg.side_y_m
                speed = cfg.close_speed_m_s if phase is Phase.CLOSE else cfg.approach_speed_m_s
                qdot = self._cartesian_qdot(torso, q_ref, goal, a_des, speed)
                g_meas, n_m, a_m, _, _ = self.kin.task(torso, q_meas, self.grasp)
                dist = float(np.linalg.norm(goal - g_meas))
                # a waypoint is passed when the hand is near it, or as near as the arm gets (no progress)
                if phase is not Phase.CLOSE and (way_best is None or dist < way_best[0] - 0.003):
                    way_best = (dist, now)
                stalled = phase is not Phase.CLOSE and now - way_best[1] > 0.4
                if phase is Phase.SIDE:
                    beside = g_meas[1] <= cfg.side_y_m + 0.07 and abs(g_meas[2] - goal[2]) < cfg.via_tolerance_m
                    if beside or dist < cfg.via_tolerance_m or stalled:
                        phase, way_best = Phase.VIA, None
                elif phase is Phase.VIA and (dist < cfg.via_tolerance_m or stalled):
                    phase, way_best = Phase.APPROACH, None
                elif phase is Phase.APPROACH and (dist < cfg.pregrasp_tolerance_m or (stalled and dist < 0.03)):
                    if corrected and not offset_known:
                        phase, way_best, hold_since = Phase.PREGRASP, None, now
                        log.info("reach: at the pre-grasp point, looking at the hand")
                    else:
                        phase, way_best = Phase.CLOSE, None
                        log.info("reach: at the pre-grasp point, closing in")
                elif phase is Phase.PREGRASP and (offset_known or now - hold_since >= cfg.pregrasp_hold_s):
                    phase, way_best = Phase.CLOSE, None
                    if offset_known:
                        log.info("reach: hand offset (%.1f, %.1f, %.1f) mm, closing in", *(1000 * offset))
                    else:
                        log.info("reach: the hand was not seen at the pre-grasp point; closing in uncorrected")
                elif phase is Phase.CLOSE:
                    err = float(np.linalg.norm(target - offset - g_meas))
                    ang = max(_angle_deg(n_m, _UP), _angle_deg(a_m, a_des))
                    still = float(np.max(np.abs(v_ref))) < cfg.settle_speed_deg_s
                    if err < cfg.tolerance_m and ang < cfg.orientation_tolerance_deg and still:
                        settle_since = now if settle_since is None else settle_since
                        # with a hand correction, done once the cameras have seen the hand where it
                        # settled (or it stays hidden for a while)
                        t_hand = getattr(source.hand, "t_last", None) if corrected else None  # type: ignore[attr-defined]
                        seen_settled = not corrected or (t_hand is not None and t_hand >= settle_since) or (
                            now - settle_since >= cfg.pregrasp_hold_s)
                        if now - settle_since >= cfg.settle_s and seen_settled:
                            outcome, message = ReachOutcome.REACHED, f"within {err * 1000:.1f} mm of the estimate"
                    else:
                        settle_since = None
            # trajectory step ------------------------------------------------------------------
            q_new, v_new = self._ruckig_step(qdot)
            ctrl_s = time.thread_time() - c0 - plan_s
            # guard ------------------------------------------------------------------------------
            if self.guards is not None and k % cfg.guard_every == 0:
                g0 = time.thread_time()
                guard = self.guards[1] if phase is Phase.CLOSE else self.guards[0]
                q_stop = q_new + np.sign(v_new) * v_new * v_new / (2.0 * self._amax)
                st = self._guard_check(guard, joints, q_stop, self._placer_now(now))
                guard_ms.append(1000.0 * (time.thread_time() - g0))
                if st is not None:
                    guard_status = st
                    outcome, message = ReachOutcome.GUARD_STOP, f"guard: {st}"
            if outcome is None or outcome is ReachOutcome.REACHED:
                self._send(q_new)
                q_ref, v_ref, a_ref = q_new, v_new, np.asarray(inp.current_acceleration, dtype=float)
            else:
                # the step judged unsafe is not sent; brake from the state last commanded
                inp.current_position = q_ref.tolist()
                inp.current_velocity = v_ref.tolist()
                inp.current_acceleration = a_ref.tolist()
            tick_ms.append(1000.0 * ctrl_s)
            if est.fresh and not fixed_source:
                vision_ms.append(1000.0 * (ctrl_s + loc_s))
            if g_meas is None:
                g_meas = self.kin.task(torso, q_meas, self.grasp)[0]
            tr_t.append(now - t0)
            tr_ph.append(int(phase))
            tr_tg.append(target if target is not None else nan3)
            tr_g.append(g_meas)
            if self.observer is not None:
                self.observer(now, phase, joints)
            k += 1
            if outcome is None and now - t0 >= cfg.timeout_s:
                outcome, message = ReachOutcome.TIMEOUT, f"not reached within {cfg.timeout_s:g} s"
            if outcome is None:
                clock.sleep(max(0.0, t0 + k * self.dt_s - clock.now()))
        self._brake(q_ref, v_ref)
        self._recording = False
        joints = self.read_joints()
        g_end = self.grasp_point(joints)
        nominal_err = float(np.linalg.norm(g_end - target)) if target is not None else float("nan")
        log.info("reach: %s (%s) after %.2f s", outcome.value, message, clock.now() - t0)
        return ReachResult(
            outcome=outcome, message=message, duration_s=clock.now() - t0, ticks=k, target_m=target,
            grasp_nominal_m=g_end, nominal_error_m=nominal_err, q_deg={n: joints[n] for n in ARM},
            guard=guard_status, refusals=refusals, trace_t_s=np.array(tr_t), trace_phase=np.array(tr_ph, dtype=int),
            trace_target_m=np.array(tr_tg).reshape(-1, 3), trace_grasp_m=np.array(tr_g).reshape(-1, 3),
            tick_ms=np.array(tick_ms), vision_tick_ms=np.array(vision_ms), guard_ms=np.array(guard_ms),
            reach_started_s=None if reach_started is None else reach_started - t0,
            hand_offset_m=offset.copy() if offset_known else None,
            hand_samples=int(getattr(getattr(source, "hand", None), "samples", 0)),
        )

    def _brake(self, q_ref: np.ndarray, v_ref: np.ndarray, max_ticks: int = 200) -> None:
        """Bring the commanded arm to rest within the limits, streaming as usual."""
        if float(np.max(np.abs(v_ref))) < 1e-6:
            return
        inp, out = self._inp, self._out
        inp.target_velocity = [0.0] * len(ARM)
        t0 = self.clock.now()
        for k in range(1, max_ticks + 1):
            try:
                res = self._otg.update(inp, out)
            except RuckigError as exc:  # cannot happen with consistent states; hold where it is then
                log.warning("reach: braking trajectory failed (%s); holding the last set point", exc)
                return
            q_new = np.clip(np.asarray(out.new_position, dtype=float), self.limits.min_deg + 0.1,
                            self.limits.max_deg - 0.1)
            out.pass_to_input(inp)
            inp.current_position = q_new.tolist()
            self._send(q_new)
            if res == Result.Finished or float(np.max(np.abs(out.new_velocity))) < 1e-6:
                break
            self.clock.sleep(max(0.0, t0 + k * self.dt_s - self.clock.now()))

    # joint-space moves --------------------------------------------------------------------------

    def move_arm(
        self,
        target_deg: Mapping[str, float],
        *,
        guard: Any | None = None,
        speed_scale: float = 1.0,
        allow_start_violation: bool = False,
    ) -> bool:
        """A planned joint-space move of the arm (ruckig, offline) streamed in position-direct mode.

        With a guard the plan is checked along its whole length first and watched while it runs
        (``allow_start_violation``: a move that starts inside a margin may run if it never gets
        closer, e.g. one that backs away). Returns False if the guard refused or stopped it (the
        arm is then braked where it is).
        """
        from controller.trajectory import MotionLimits, TrajectoryRunner, plan, plan_stop

        self._set_direct()
        joints = self.read_joints()
        lim = MotionLimits(ARM, self.limits.min_deg, self.limits.max_deg, self._vmax * speed_scale,
                           self._amax * speed_scale**2, self._jmax * speed_scale**3)
        start = np.array([joints[n] for n in ARM])
        goal = np.array([float(target_deg.get(n, joints[n])) for n in ARM])
        move = plan(lim, start, goal, label="arm")
        if guard is not None and self.placer is not None:
            full = {n: joints[n] for n in HUMANOID_JOINT_NAMES if n in joints}
            placer = self.placer()
            chk = guard.check_plan(move, placer, humanoid_pose=full, placer_pose=placer,
                                   allow_start_violation=allow_start_violation)
            if not chk.ok:
                log.info("arm move refused by the guard: %s at %.0f mm", chk.pair, 1000 * (chk.distance_m or 0))
                return False
        runner = TrajectoryRunner(self.clock, self.config.rate_hz)

        def sink(sp) -> None:
            self.arm.move_direct(sp.as_dict())

        start_d = None
        if guard is not None and self.placer is not None and allow_start_violation:
            start_d = guard.distances(joints, self.placer())[0] - guard.margins_m

        def monitor(t_s: float, sps) -> object | None:
            if guard is None or self.placer is None:
                return None
            h = self.read_joints()
            placer_now = self._placer_now(self.clock.now())
            if start_d is None:
                st = guard.watch(h, placer_now)
                return st if st.stop else None
            # backing out of a margin: stop only on a pair that gets closer than it started
            d = guard.distances(h, placer_now)[0] - guard.margins_m
            bad = (d < 0.0) & (d < np.minimum(start_d, 0.0) - 0.002)
            if np.any(bad):
                k = int(np.argmin(np.where(bad, d, np.inf)))
                return f"guard: {guard.pairs[k][0]}-{guard.pairs[k][1]} closing in while backing out"
            return None

        res = runner.run([move], [sink], monitor=monitor)
        if not res.completed:
            sp = res.last_setpoints[0]
            stop = plan_stop(sp.position_deg, sp.velocity_deg_s, sp.acceleration_deg_s2, lim)
            runner.run([stop], [sink])
            return False
        return True

    def retreat(self, rest_deg: Mapping[str, float], *, guard: Any | None = None) -> bool:
        """Back out the way the last reach came in (:meth:`retrace`), then a planned joint move to
        ``rest_deg``; if the retrace cannot run, the hand first goes straight back to where the
        reach's pre-grasp point was (down and back from the object). All guarded."""
        ok = self.retrace(guard=guard)
        if not ok:
            joints = self.read_joints()
            g = self.grasp_point(joints)
            a = desired_axis(self.kin.shoulder(joints), g)
            back = g - self.config.pregrasp_back_m * a - self.config.pregrasp_below_m * _UP
            self.move_hand([back], guard=guard, tolerance_m=0.02)
        return self.move_arm(rest_deg, guard=guard, allow_start_violation=True)


# --------------------------------------------------------------------------------------------------
# the collision guard for reaching

#: Pairs that meet at a grasp by design: the hand under the block (whose guard sphere also takes in
#: the finger tips), the marker on the hand beside it, the gripper right behind it, the forearm below it.
GRASP_PAIRS: tuple[tuple[str, str], ...] = (
    ("hand", "block"),
    ("hand", "placer_gripper"),
    ("hand_marker", "block"),
    ("hand_marker", "placer_gripper"),
    ("forearm", "block"),
    ("forearm", "placer_gripper"),
)


def grasp_pair_margins(
    model: Any,
    base_joints_deg: Mapping[str, float],
    *,
    grasp: GraspGeometry | None = None,
    config: ReachConfig | None = None,
    samples: int = 24,
    seed: int = 0,
    tolerance_m: float = 0.02,
    margin_m: float = 0.03,
    workspace: tuple[Sequence[float], Sequence[float]] | None = None,
) -> dict[tuple[str, str], float]:
    """Margins for :data:`GRASP_PAIRS` sized from the nominal model at grasps.

    The guard's capsules are fatter than the bodies (a hand 3 cm thick is a capsule of 7.5 cm, the
    block's sphere takes in the fingers), so at a correct grasp these pairs overlap in the model.
    Random reachable grasps are solved with the nominal arm and placer; each pair's margin is its
    smallest distance there less ``tolerance_m`` (never more than ``margin_m``): the guard then
    lets the hand go as close as a grasp needs, and no closer. Every other pair keeps its margin.
    """
    from controller.safety import CollisionGuard
    from drivers.kinematics import NOMINAL_LAYOUT, UnreachableError, invert_transform, katana_ik

    cfg = config or ReachConfig()
    grasp = grasp or GraspGeometry.for_block()
    guard = CollisionGuard(model, margin_m=margin_m)
    base_T_root = invert_transform(np.asarray(model.placer.root_T_base))
    lo, hi = (np.asarray(v, dtype=float) for v in (workspace or (NOMINAL_LAYOUT.block_workspace_min_m,
                                                                  NOMINAL_LAYOUT.block_workspace_max_m)))
    rng = np.random.default_rng(seed)
    pref = {n: float(cfg.preferred_deg.get(n, 0.0)) for n in ARM}
    best = {pair: math.inf for pair in GRASP_PAIRS}
    found = tries = 0
    while found < samples and tries < 100 * samples:
        tries += 1
        p = rng.uniform(lo, hi)
        res = solve_ik(p, base_joints_deg, None, grasp, cfg, restarts=[pref])
        if not res.converged:
            continue
        try:
            motors = katana_ik(model.placer.geom, base_T_root[:3, :3] @ p + base_T_root[:3, 3])
        except UnreachableError:
            continue
        found += 1
        h = {n: float(base_joints_deg.get(n, 0.0)) for n in HUMANOID_JOINT_NAMES}
        h.update(res.as_dict())
        d = guard.min_distances(h, motors)
        for pair in GRASP_PAIRS:
            for key, v in d.items():
                if set(key) == set(pair):
                    best[pair] = min(best[pair], v)
    if found == 0:
        raise ReachError("grasp_pair_margins: no reachable grasp found in the workspace")
    return {pair: float(min(margin_m, v - tolerance_m)) for pair, v in best.items() if math.isfinite(v)}
