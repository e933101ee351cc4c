"""The reach's phase machine: one control tick after another, each phase a method over a small state.

``ReachRun`` polls the target source, lets the current phase decide (look, side, via, approach, pre-grasp hold,
close), steps the velocity stream toward the task, has the guard watch the step, and records the trace;
``ReachState`` is everything a phase reads or changes between ticks.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.reach.config import ARM, ReachError
from controller.reach.grasp import desired_axis
from controller.reach.looks import FusedLooks, Look, fuse_looks
from controller.reach.result import Phase, ReachOutcome, ReachResult
from controller.reach.target import FixedTarget, TargetEstimate, TargetSource
from controller.reach.vectors import UP, angle_deg
from drivers.description.names import GAZE_JOINTS

if TYPE_CHECKING:
    from controller.reach.controller import ReachController

log = logging.getLogger(__name__)

_FAR = (Phase.SIDE, Phase.VIA, Phase.APPROACH)  # the hand on its way, not yet at the object


@dataclass
class ReachState:
    """What the phases of one reach share from tick to tick."""

    phase: Phase = Phase.LOOK
    target: np.ndarray | None = None  # the last usable estimate (root, m)
    last_ok_s: float | None = None  # when it came
    offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the hand correction (seen - nominal)
    offset_known: bool = False
    steady: int = 0  # consecutive fresh usable estimates while looking
    refusals: list[str] = field(default_factory=list)
    last_refused: np.ndarray | None = None
    reach_started_s: float | None = None
    hold_since_s: float | None = None  # at the pre-grasp point since
    settle_since_s: float | None = None  # within tolerance and still since
    way_best: tuple[float, float] | None = None  # (nearest distance to the waypoint, when)
    seen_any: bool = False
    extrapolated_any: bool = False
    unreachable_any: bool = False
    outcome: ReachOutcome | None = None
    message: str = ""
    guard_status: Any = None
    # looking again while the uncertainty is too large: the looks so far, their fusion once committed, the
    # shift from the source's estimate to the fused one (added to every later estimate), when this look began
    looks: list[Look] = field(default_factory=list)
    looked: list[int] = field(default_factory=list)  # the source's look index of each entry of ``looks``
    fused: FusedLooks | None = None  # the fusion committed to
    fusion: FusedLooks | None = None  # the last fusion, committed to or not (a reach that gave up)
    over_tolerance: str | None = None  # why the fusion committed to was still over the grasp tolerance
    shift_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    raw_target: np.ndarray | None = None  # the source's own last usable estimate (no shift)
    look_started_s: float | None = None

    def end(self, outcome: ReachOutcome, message: str) -> None:
        self.outcome, self.message = outcome, message

    def enter(self, phase: Phase) -> None:
        """Go on to the next waypoint's phase (the progress watch starts again)."""
        self.phase, self.way_best = phase, None


@dataclass
class ReachTrace:
    """One row per tick, and the tick timings (ms of the control thread's CPU time)."""

    t_s: list[float] = field(default_factory=list)
    phase: list[int] = field(default_factory=list)
    target_m: list[np.ndarray] = field(default_factory=list)
    grasp_m: list[np.ndarray] = field(default_factory=list)
    tick_ms: list[float] = field(default_factory=list)
    vision_ms: list[float] = field(default_factory=list)
    guard_ms: list[float] = field(default_factory=list)


@dataclass
class _Tick:
    """The measurements of one tick that the phases decide on."""

    now_s: float
    joints: dict[str, float]
    q_meas: np.ndarray
    torso: np.ndarray
    est: TargetEstimate


class ReachRun:
    """One reach of ``ctl`` toward what ``source`` reports (see :meth:`ReachController.reach`)."""

    def __init__(self, ctl: ReachController, source: TargetSource) -> None:
        self.ctl = ctl
        self.cfg = ctl.config
        self.source = source
        self.fixed_source = isinstance(source, FixedTarget)
        self.set_phase = getattr(source, "set_phase", None)
        self.corrected = getattr(source, "hand", None) is not None  # the source measures the hand's offset
        self.allowance_m = self.cfg.hand_error_allowance_m if self.corrected else 0.0
        self.state = ReachState()
        self.trace = ReachTrace()

    # the loop -----------------------------------------------------------------------------------

    def run(self) -> ReachResult:
        ctl, cfg, clock, st = self.ctl, self.cfg, self.ctl.clock, self.state
        ctl.set_direct()
        joints = ctl.read_joints()
        missing = [n for n in ARM if n not in joints]
        if missing:
            raise ReachError(f"ReachController: the joint buses report no '{missing[0]}' (no left-arm bus?)")
        q_meas = np.array([joints[n] for n in ARM])
        n_arm = len(ARM)
        ctl.stream.start(q_meas)
        q_ref = q_meas.copy()
        v_ref = np.zeros(n_arm)
        a_ref = np.zeros(n_arm)
        ctl.guarded.forget_placer()
        ctl.last_stream = [q_meas.copy()]
        ctl.recording = True
        t0 = clock.now()
        k = 0
        nan3 = np.full(3, np.nan)
        tr = self.trace
        while st.outcome is None:
            now = clock.now()
            joints = ctl.read_joints()
            q_meas = np.array([joints[n] for n in ARM])
            if self.set_phase is not None:
                self.set_phase(st.phase)
            est = self.source.poll(now, joints)
            c0 = time.thread_time()
            loc_s = 0.0
            if est.fresh and not self.fixed_source:
                stats = getattr(self.source, "stats", None)
                if stats is not None and stats.localise_s:
                    loc_s = stats.localise_s[-1]
            self._take(est, now)
            tick = _Tick(now, joints, q_meas, ctl.kin.torso_deg(joints), est)
            plan_s = 0.0
            # phases ---------------------------------------------------------------------------
            if st.phase is Phase.LOOK:
                plan_s = self.look(tick, t0)
            elif est.fresh and est.out_of_reach and st.phase in _FAR:
                self.look_again(est)
            elif st.last_ok_s is None or now - st.last_ok_s > cfg.lost_timeout_s:
                st.end(ReachOutcome.LOST, "the object was lost from view")
            # the task -------------------------------------------------------------------------
            qdot = np.zeros(n_arm)
            g_meas = None
            if st.phase is not Phase.LOOK and st.target is not None and st.outcome is None:
                qdot, g_meas = self.steer(tick, q_ref, v_ref)
            # trajectory step ------------------------------------------------------------------
            q_new, v_new = ctl.stream.step(qdot)
            ctrl_s = time.thread_time() - c0 - plan_s
            # guard ------------------------------------------------------------------------------
            if ctl.guards is not None and k % cfg.guard_every == 0:
                g0 = time.thread_time()
                guard = ctl.guarded.for_phase(st.phase is Phase.CLOSE)
                q_stop = q_new + np.sign(v_new) * v_new * v_new / (2.0 * ctl.amax_deg_s2)
                gs = ctl.guarded.braking_check(guard, joints, q_stop, ctl.guarded.placer_now(now))
                tr.guard_ms.append(1000.0 * (time.thread_time() - g0))
                if gs is not None:
                    st.guard_status = gs
                    st.end(ReachOutcome.GUARD_STOP, f"guard: {gs}")
            if st.outcome is None or st.outcome is ReachOutcome.REACHED:
                ctl.send(q_new)
                q_ref, v_ref, a_ref = q_new, v_new, ctl.stream.acceleration_deg_s2
            else:
                # the step judged unsafe is not sent; brake from the state last commanded
                ctl.stream.restore(q_ref, v_ref, a_ref)
            tr.tick_ms.append(1000.0 * ctrl_s)
            if est.fresh and not self.fixed_source:
                tr.vision_ms.append(1000.0 * (ctrl_s + loc_s))
            if g_meas is None:
                g_meas = ctl.kin.task(tick.torso, q_meas, ctl.grasp)[0]
            tr.t_s.append(now - t0)
            tr.phase.append(int(st.phase))
            tr.target_m.append(st.target if st.target is not None else nan3)
            tr.grasp_m.append(g_meas)
            if ctl.observer is not None:
                ctl.observer(now, st.phase, joints)
            k += 1
            if st.outcome is None and now - t0 >= cfg.timeout_s:
                st.end(ReachOutcome.TIMEOUT, f"not reached within {cfg.timeout_s:g} s")
            if st.outcome is None:
                clock.sleep(max(0.0, t0 + k * ctl.dt_s - clock.now()))
        ctl.brake(v_ref)
        ctl.recording = False
        return self._result(t0, k)

    def _take(self, est: TargetEstimate, now_s: float) -> None:
        """What a tick's estimate tells every phase: seen at all, outside the range, where, the hand's offset."""
        st = self.state
        st.seen_any = st.seen_any or est.status != "not_seen"
        st.extrapolated_any = st.extrapolated_any or est.status == "extrapolation"
        if est.ok:
            st.raw_target = np.asarray(est.position_m, dtype=float)
            st.target = st.raw_target + st.shift_m
            st.last_ok_s = now_s
        if est.hand_offset_m is not None:
            st.offset_m = np.asarray(est.hand_offset_m, dtype=float)
            st.offset_known = True

    def _result(self, t0: float, ticks: int) -> ReachResult:
        ctl, st, tr, clock = self.ctl, self.state, self.trace, self.ctl.clock
        assert st.outcome is not None
        joints = ctl.read_joints()
        g_end = ctl.grasp_point(joints)
        target = st.target
        nominal_err = float(np.linalg.norm(g_end - target)) if target is not None else float("nan")
        log.info("reach: %s (%s) after %.2f s", st.outcome.value, st.message, clock.now() - t0)
        return ReachResult(
            outcome=st.outcome, message=st.message, duration_s=clock.now() - t0, ticks=ticks, target_m=target,
            grasp_nominal_m=g_end, nominal_error_m=nominal_err, q_deg={n: joints[n] for n in ARM},
            guard=st.guard_status, refusals=st.refusals, trace_t_s=np.array(tr.t_s),
            trace_phase=np.array(tr.phase, dtype=int), trace_target_m=np.array(tr.target_m).reshape(-1, 3),
            trace_grasp_m=np.array(tr.grasp_m).reshape(-1, 3), tick_ms=np.array(tr.tick_ms),
            vision_tick_ms=np.array(tr.vision_ms), guard_ms=np.array(tr.guard_ms),
            reach_started_s=None if st.reach_started_s is None else st.reach_started_s - t0,
            hand_offset_m=st.offset_m.copy() if st.offset_known else None,
            hand_samples=int(getattr(getattr(self.source, "hand", None), "samples", 0)),
            looks=[lk.brief() for lk in st.looks],
            fused=None if st.fusion is None else {
                "position_m": [float(v) for v in st.fusion.position_m],
                "sigma_mm": [1000.0 * float(v) for v in st.fusion.sigma_m], "radius_mm": 1000.0 * st.fusion.radius_m,
                "shift_mm": [1000.0 * float(v) for v in st.shift_m], "looks": st.fusion.looks,
                "committed": st.fused is not None, "over_tolerance": st.over_tolerance},
        )

    # looking ------------------------------------------------------------------------------------

    def look(self, tick: _Tick, t0: float) -> float:
        """Hold the arm and keep looking until the estimate is steady, reachable and feasible; the CPU time
        the feasibility check took (s, not counted in the tick)."""
        st, cfg, est, now = self.state, self.cfg, tick.est, tick.now_s
        plan_s = 0.0
        if est.reachable is False:
            st.unreachable_any = True
        if est.fresh:
            st.steady = st.steady + 1 if est.ok and est.reachable is not False else 0
        target = st.target
        if st.steady >= cfg.steady_frames and target is not None and self.uncertain(tick):
            target = None  # looking again, or given up
        elif target is not None:
            target = st.target  # the looks' fusion, once committed to
        if st.steady >= cfg.steady_frames and target is not None:
            p0 = time.thread_time()
            ok, why = True, ""
            if cfg.feasibility_check:
                if st.last_refused is not None and float(np.linalg.norm(target - st.last_refused)) < (
                        cfg.refused_again_within_m):
                    ok = False  # refused a moment ago at (nearly) the same place
                else:
                    ok, why = self.ctl.check_target(target, tick.joints, self.allowance_m)
            plan_s = time.thread_time() - p0
            if ok:
                st.phase = Phase.SIDE
                st.reach_started_s = now
                log.info("reach: target (%.3f, %.3f, %.3f) m, approaching", *target)
            else:
                if why:
                    st.refusals.append(why)
                    log.info("reach: %s", why)
                    st.last_refused = target.copy()
                st.unreachable_any = True
                st.steady = 0
                if self.fixed_source:
                    st.end(ReachOutcome.UNREACHABLE, why)
        if st.outcome is None and now - (t0 if st.look_started_s is None else st.look_started_s) >= cfg.look_timeout_s:
            if st.unreachable_any:
                st.end(ReachOutcome.UNREACHABLE,
                       st.refusals[-1] if st.refusals else "the classifier says the object is out of reach")
            elif st.extrapolated_any:
                st.end(ReachOutcome.EXTRAPOLATION, "the localiser's input stays outside its range")
            elif not st.seen_any:
                st.end(ReachOutcome.NOT_SEEN, "the object was not seen")
            else:
                st.end(ReachOutcome.TIMEOUT, "no steady estimate")
        return plan_s

    def uncertain(self, tick: _Tick) -> bool:
        """With ``look_again`` "sigma": whether the steady estimate is still too uncertain to commit to.

        The look's estimate and its calibrated sigma join the looks so far; their fusion commits
        when its 95 % radius is within ``grasp_tolerance_m`` (the target becomes the fused estimate,
        and later estimates are shifted by the same amount). Otherwise the source looks again from
        another head pose (``relook``), until ``max_looks`` looks or the source has no other pose: then
        the reach ends ``uncertain``, the reason in its message. A localiser without a calibrated sigma,
        or a source that cannot move the head, commits at once as before."""
        st, cfg, est = self.state, self.cfg, tick.est
        if cfg.look_again != "sigma" or st.fused is not None:
            return False
        sigma = None if est.sigma_m is None else np.asarray(est.sigma_m, dtype=float)
        if sigma is None or est.radius_m is None or st.raw_target is None or not np.all(np.isfinite(sigma)):
            return False
        look = Look(st.raw_target.copy(), sigma.copy(), float(est.radius_m), tick.now_s,
                    {n: float(tick.joints[n]) for n in GAZE_JOINTS if n in tick.joints})
        if st.looked and st.looked[-1] == est.look:
            st.looks[-1] = look  # the same look, steadier
        else:
            st.looks.append(look)
            st.looked.append(est.look)
        fused = st.fusion = fuse_looks(st.looks)
        tol = cfg.grasp_tolerance_m
        if fused.radius_m <= tol:
            self._commit(fused)
            return False
        why = (f"after {len(st.looks)} look{'s' if len(st.looks) > 1 else ''} the target's 95 % radius is "
               f"{1000 * fused.radius_m:.1f} mm, more than the grasp tolerates ({1000 * tol:.1f} mm)")
        relook = getattr(self.source, "relook", None)
        out_of_looks = len(st.looks) >= cfg.max_looks
        if not out_of_looks and relook is not None and relook(tick.now_s, tick.joints):
            log.info("reach: %s: looking again", why)
            st.steady = 0
            st.look_started_s = tick.now_s
            return True
        if not out_of_looks:
            why = f"{why}; no other head pose to look from"
        if cfg.when_still_uncertain == "reach":
            log.warning("reach: %s; reaching for the looks' fusion all the same", why)
            st.over_tolerance = why
            self._commit(fused)
            return False
        st.end(ReachOutcome.UNCERTAIN, why)
        return True

    def _commit(self, fused: FusedLooks) -> None:
        """The reach commits to the looks' fusion: it becomes the target, later estimates shifted alike."""
        st = self.state
        st.fused = fused
        st.shift_m = fused.position_m - st.raw_target
        st.target = fused.position_m.copy()
        if len(st.looks) > 1:
            log.info("reach: %d looks fused, 95 %% radius %.1f mm (first look %.1f mm)", len(st.looks),
                     1000 * fused.radius_m, 1000 * st.looks[0].radius_m)

    def look_again(self, est: TargetEstimate) -> None:
        """On the way, the classifier now says out of reach: back to looking.

        (Once at the object the hand is in the cameras' view next to it, and the classifier, which
        never saw a hand there, no longer judges the object alone.)"""
        log.info("reach: the classifier now says out of reach (p=%.2f): looking again", est.probability)
        st = self.state
        st.phase, st.steady, st.reach_started_s, st.settle_since_s, st.way_best = Phase.LOOK, 0, None, None, None

    # on the way and closing in ------------------------------------------------------------------

    def goal(self, target: np.ndarray, a_des: np.ndarray) -> np.ndarray:
        """Where the nominal grasp point heads in this phase (SIDE turns into VIA once beside the workspace)."""
        st, cfg = self.state, self.cfg
        goal = target if st.phase is Phase.CLOSE else self.ctl.pregrasp_from(target, a_des)
        # the nominal grasp point goes where the seen hand should be, less the model's error
        goal = goal - st.offset_m
        if st.phase in (Phase.SIDE, Phase.VIA):
            goal = goal - cfg.via_below_m * UP
            goal[2] = max(goal[2], min(cfg.via_min_z_m, target[2]))
        if st.phase is Phase.SIDE:
            if cfg.side_y_m is None or goal[1] <= cfg.side_y_m:
                st.phase = Phase.VIA
            else:
                goal[1] = cfg.side_y_m
        return goal

    def steer(self, tick: _Tick, q_ref: np.ndarray, v_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint velocities toward this phase's goal, and the phase's own check for moving on;
        (qdot, the measured grasp point)."""
        ctl, st, cfg = self.ctl, self.state, self.cfg
        target = st.target
        assert target is not None
        a_des = desired_axis(ctl.kin.frames(tick.torso, q_ref)[5][:3, 3], target)
        goal = self.goal(target, a_des)
        speed = cfg.close_speed_m_s if st.phase is Phase.CLOSE else cfg.approach_speed_m_s
        qdot = ctl.cartesian_qdot(tick.torso, q_ref, goal, a_des, speed)
        g_meas, n_m, a_m, _, _ = ctl.kin.task(tick.torso, tick.q_meas, ctl.grasp)
        dist = float(np.linalg.norm(goal - g_meas))
        # a waypoint is passed when the hand is near it, or as near as the arm gets (no progress)
        if st.phase is not Phase.CLOSE and (st.way_best is None or dist < st.way_best[0] - cfg.waypoint_progress_m):
            st.way_best = (dist, tick.now_s)
        stalled = st.phase is not Phase.CLOSE and tick.now_s - st.way_best[1] > cfg.waypoint_stall_s  # type: ignore[index]
        if st.phase is Phase.SIDE:
            self.side(g_meas, goal, dist, stalled)
        elif st.phase is Phase.VIA:
            self.via(dist, stalled)
        elif st.phase is Phase.APPROACH:
            self.approach(tick.now_s, dist, stalled)
        elif st.phase is Phase.PREGRASP:
            self.pregrasp(tick.now_s)
        elif st.phase is Phase.CLOSE:
            self.close(tick.now_s, g_meas, n_m, a_m, a_des, v_ref)
        return qdot, g_meas

    def side(self, g_meas: np.ndarray, goal: np.ndarray, dist: float, stalled: bool) -> None:
        """Down beside the workspace: on to VIA once beside it at the via height, there, or stalled."""
        cfg = self.cfg
        assert cfg.side_y_m is not None  # (SIDE turns into VIA at once without a side)
        beside = (g_meas[1] <= cfg.side_y_m + cfg.side_reached_within_m
                  and abs(g_meas[2] - goal[2]) < cfg.via_tolerance_m)
        if beside or dist < cfg.via_tolerance_m or stalled:
            self.state.enter(Phase.VIA)

    def via(self, dist: float, stalled: bool) -> None:
        """Across under the pre-grasp point: on to APPROACH once there (or stalled)."""
        if dist < self.cfg.via_tolerance_m or stalled:
            self.state.enter(Phase.APPROACH)

    def approach(self, now_s: float, dist: float, stalled: bool) -> None:
        """To the pre-grasp point: then hold there for the hand's offset (with a correction not yet
        measured) or close in."""
        cfg, st = self.cfg, self.state
        if dist < cfg.pregrasp_tolerance_m or (stalled and dist < cfg.pregrasp_stall_tolerance_m):
            if self.corrected and not st.offset_known:
                st.enter(Phase.PREGRASP)
                st.hold_since_s = now_s
                log.info("reach: at the pre-grasp point, looking at the hand")
            else:
                st.enter(Phase.CLOSE)
                log.info("reach: at the pre-grasp point, closing in")

    def pregrasp(self, now_s: float) -> None:
        """Held at the pre-grasp point until the hand's offset is known, at most ``pregrasp_hold_s``."""
        st = self.state
        assert st.hold_since_s is not None
        if st.offset_known or now_s - st.hold_since_s >= self.cfg.pregrasp_hold_s:
            st.enter(Phase.CLOSE)
            if st.offset_known:
                log.info("reach: hand offset (%.1f, %.1f, %.1f) mm, closing in", *(1000 * st.offset_m))
            else:
                log.info("reach: the hand was not seen at the pre-grasp point; closing in uncorrected")

    def close(self, now_s: float, g_meas: np.ndarray, n_m: np.ndarray, a_m: np.ndarray, a_des: np.ndarray,
              v_ref: np.ndarray) -> None:
        """Slowly in to the target: reached once the (corrected) grasp point stays within tolerance, nearly still,
        for ``settle_s`` (with a hand correction: and the hand was seen where it settled, or stays hidden)."""
        cfg, st = self.cfg, self.state
        assert st.target is not None
        err = float(np.linalg.norm(st.target - st.offset_m - g_meas))
        ang = max(angle_deg(n_m, UP), angle_deg(a_m, a_des))
        still = float(np.max(np.abs(v_ref))) < cfg.settle_speed_deg_s
        if err < cfg.tolerance_m and ang < cfg.orientation_tolerance_deg and still:
            st.settle_since_s = now_s if st.settle_since_s is None else st.settle_since_s
            # with a hand correction, done once the cameras have seen the hand where it
            # settled (or it stays hidden for a while)
            t_hand = getattr(getattr(self.source, "hand", None), "t_last", None) if self.corrected else None
            seen_settled = not self.corrected or (t_hand is not None and t_hand >= st.settle_since_s) or (
                now_s - st.settle_since_s >= cfg.pregrasp_hold_s)
            if now_s - st.settle_since_s >= cfg.settle_s and seen_settled:
                st.end(ReachOutcome.REACHED, f"within {err * 1000:.1f} mm of the estimate")
        else:
            st.settle_since_s = None
