"""A watched run that brakes to rest when its watch stops it: the one stop sequence of every guarded move.

The collection's pair moves, the reach's arm moves and the placer's legs all stream through a runner with a
monitor; when the monitor stops them, each move is braked from its last set point within its limits.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from controller import trajectory as traj


def run_braked(runner: traj.TrajectoryRunner, planned: Sequence[traj.PlannedMove],
               sinks: Sequence[Callable[[traj.Setpoint], None]], limits: Sequence[traj.MotionLimits],
               monitor: Callable[[float, Sequence[traj.Setpoint]], Any] | None) -> traj.RunResult:
    """Stream ``planned`` through ``sinks`` with ``monitor`` watching; when it stops them, brake every move
    from its last set point within ``limits`` through the same sinks (the robot comes to rest where it is,
    not where it was going). The run's result says whether it completed and what stopped it."""
    res = runner.run(list(planned), list(sinks), monitor=monitor)
    if not res.completed:
        runner.run(traj.plan_stops(res.last_setpoints, list(limits)), list(sinks))
    return res
