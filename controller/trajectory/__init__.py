"""Jerk-limited joint trajectories (ruckig): limits, planning, synchronised moves, braking, and stepping.

More in ``docs/modules.md`` (section ``controller.trajectory``).
"""

from controller.trajectory.limits import MotionLimits, TrajectoryError
from controller.trajectory.moves import (
    MoveRequest,
    PlannedMove,
    Setpoint,
    TrajectorySamples,
    plan,
    plan_move,
    plan_stop,
    plan_stops,
    plan_synchronised,
)
from controller.trajectory.runner import RunResult, Sink, TrajectoryRunner

__all__ = [
    "MotionLimits",
    "MoveRequest",
    "PlannedMove",
    "RunResult",
    "Setpoint",
    "Sink",
    "TrajectoryError",
    "TrajectoryRunner",
    "TrajectorySamples",
    "plan",
    "plan_move",
    "plan_stop",
    "plan_stops",
    "plan_synchronised",
]
