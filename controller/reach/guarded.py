"""The reach's guarded motion: every place the collision guard checks, watches or stops an arm motion.

``ReachGuard``: the guards (approach, close) and the placer's measured position; check, run (braked by
``controller.motion``) and settle a planned arm move; the pose, braking-ahead and backing-out checks.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from controller.motion.backing_out import BackingOutWatch
from controller.motion.braked import run_braked
from controller.reach.config import ARM, ReachError
from drivers.base import Clock
from drivers.description import HUMANOID_JOINT_NAMES

log = logging.getLogger(__name__)


class ReachGuard:
    """The collision guards of a reach and the placer's measured position they are checked against.

    ``guards``: ``(approach, close)`` or None (nothing is checked); ``placer``: returns the placer's measured
    motor angles, refreshed at most every ``placer_period_s`` on the control path.
    """

    def __init__(
        self, guards: tuple[Any, Any] | None, placer: Callable[[], Mapping[str, float]] | None, clock: Clock,
        read_joints: Callable[[], dict[str, float]], *, placer_period_s: float, backing_out_slack_m: float,
    ) -> None:
        if guards is not None and placer is None:
            raise ReachError("ReachController: a collision guard needs the placer's measured position (placer=...)")
        self.guards = guards
        self.placer = placer
        self.clock = clock
        self.read_joints = read_joints
        self.placer_period_s = float(placer_period_s)
        self.slack_m = float(backing_out_slack_m)
        self._arm_cols = np.array([HUMANOID_JOINT_NAMES.index(n) for n in ARM])
        self._placer_cache: tuple[float, dict[str, float]] | None = None

    @property
    def active(self) -> bool:
        return self.guards is not None and self.placer is not None

    def forget_placer(self) -> None:
        """Read the placer afresh next time (a new motion starts)."""
        self._placer_cache = None

    def placer_now(self, now_s: float) -> dict[str, float]:
        c = self._placer_cache
        if c is None or now_s - c[0] >= self.placer_period_s:
            motors = {k: float(v) for k, v in self.placer().items()}  # type: ignore[misc]
            self._placer_cache = (now_s, motors)
            return motors
        return c[1]

    def for_phase(self, closing: bool) -> Any:
        """The guard for the approach, or for closing in."""
        assert self.guards is not None
        return self.guards[1] if closing else self.guards[0]

    # poses --------------------------------------------------------------------------------------

    def pose_stop(self, closing: bool, humanoid_deg: Mapping[str, float]) -> Any | None:
        """The guard's stop status if the arm stood at this pose now (None: clear, or no guard)."""
        if not self.active:
            return None
        st = self.for_phase(closing).watch(humanoid_deg, self.placer_now(self.clock.now()))
        return st if st.stop else None

    def braking_check(self, guard: Any, h_meas: Mapping[str, float], q_stop: np.ndarray,
                      placer: Mapping[str, float]) -> Any | None:
        """The guard on the measured pose and on where the arm would come to rest if it braked now."""
        from controller.guard_verdicts import GuardStatus
        from drivers.description import humanoid_vector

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

    def backing_out(self, guard: Any | None, joints_deg: Mapping[str, float],
                    placer_deg: Mapping[str, float]) -> BackingOutWatch | None:
        """The backing-out watch for a motion starting at ``joints_deg`` (None without a guard)."""
        if guard is None or self.placer is None:
            return None
        return BackingOutWatch(guard, joints_deg, placer_deg, tolerance_m=self.slack_m)

    # planned joint moves: check, run watched, brake -------------------------------------------

    def check(self, move: Any, joints_deg: Mapping[str, float], *, guard: Any | None,
              allow_start_violation: bool) -> bool:
        """The guard's check of a planned arm move along its whole length, the placer held where it is
        (True without a guard)."""
        if guard is None or self.placer is None:
            return True
        full = {n: joints_deg[n] for n in HUMANOID_JOINT_NAMES if n in joints_deg}
        placer = self.placer()
        chk = guard.check_plan(move, placer, humanoid_pose=full, placer_pose=placer,
                               allow_start_violation=allow_start_violation)
        if not chk.ok:
            log.info("arm move refused by the guard: %s at %.0f mm", chk.pair, 1000 * (chk.distance_m or 0))
        return bool(chk.ok)

    def run(self, move: Any, joints_deg: Mapping[str, float], sink: Callable[[Any], None], limits: Any,
            rate_hz: float, *, guard: Any | None, allow_start_violation: bool) -> Any:
        """Stream a checked arm move, watched (the guard on the measured poses, or, for a move that starts
        inside a margin, the backing-out watch), braked to rest within ``limits`` if the watch stops it.
        The trajectory runner's ``RunResult``."""
        from controller.trajectory import TrajectoryRunner

        guarded = guard is not None and self.placer is not None
        backing = (self.backing_out(guard, joints_deg, self.placer())  # type: ignore[misc]
                   if guarded and allow_start_violation else None)

        def monitor(t_s: float, sps) -> object | None:
            if not guarded:
                return None
            h = self.read_joints()
            placer_now = self.placer_now(self.clock.now())
            if backing is None:
                st = guard.watch(h, placer_now)
                return st if st.stop else None
            pair = backing.closing_pair(h, placer_now)
            return None if pair is None else f"guard: {pair[0]}-{pair[1]} closing in while backing out"

        return run_braked(TrajectoryRunner(self.clock, rate_hz), [move], [sink], [limits], monitor)

    # settling -----------------------------------------------------------------------------------

    def settle(self, target_deg: np.ndarray, tolerance_deg: float, timeout_s: float,
               tick_s: float) -> tuple[dict[str, float], np.ndarray]:
        """Wait until the arm reads within ``tolerance_deg`` of ``target_deg`` (ARM order) or the timeout;
        the last (joints, arm angles) read."""
        t_end = self.clock.now() + timeout_s
        while True:
            joints = self.read_joints()
            q_meas = np.array([joints[n] for n in ARM])
            if float(np.max(np.abs(q_meas - target_deg))) < tolerance_deg or self.clock.now() >= t_end:
                return joints, q_meas
            self.clock.sleep(tick_s)
