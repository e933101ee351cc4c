"""One guarded motion of both robots: plan, check, stream watched, settle; brake, retreat, recover.

Every move of the humanoid and the placer is planned from the measured positions (ruckig), checked
by the collision guard along its whole length, and streamed with a braking watch; a guard stop
brakes both robots, inhibits every motion driver, retreats to the safe poses and plans again.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller import trajectory as traj
from controller.braking import BrakingWatch
from controller.guard_verdicts import GuardError, GuardStatus, PlanCheck
from controller.motion.braked import run_braked
from controller.motion.devices import MotionDevices
from controller.motion.errors import MotionError, MoveRefused
from controller.motion.profiled import synchronised_speeds
from controller.motion.recovery import DeviceRecovery
from controller.motion.sections import Sections, untimed
from controller.motion.settings import MotionCounts, MotionSettings, MotionTally
from controller.motion.streaming import HumanoidSender, moves, no_op, setpoint_sink
from controller.safety import CollisionGuard
from controller.trajectory import plan, plan_stops, plan_synchronised
from drivers.base import Clock, DeviceError, StaleReadingError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MovePair:
    """A synchronised move of both robots, planned from the positions they were measured at."""

    humanoid: traj.PlannedMove
    placer: traj.PlannedMove
    humanoid_from_deg: dict[str, float]
    placer_from_deg: dict[str, float]


class GuardedMotion:
    """Moves the humanoid and the placer together under a :class:`~controller.safety.CollisionGuard`.

    ``move(humanoid_target, placer_target)`` is the whole sequence (``None``: that robot holds);
    ``plan_pair`` / ``check`` / ``run`` / ``settle`` / ``brake_and_retreat`` are its steps.
    ``placer_route`` / ``move_placer_profiled`` move the placer alone on the servos' own profiles
    along legs the guard checked against the humanoid held where it is. ``on_retreat`` is called
    when a guard stop starts a brake and retreat (the placer no longer shows what it showed).
    """

    def __init__(
        self,
        devices: MotionDevices,
        guard: CollisionGuard,
        humanoid_limits: traj.MotionLimits,
        placer_limits: traj.MotionLimits,
        *,
        settings: MotionSettings | None = None,
        clock: Clock | None = None,
        rate_hz: float = 20.0,
        humanoid_vmax_deg_s: np.ndarray | None = None,
        placer_vmax_deg_s: np.ndarray | None = None,
        fixed_humanoid_deg: Mapping[str, float] | None = None,
        counts: MotionCounts | None = None,
        section: Sections = untimed,
        observer: Any | None = None,
        on_retreat: Callable[[], None] | None = None,
    ) -> None:
        self.dev = devices
        self.guard = guard
        self.h_limits = humanoid_limits
        self.p_limits = placer_limits
        self.h_names: tuple[str, ...] = tuple(humanoid_limits.names)
        self.p_names: tuple[str, ...] = tuple(placer_limits.names)
        self.settings = settings or MotionSettings()
        self.clock: Clock = clock if clock is not None else devices.clock
        self.runner = traj.TrajectoryRunner(self.clock, rate_hz)
        self.h_vmax = (humanoid_limits.max_velocity_deg_s if humanoid_vmax_deg_s is None
                       else np.asarray(humanoid_vmax_deg_s, dtype=float)).copy()
        self.p_vmax = (placer_limits.max_velocity_deg_s if placer_vmax_deg_s is None
                       else np.asarray(placer_vmax_deg_s, dtype=float)).copy()
        self.fixed_deg = dict(fixed_humanoid_deg or {})
        self.section = section
        self.observer = observer
        self.on_retreat = on_retreat
        self.counts: MotionCounts = counts if counts is not None else MotionTally()
        self.recovery = DeviceRecovery(devices, self.clock, self.settings, counts_of=lambda: self.counts,
                                       section=section)
        self.placer_cache: dict[str, float] | None = None  # the placer's last reading (serial reads are slow)
        self._send_humanoid = HumanoidSender(devices.joints, devices.buses)

    # ------------------------------------------------------------------ readings

    def positions(self) -> dict[str, Any]:
        """The joints' latest readings, waiting a little (on the clock) for fresh ones if one is stale."""
        for _ in range(self.settings.stale_retries):
            try:
                return self.dev.joints.positions()
            except StaleReadingError:
                self.clock.sleep(self.settings.stale_wait_s)
        return self.dev.joints.positions()

    def humanoid_now(self) -> dict[str, float]:
        with self.section("bus"):
            return {n: float(r.value) for n, r in self.positions().items()}

    def placer_now(self) -> dict[str, float]:
        r = self.dev.placer.read_positions_deg()
        self.placer_cache = {n: float(r.value[n]) for n in self.p_names}
        return dict(self.placer_cache)

    # ------------------------------------------------------------------ the sequence

    def move(self, h_target: Mapping[str, float] | None, p_target: Mapping[str, float] | None) -> None:
        """Move both robots (``None``: hold; joints a target leaves out hold) on a checked, watched,
        synchronised trajectory, and wait until they settle; after a guard stop, brake, retreat to the
        safe poses and try once more. :class:`MoveRefused` when the move was refused or stopped."""
        for round_ in range(2):
            pair = self.plan_pair(h_target, p_target)
            self.check(pair)
            hm, pm = pair.humanoid, pair.placer
            placer_moves = moves(pm)
            self.counts.moves += 1
            self.counts.placer_moves += int(placer_moves)
            res = self.run(hm, pm, placer_moves, watch=True)
            if res.completed:
                self.settle(hm, pm if placer_moves else None)
                return
            if not isinstance(res.stopped_by, GuardStatus):
                raise MoveRefused("guard_stop")
            self.counts.collisions_avoided += 1
            log.warning("guard stop (%s): braking and retreating", res.stopped_by)
            self.brake_and_retreat(res)
            if round_ == 1:
                break
        raise MoveRefused("guard_stop")

    def _clip(self, limits: traj.MotionLimits, values: np.ndarray) -> np.ndarray:
        return np.clip(values, limits.min_deg, limits.max_deg)

    def plan_pair(self, h_target: Mapping[str, float] | None, p_target: Mapping[str, float] | None) -> MovePair:
        """A synchronised move of both robots from where they are measured (the placer read again
        only when it is to move or was never read). :class:`MoveRefused` when ruckig refuses it."""
        h_now = self.humanoid_now()
        with self.section("bus"):
            p_now = self.placer_now() if (p_target is not None or self.placer_cache is None) else dict(
                self.placer_cache)
        hl, pl = self.h_limits, self.p_limits
        h0 = self._clip(hl, np.array([h_now[n] for n in self.h_names]))
        p0 = self._clip(pl, np.array([p_now[n] for n in self.p_names]))
        # joints a target leaves out stay where they are
        h1 = h0 if h_target is None else self._clip(
            hl, np.array([float(h_target.get(n, h_now[n])) for n in self.h_names]))
        p1 = p0 if p_target is None else self._clip(
            pl, np.array([float(p_target.get(n, p_now[n])) for n in self.p_names]))
        with self.section("planning"):
            try:
                hm, pm = plan_synchronised([traj.MoveRequest(hl, h0, h1, label="humanoid"),
                                            traj.MoveRequest(pl, p0, p1, label="placer")])
            except traj.TrajectoryError as exc:
                log.warning("move not planned: %s", exc)
                raise MoveRefused("plan_error") from None
        return MovePair(hm, pm, h_now, p_now)

    def check(self, pair: MovePair) -> None:
        """The guard along the whole planned pair; :class:`MoveRefused` ("guard_rejected") if it fails."""
        with self.section("planning"):
            chk = self.check_plan(pair.humanoid, pair.placer, dt_s=self.settings.plan_check_step_s)
        if not chk.ok:
            raise MoveRefused("guard_rejected")

    def check_plan(self, humanoid: Any, placer: Any, *, guard: CollisionGuard | None = None, **kwargs: Any
                   ) -> PlanCheck:
        """The guard's (or ``guard``'s) verdict on a planned move of either robot (each a
        :class:`~controller.trajectory.PlannedMove` or a held pose; ``kwargs`` as
        :meth:`CollisionGuard.check_plan`), counted."""
        chk = (guard or self.guard).check_plan(humanoid, placer, **kwargs)
        self.counts.plans_checked += 1
        if not chk.ok:
            self.counts.plans_rejected += 1
        return chk

    def run_braked(self, planned: Sequence[traj.PlannedMove], sinks: Sequence[Callable[[traj.Setpoint], None]],
                   limits: Sequence[traj.MotionLimits], monitor: Callable[[float, Sequence[traj.Setpoint]], Any] | None
                   ) -> traj.RunResult:
        """Stream ``planned`` through ``sinks`` with ``monitor`` watching; when it stops them, brake every
        move from its last set point within ``limits`` through the same sinks (the robot comes to rest
        where it is, not where it was going). The run's result says whether it completed."""
        res = run_braked(self.runner, planned, sinks, limits, monitor)
        if not res.completed:
            self.counts.collisions_avoided += int(isinstance(res.stopped_by, GuardStatus))
        return res

    def run(self, hm: traj.PlannedMove, pm: traj.PlannedMove, placer_moves: bool, watch: bool) -> traj.RunResult:
        """Stream both moves at the control rate; with ``watch``, a :class:`BrakingWatch` may stop them."""
        s = self.settings
        h_sink = self._sink(hm, self._send_humanoid, self.h_vmax)
        p_sink = (self._sink(pm, self._send_placer, self.p_vmax, every=s.placer_every,
                             speed_step=s.placer_speed_step) if placer_moves else no_op)

        # The placer is read every tick while it moves, and every ``placer_every`` ticks while it
        # should hold (a placer that moves when it should not is what the watch is for).
        every = 1 if placer_moves else s.placer_every
        ticks = [0]

        def measured():
            h = {n: float(r.value) for n, r in self.positions().items()}
            if ticks[0] % every == 0 or self.placer_cache is None:
                self.placer_now()
            ticks[0] += 1
            return h, self.placer_cache

        obs = self.observer
        if obs is not None:
            obs.on_move(self.dev.clock.now(), [hm, pm])
        monitor = None
        if watch:
            braking = BrakingWatch(self.guard, [hm, pm], [self.h_limits, self.p_limits], tick_s=self.runner.dt_s,
                                   check_every=s.brake_check_every, measured=measured)

            def monitor(t_s: float, setpoints: Sequence[traj.Setpoint]):
                try:
                    status = braking(t_s, setpoints)
                    if obs is not None:
                        obs.on_tick(self.dev.clock.now(), braking.last_measured[0], braking.last_measured[1],
                                    status or braking.last_watch)
                    return status
                except traj.TrajectoryError as exc:
                    # the measured distances of this tick were checked first and were clear; only the
                    # look-ahead brake could not be planned: go on, the next check plans it again
                    self.counts.brake_check_errors += 1
                    log.warning("brake check not planned at t=%.3f s: %s", t_s, str(exc)[:160])
                    return None

        with self.section("moving"):
            try:
                return self.runner.run([hm, pm], [h_sink, p_sink], monitor=monitor)
            except DeviceError:
                self.recovery.stop_all()
                raise

    def _sink(self, move: traj.PlannedMove, send, vmax: np.ndarray, every: int = 1,
              speed_step: float | None = None) -> Callable[[traj.Setpoint], None]:
        s = self.settings
        return setpoint_sink(move, send, vmax, self.runner.dt_s, every=every, speed_step=speed_step,
                             headroom=s.speed_headroom, min_speed_deg_s=s.min_stream_speed_deg_s)

    def _send_placer(self, targets: dict, speeds: dict, final: bool) -> None:
        self.dev.placer.move_to(targets, speeds)

    def settle(self, hm: traj.PlannedMove, pm: traj.PlannedMove | None) -> None:
        """Wait on the clock until the humanoid reads its target (and the placer reports arrival)."""
        s = self.settings
        target = dict(zip(hm.names, hm.end_deg, strict=True))
        clock = self.clock
        with self.section("moving"):
            if pm is not None:
                arrived = self.dev.placer.wait_arrived(timeout_s=s.placer_timeout_s)
                self.placer_cache = {n: float(arrived.value[n]) for n in self.p_names}
            deadline = clock.now() + s.settle_timeout_s
            last = None
            while True:
                h = {n: float(r.value) for n, r in self.positions().items()}
                err = max(abs(h[n] - target[n]) for n in self.h_names)
                if err <= s.settle_tolerance_deg and last is not None and max(
                        abs(h[n] - last[n]) for n in self.h_names) <= s.still_tolerance_deg:
                    return
                if clock.now() >= deadline:
                    raise MoveRefused("settle_timeout")
                last = h
                clock.sleep(s.settle_poll_s)

    def brake_and_retreat(self, res: traj.RunResult) -> None:
        """After a guard stop: brake both robots within their limits, inhibit every motion driver,
        retreat to the safe poses (each stage frees only the robot it moves), release them all.
        :class:`MotionError` when there is no safe retreat (the drivers then stay inhibited)."""
        s = self.settings
        placer_moving = bool(np.any(np.abs(res.last_setpoints[1].velocity_deg_s) > 1e-9))
        if not placer_moving:
            # the placer was meant to hold: whatever moves it now, stop it where it is
            self.dev.placer.stop()
        try:
            brakes = plan_stops(res.last_setpoints, [self.h_limits, self.p_limits])
        except traj.TrajectoryError as exc:
            # no synchronised brake: every servo brakes on its own, within its own limits
            log.warning("brake not planned (%s): stopping every joint where it is", exc)
            self.recovery.stop_all()
            brakes = None
        if brakes is not None:
            self.run(brakes[0], brakes[1], placer_moving, watch=False)
        with self.section("moving"):
            if placer_moving:
                self.dev.placer.wait_arrived(timeout_s=s.placer_timeout_s)
            else:
                self._wait_placer_still()
            if brakes is None:
                self.dev.joints.wait_until_done(timeout_s=s.settle_timeout_s)
        if self.on_retreat is not None:
            self.on_retreat()
        # The guard has tripped: every motion driver refuses moves (and holds) until the retreat is
        # done; each retreat stage frees only the robot it moves. After a MotionError (no safe
        # retreat) they stay inhibited.
        stuck = True
        try:
            self.inhibit_all(f"guard stop ({res.stopped_by})")
            h_now = {**self.fixed_deg, **self.humanoid_now()}
            with self.section("bus"):
                p_now = self.placer_now()
            try:
                with self.section("planning"):
                    retreat = self.guard.retreat_plan(h_now, p_now, self.h_limits, self.p_limits)
            except GuardError as exc:
                raise MotionError(f"the guard stopped a move and finds no safe retreat: {exc}") from None
            self.counts.retreats += 1
            for hm, pm in retreat.stages:
                placer_moves = moves(pm)
                if moves(hm):
                    for bus in self.dev.buses.values():
                        bus.release_motion()
                if placer_moves:
                    self.dev.placer.release_motion()
                res2 = self.run(hm, pm, placer_moves, watch=False)
                if not res2.completed:
                    raise MotionError("retreat did not complete")
                self.settle(hm, pm if placer_moves else None)
            stuck = False
        except MotionError:
            raise
        except BaseException:
            stuck = False  # a device error or a refused move: the caller's fault handling takes over
            raise
        finally:
            if not stuck:
                self.release_all()

    def inhibit_all(self, reason: str) -> None:
        """The guard's interlock at the drivers: every motion driver refuses moves and holds."""
        for dev in self.dev.devices():
            dev.inhibit_motion(reason, stop=True)

    def release_all(self) -> None:
        for dev in self.dev.devices():
            dev.release_motion()

    def _wait_placer_still(self) -> None:
        deadline = self.clock.now() + self.settings.placer_timeout_s
        while self.dev.placer.is_moving():
            if self.clock.now() >= deadline:
                raise MoveRefused("settle_timeout")
            self.clock.sleep(self.settings.placer_poll_s)

    # ------------------------------------------------------------------ the placer alone, on its own profiles

    def check_placer_leg(self, humanoid_deg: Mapping[str, float], start_deg: Mapping[str, float],
                         target_deg: Mapping[str, float]) -> PlanCheck:
        """The guard along a placer move from ``start_deg`` to ``target_deg`` (planned within the
        placer's limits; every motor arriving together is the joint-space line the guard checks)
        with the humanoid held at ``humanoid_deg``."""
        names = self.p_names
        move = plan(self.p_limits, [start_deg[n] for n in names], [target_deg[n] for n in names], label="placer")
        chk = self.check_plan(humanoid_deg, move, humanoid_pose=humanoid_deg, placer_pose=start_deg)
        log.debug("placer move check: %s, closest %s at %.1f mm", chk.ok, chk.min_pair, 1000 * chk.min_distance_m)
        return chk

    def placer_route(self, target_deg: Mapping[str, float], via_deg: Sequence[Mapping[str, float]] = ()
                     ) -> list[dict[str, float]] | None:
        """The legs that take the placer to ``target_deg`` clear of the humanoid as it stands now:
        straight there, else through each ``via_deg`` pose in turn; ``None`` when no way is clear."""
        h = {n: r.value for n, r in self.dev.joints.positions().items()}
        start = self.placer_deg()
        target = dict(target_deg)
        if self.check_placer_leg(h, start, target).ok:
            return [target]
        for via in via_deg:
            leg = dict(via)
            if self.check_placer_leg(h, start, leg).ok and self.check_placer_leg(h, leg, target).ok:
                return [leg, target]
        return None

    def placer_deg(self) -> dict[str, float]:
        return dict(self.dev.placer.read_positions_deg().value)

    def move_placer_profiled(self, legs: Sequence[Mapping[str, float]], *, speed_deg_s: float | None = None,
                             speed_share: float = 0.6, wait: bool = True, timeout_s: float = 60.0) -> None:
        """Send the placer along checked ``legs`` on its own motion profiles, every motor of a leg
        arriving together (at most ``speed_deg_s``, or ``speed_share`` of its limit, on the longest
        move); every leg but the last is waited for, the last one only with ``wait``."""
        for i, leg in enumerate(legs):
            last = i == len(legs) - 1
            caps = {n: (speed_share * float(self.p_vmax[k]) if speed_deg_s is None else float(speed_deg_s))
                    for k, n in enumerate(self.p_names)}
            speeds = synchronised_speeds(self.placer_deg(), leg, caps, self.settings.min_stream_speed_deg_s)
            self.dev.placer.move_to(dict(leg), speeds)
            if wait or not last:
                self.dev.placer.wait_arrived(timeout_s=timeout_s)
