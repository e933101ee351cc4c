"""The reach controller: streams the left arm's joints so that the grasp point goes where it is asked.

``ReachController`` wires the arm model, the solver, the velocity stream and the guard together; ``reach`` runs
the phase machine (:mod:`controller.reach.phases`), ``move_hand``, ``move_arm``, ``retrace`` and ``retreat``
are the guarded moves around it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from controller.reach.arm_model import ArmModel, arm_model
from controller.reach.config import ARM, ReachConfig, ReachError
from controller.reach.grasp import GraspGeometry, desired_axis, grasp_point_root
from controller.reach.guarded import ReachGuard
from controller.reach.ik import adaptive_damping, dls_solve, orientation_error, solve_ik
from controller.reach.limits import ArmLimits
from controller.reach.result import Phase, ReachResult
from controller.reach.stream import VelocityStream
from controller.reach.target import TargetSource
from controller.reach.vectors import UP
from drivers.base import Clock
from drivers.description import HUMANOID_JOINT_NAMES, HumanoidGeometry

log = logging.getLogger(__name__)


class ArmBus(Protocol):
    def move_direct(self, targets_deg: Mapping[str, float]) -> None: ...


class JointReader(Protocol):
    def positions(self, names: Sequence[str] | None = None) -> Mapping[str, Any]: ...


def _value(r: Any) -> float:
    return float(getattr(r, "value", r))


class ReachController:
    """Reaches with the left arm (how: ``docs/reach.md``).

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
        self.kin = arm_model(kinematics)
        self.grasp = grasp or GraspGeometry.for_block()
        if guards is None or isinstance(guards, tuple):
            self.guards = guards
        else:
            self.guards = (guards, guards)
        cfg = self.config
        self.guarded = ReachGuard(self.guards, placer, clock, self.read_joints, placer_period_s=cfg.placer_period_s,
                                backing_out_slack_m=cfg.backing_out_slack_m)
        self.placer = placer
        self.observer = observer
        if not callable(getattr(arm, "move_direct", None)):
            raise ReachError("ReachController: the arm's joint bus cannot stream position set points (no move_direct)")
        self.dt_s = 1.0 / cfg.rate_hz
        self._lo = self.limits.min_deg + cfg.joint_margin_deg
        self._hi = self.limits.max_deg - cfg.joint_margin_deg
        if np.any(self._lo >= self._hi):
            raise ReachError("ReachController: joint_margin_deg leaves no range for some arm joint")
        self._vmax = self.limits.velocity_deg_s * cfg.velocity_scale
        self.amax_deg_s2 = self.limits.acceleration_deg_s2 * cfg.acceleration_scale
        self._jmax = self.limits.jerk_deg_s3 * cfg.acceleration_scale
        self._pref = np.array([cfg.preferred_deg.get(n, 0.5 * (self._lo[i] + self._hi[i])) for i, n in enumerate(ARM)])
        self._weights = np.array([1.0, 1.0, 1.0, cfg.rotation_weight_m, cfg.rotation_weight_m, cfg.rotation_weight_m])
        self._deadband_rad = math.radians(cfg.orientation_deadband_deg)
        self.stream = VelocityStream(self.dt_s, self._vmax, self.amax_deg_s2, self._jmax,
                                     self.limits.min_deg + cfg.command_limit_margin_deg,
                                     self.limits.max_deg - cfg.command_limit_margin_deg)
        self.last_stream: list[np.ndarray] = []
        self.recording = False

    # helpers ------------------------------------------------------------------------------------

    def read_joints(self) -> dict[str, float]:
        return {n: _value(r) for n, r in self.joints.positions().items()}

    def grasp_point(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The nominal grasp point (root, m) at these joint angles."""
        return grasp_point_root(self.kin.palm_pose(joints_deg), self.grasp)

    def pregrasp(self, target_m: np.ndarray, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The pre-grasp point for ``target_m``: behind and below it, not lower than ``via_min_z_m``."""
        return self.pregrasp_from(np.asarray(target_m, dtype=float), desired_axis(self.kin.shoulder(joints_deg),
                                                                                   target_m))

    def pregrasp_from(self, target_m: np.ndarray, axis: np.ndarray) -> np.ndarray:
        """The pre-grasp point for ``target_m`` with the hand along ``axis``."""
        cfg = self.config
        p = target_m - cfg.pregrasp_back_m * axis - cfg.pregrasp_below_m * UP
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
        cfg = self.config
        start = {n: float(joints_deg[n]) for n in ARM}
        checks = (("pre-grasp", self.pregrasp(target, joints_deg), cfg.pregrasp_check_tolerance_m + allowance_m,
                   cfg.pregrasp_check_orientation_deg, False),
                  ("target", target, max(cfg.tolerance_m, cfg.target_check_min_tolerance_m) + allowance_m,
                   cfg.orientation_tolerance_deg, True))
        for what, p, tol_m, tol_deg, closing in checks:
            res = solve_ik(p, joints_deg, self.kin, self.grasp, cfg, self.limits, start_deg=start,
                           tolerance_m=tol_m, orientation_tolerance_deg=tol_deg,
                           restarts=[{n: self._pref[i] for i, n in enumerate(ARM)}])
            where = f"{what} ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"
            if not res.converged:
                return False, (f"{where} is out of the arm's reach (nominal IK: {res.position_error_m * 1000:.0f} mm, "
                               f"{res.orientation_error_deg:.0f} deg off)")
            start = res.as_dict()
            h = {n: float(v) for n, v in joints_deg.items() if n in HUMANOID_JOINT_NAMES}
            h.update(start)
            st = self.guarded.pose_stop(closing, h)
            if st is not None:
                return False, (f"{where}: the guard would stop the arm there ({st.pair[0]}-{st.pair[1]} at "
                               f"{st.distance_m * 1000:.0f} mm)")
        return True, ""

    def cartesian_qdot(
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
            w = cfg.rotation_gain_per_s * orientation_error(nrm, ax, UP, a_des, self._deadband_rad)
            nw = float(np.linalg.norm(w))
            if nw > cfg.max_angular_speed_rad_s:
                w *= cfg.max_angular_speed_rad_s / nw
            weights = self._weights
        # joint speed box: the speed limit, and what still lets the joint brake before its limit
        v_hi = np.minimum(self._vmax, np.sqrt(2.0 * self.amax_deg_s2 * np.maximum(self._hi - q_ref, 0.0)))
        v_lo = -np.minimum(self._vmax, np.sqrt(2.0 * self.amax_deg_s2 * np.maximum(q_ref - self._lo, 0.0)))
        null = cfg.null_gain_per_s * np.radians(self._pref - q_ref)
        return np.degrees(dls_solve(jg, np.concatenate([v_lin, w]), weights, np.radians(v_lo), np.radians(v_hi),
                                    adaptive_damping(jg, cfg), null))

    def send(self, q_deg: np.ndarray) -> None:
        """Stream one set point to the arm (recorded for the retrace while a reach runs)."""
        self.arm.move_direct({n: float(v) for n, v in zip(ARM, q_deg, strict=True)})
        if self.recording:
            self.last_stream.append(np.array(q_deg, dtype=float))

    def brake(self, v_ref: np.ndarray) -> None:
        """Bring the commanded arm to rest within the limits, streaming as usual."""
        self.stream.brake(v_ref, self.send, self.clock)

    def set_direct(self) -> None:
        setter = getattr(self.arm, "set_control_mode", None)
        if callable(setter):
            from drivers.can_joints import ControlMode

            setter(ControlMode.DIRECT, list(ARM))

    # the reach ----------------------------------------------------------------------------------

    def reach(self, source: TargetSource) -> ReachResult:
        """Run one reach until it ends (see :class:`ReachOutcome`); the arm is left braked in place."""
        from controller.reach.phases import ReachRun

        return ReachRun(self, source).run()

    # guarded moves around it --------------------------------------------------------------------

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
        self.set_direct()
        joints = self.read_joints()
        q_meas = np.array([joints[n] for n in ARM])
        self.stream.start(q_meas)
        v_ref = np.zeros(len(ARM))
        q_ref = q_meas.copy()
        self.guarded.forget_placer()
        pts = [np.asarray(p, dtype=float).reshape(3) for p in waypoints_m]
        backing = (self.guarded.backing_out(guard, joints, self.guarded.placer_now(self.clock.now()))
                   if guard is not None and self.placer is not None else None)
        via_tolerance_m = self.config.hand_waypoint_tolerance_factor * tolerance_m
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
            if float(np.linalg.norm(pts[i] - g_meas)) < (tolerance_m if last else via_tolerance_m):
                if last:
                    ok = True
                    break
                i += 1
            a_des = desired_axis(self.kin.frames(torso, q_ref)[5][:3, 3], pts[-1]) if orientation else None
            q_new, v_new = self.stream.step(self.cartesian_qdot(torso, q_ref, pts[i], a_des, speed_m_s))
            if backing is not None:
                h = {n: float(v) for n, v in joints.items() if n in HUMANOID_JOINT_NAMES}
                h.update({n: float(v) for n, v in zip(ARM, q_new, strict=True)})
                pair = backing.closing_pair(h, self.guarded.placer_now(now))
                if pair is not None:
                    log.info("move_hand stopped by the guard: %s-%s", *pair)
                    break
            self.arm.move_direct({n: float(v) for n, v in zip(ARM, q_new, strict=True)})
            q_ref, v_ref = q_new, v_new
            k += 1
            if now - t0 >= timeout_s:
                log.info("move_hand: waypoint %d not reached within %.1f s", i, timeout_s)
                break
            self.clock.sleep(max(0.0, t0 + k * self.dt_s - self.clock.now()))
        self.brake(v_ref)
        return ok

    def retrace(self, *, guard: Any | None = None, settle_timeout_s: float = 1.0) -> bool:
        """Play the last reach's command stream backward: the arm goes back the way it came.

        The stream was made under the velocity, acceleration and jerk limits, and so is its time
        reversal; the path was clear of everything when the arm came in (the guard watched it),
        so it is the natural way out. With a guard, a pair that gets closer than it was at the
        start (and inside its margin) stops the retrace. Returns False if stopped or if there is
        nothing to retrace from here.
        """
        cfg = self.config
        raw = self.last_stream
        stream = [q for i, q in enumerate(raw) if i == 0 or float(np.max(np.abs(q - raw[i - 1]))) > 1e-9]
        if len(stream) < 2:
            return False
        self.set_direct()
        # let the servos settle on the last set point first
        joints, q_meas = self.guarded.settle(stream[-1], cfg.retrace_settled_deg, settle_timeout_s, self.dt_s)
        off = float(np.max(np.abs(q_meas - stream[-1])))
        if off > cfg.retrace_max_offset_deg:
            log.info("retrace: the arm is %.1f deg from where the reach ended", off)
            return False
        backing = (self.guarded.backing_out(guard, joints, self.guarded.placer_now(self.clock.now()))
                   if guard is not None and self.placer is not None else None)
        self.guarded.forget_placer()
        t0 = self.clock.now()
        for k, q in enumerate(reversed(stream)):
            if backing is not None and k % cfg.guard_every == 0:
                h = {n: float(v) for n, v in self.read_joints().items() if n in HUMANOID_JOINT_NAMES}
                h.update({n: float(v) for n, v in zip(ARM, q, strict=True)})
                pair = backing.closing_pair(h, self.guarded.placer_now(self.clock.now()))
                if pair is not None:
                    log.info("retrace stopped by the guard: %s-%s", *pair)
                    return False
            self.arm.move_direct({n: float(v) for n, v in zip(ARM, q, strict=True)})
            self.clock.sleep(max(0.0, t0 + (k + 1) * self.dt_s - self.clock.now()))
        return True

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
        from controller.trajectory import MotionLimits, plan

        self.set_direct()
        joints = self.read_joints()
        lim = MotionLimits(ARM, self.limits.min_deg, self.limits.max_deg, self._vmax * speed_scale,
                           self.amax_deg_s2 * speed_scale**2, self._jmax * speed_scale**3)
        start = np.array([joints[n] for n in ARM])
        goal = np.array([float(target_deg.get(n, joints[n])) for n in ARM])
        move = plan(lim, start, goal, label="arm")

        def sink(sp) -> None:
            self.arm.move_direct(sp.as_dict())

        if not self.guarded.check(move, joints, guard=guard, allow_start_violation=allow_start_violation):
            return False
        res = self.guarded.run(move, joints, sink, lim, self.config.rate_hz, guard=guard,
                               allow_start_violation=allow_start_violation)
        return bool(res.completed)

    def retreat(self, rest_deg: Mapping[str, float], *, guard: Any | None = None) -> bool:
        """Back out the way the last reach came in (:meth:`retrace`), then a planned joint move to
        ``rest_deg``; if the retrace cannot run, the hand first goes straight back to where the
        reach's pre-grasp point was (down and back from the object). All guarded."""
        ok = self.retrace(guard=guard)
        if not ok:
            joints = self.read_joints()
            g = self.grasp_point(joints)
            a = desired_axis(self.kin.shoulder(joints), g)
            back = g - self.config.pregrasp_back_m * a - self.config.pregrasp_below_m * UP
            self.move_hand([back], guard=guard, tolerance_m=self.config.retreat_tolerance_m)
        return self.move_arm(rest_deg, guard=guard, allow_start_violation=True)
