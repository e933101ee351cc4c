"""The thresholds of a guarded motion (tolerances, timeouts, poll periods) and what it counts.

Every number a guarded move waits on or compares against is a named field here, with its unit;
the callers (the collection, the reach demo's placer) pass their own values.
"""

from __future__ import annotations

from dataclasses import dataclass, make_dataclass
from typing import Protocol


@dataclass(frozen=True)
class MotionSettings:
    """How a guarded move is checked, streamed, watched and judged settled."""

    brake_check_every: int = 4  # control ticks between look-ahead brake checks of the watch
    placer_every: int = 4  # the placer (a serial link) gets a set point every this many control ticks
    plan_check_step_s: float = 0.02  # time step of the guard's check along a planned move
    still_tolerance_deg: float = 0.02  # largest encoder change between two reads of a still robot
    settle_tolerance_deg: float = 0.1  # largest |measured - target| of a settled humanoid joint
    settle_timeout_s: float = 6.0
    placer_timeout_s: float = 30.0
    settle_poll_s: float = 0.01  # wait between two humanoid reads while it settles
    placer_poll_s: float = 0.04  # wait between two placer "still moving?" queries
    stale_retries: int = 10  # waits for a fresh joint reading before a stale one counts as a fault
    stale_wait_s: float = 0.005
    speed_headroom: float = 1.1  # streamed set-point speeds: this times the speed the plan needs
    min_stream_speed_deg_s: float = 1.0  # the slowest speed a streamed set point is sent at
    placer_speed_step: float = 0.25  # placer speeds rounded up to this share of its maximum (fewer changes)
    recover_timeout_s: float = 20.0  # how long a faulted device is given to come back
    recover_poll_s: float = 0.1  # wait between two recovery tries
    fresh_poll_s: float = 0.01  # wait for fresh joint readings after a recovery


class MotionCounts(Protocol):
    """What a guarded motion counts (the collection's counters carry these fields)."""

    moves: int  # runs started (brakes and retreats excluded)
    placer_moves: int
    plans_checked: int
    plans_rejected: int
    collisions_avoided: int  # runs the guard stopped (brake + retreat + re-plan)
    retreats: int
    recoveries: int
    brake_check_errors: int  # look-ahead brakes ruckig could not plan (the tick's distances were clear)


#: The fields of :class:`MotionCounts`.
MOTION_COUNTERS: tuple[str, ...] = ("moves", "placer_moves", "plans_checked", "plans_rejected", "collisions_avoided",
                                    "retreats", "recoveries", "brake_check_errors")

#: The counters of a guarded motion used on its own (a :class:`MotionCounts`, every field 0).
MotionTally = make_dataclass("MotionTally", [(name, int, 0) for name in MOTION_COUNTERS])
