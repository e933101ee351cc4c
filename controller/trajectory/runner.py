"""Stepping planned moves at the control rate on a ``Clock``, with a monitor that may stop the run."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from controller.trajectory.limits import TrajectoryError
from controller.trajectory.moves import PlannedMove, Setpoint
from drivers.base import Clock

log = logging.getLogger(__name__)

Sink = Callable[[Setpoint], None]


@dataclass(frozen=True)
class RunResult:
    """How a run ended: ``completed`` (all moves reached their end) or stopped by the monitor."""

    completed: bool
    ticks: int
    t_s: float  # trajectory time of the last setpoint sent
    last_setpoints: list[Setpoint]
    stopped_by: object | None = None  # what the monitor returned when it stopped the run


class TrajectoryRunner:
    """Steps planned moves at a fixed control rate on a ``Clock``.

    On each tick it evaluates every move at the tick's trajectory time, hands each setpoint to its
    sink, asks the optional monitor whether to go on, and sleeps until the next tick. Ticks are
    scheduled on the grid ``t0 + k / rate_hz`` so that a slow tick does not make the move drift.
    The last tick is exactly at the longest move's end.
    """

    def __init__(self, clock: Clock, rate_hz: float) -> None:
        rate = float(rate_hz)
        if not math.isfinite(rate) or rate <= 0:
            raise TrajectoryError(f"TrajectoryRunner: rate_hz is {rate_hz} (must be finite and > 0)")
        self.clock = clock
        self.rate_hz = rate
        self.dt_s = 1.0 / rate

    def run(
        self,
        moves: Sequence[PlannedMove],
        sinks: Sequence[Sink],
        monitor: Callable[[float, list[Setpoint]], object | None] | None = None,
    ) -> RunResult:
        """Run ``moves[i]`` into ``sinks[i]``; ``monitor(t_s, setpoints)`` returning not-None stops it.

        The monitor is called after the setpoints of a tick are sent (it typically reads the
        measured positions and asks the collision guard, e.g. ``controller.braking.BrakingWatch``).
        On a stop the run returns at once with the last setpoints sent, from which
        :func:`plan_stops` brakes.
        """
        if len(moves) != len(sinks):
            raise TrajectoryError(f"TrajectoryRunner.run: {len(moves)} moves for {len(sinks)} sinks")
        if not moves:
            return RunResult(True, 0, 0.0, [])
        duration = max(m.duration_s for m in moves)
        t0 = self.clock.now()
        k = 0
        last: list[Setpoint] = []
        while True:
            t = min(k * self.dt_s, duration)
            last = [m.setpoint(t) for m in moves]
            for sink, sp in zip(sinks, last, strict=True):
                sink(sp)
            k += 1
            if monitor is not None:
                verdict = monitor(t, last)
                if verdict is not None:
                    log.info("run stopped at t=%.3f s of %.3f s: %s", t, duration, verdict)
                    return RunResult(False, k, t, last, verdict)
            if t >= duration:
                return RunResult(True, k, t, last)
            wait = t0 + k * self.dt_s - self.clock.now()
            self.clock.sleep(max(0.0, wait))
