"""How a reach ends: its outcomes, its phases, and the result with its per-tick trace and timings.

``ReachOutcome`` (reached, timeout, guard stop, ...), ``Phase`` (look, side, via, approach, close,
pre-grasp hold) and ``ReachResult``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class ReachOutcome(enum.StrEnum):
    REACHED = "reached"
    TIMEOUT = "timeout"
    GUARD_STOP = "guard_stop"
    UNREACHABLE = "unreachable"
    NOT_SEEN = "not_seen"
    EXTRAPOLATION = "extrapolation"
    LOST = "lost"
    UNCERTAIN = "uncertain"  # the target stayed more uncertain than the grasp tolerates after every look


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
    looks: list[dict] = field(default_factory=list)  # each look's estimate, sigma and radius (Look.brief)
    # the looks' last fusion ("committed": whether the reach committed to it; None: no sigma, or looking off)
    fused: dict | None = None

    @property
    def reached(self) -> bool:
        return self.outcome is ReachOutcome.REACHED
