"""The braking watch: a trajectory runner's monitor that stops both robots while they can still brake clear."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import numpy as np

from controller.guard_verdicts import GuardStatus
from controller.safety import CollisionGuard
from controller.trajectory import MotionLimits, PlannedMove, Setpoint, plan_stop

log = logging.getLogger(__name__)


class BrakingWatch:
    """A ``TrajectoryRunner`` monitor: stop while both robots can still brake clear of the margin.

    A robot moving fast needs far more than any margin to stop, so watching distances alone comes
    too late. This monitor (1) checks the measured positions on every tick, when a ``measured``
    callable is given, with :meth:`CollisionGuard.watch`; and (2) every ``check_every`` ticks plans
    the brakes both robots would make from the commanded state ``check_every`` ticks ahead and checks
    those braking paths with :meth:`CollisionGuard.check_plan` (margin only, no plan clearance).
    If that path is not clear it stops now — the brake from the current state is the one the
    previous check verified, so a stop by this rule always brakes on a checked path.

    ``moves`` are the (humanoid, placer) moves being run, in the runner's order; ``limits`` their
    joint limits; ``tick_s`` the runner's period; ``humanoid_pose`` / ``placer_pose`` the joints the
    moves do not cover. ``measured()`` returns (humanoid, placer) positions as mappings or arrays.
    Returns the :class:`GuardStatus` that stopped the run (the runner keeps it in ``stopped_by``).
    """

    def __init__(
        self,
        guard: CollisionGuard,
        moves: Sequence[PlannedMove],
        limits: Sequence[MotionLimits],
        tick_s: float,
        check_every: int = 5,
        measured=None,
        humanoid_pose: Mapping[str, float] | np.ndarray | None = None,
        placer_pose: Mapping[str, float] | np.ndarray | None = None,
        dt_s: float = 0.05,
    ) -> None:
        if len(moves) != 2 or len(limits) != 2:
            raise ValueError("BrakingWatch: give the (humanoid, placer) moves and their limits")
        if not math.isfinite(tick_s) or tick_s <= 0:
            raise ValueError(f"BrakingWatch: tick_s is {tick_s} (must be finite and > 0)")
        if int(check_every) < 1:
            raise ValueError(f"BrakingWatch: check_every is {check_every} (must be >= 1)")
        self.guard = guard
        self.moves = list(moves)
        self.limits = list(limits)
        self.check_every = int(check_every)
        self.lookahead_s = self.check_every * float(tick_s)
        self.measured = measured
        self.humanoid_pose = humanoid_pose
        self.placer_pose = placer_pose
        self.dt_s = float(dt_s)
        self.ticks = 0
        self.brake_checks = 0
        self.last_watch: GuardStatus | None = None  # the latest tick's watch verdict (for onlookers)
        self.last_measured: tuple = ({}, None)

    def __call__(self, t_s: float, setpoints: Sequence[Setpoint]) -> GuardStatus | None:
        tick = self.ticks
        self.ticks += 1
        if self.measured is not None:
            self.last_measured = self.measured()
            status = self.guard.watch(*self.last_measured)
            self.last_watch = status
            if status.stop:
                return status
        if tick % self.check_every:
            return None
        t_next = t_s + self.lookahead_s
        if all(t_next >= m.duration_s for m in self.moves):
            return None  # from there on the move is the checked plan coming to rest
        brakes = []
        for move, lim in zip(self.moves, self.limits, strict=True):
            pos, vel, acc = move.at_time(t_next)
            brakes.append(plan_stop(pos, vel, acc, lim, label="brake check"))
        self.brake_checks += 1
        check = self.guard._evaluate_plan(brakes[0], brakes[1], self.dt_s, self.humanoid_pose, self.placer_pose,
                                          False, 0.0)
        if check.ok:
            return None
        self.guard.stats.stops += 1
        log.warning("guard stop at t=%.3f s: a brake %.3f s later would bring %s-%s to %.1f mm",
                    t_s, self.lookahead_s, *check.pair, check.distance_m * 1e3)
        return GuardStatus("stop", check.pair, check.distance_m, check.pair)
