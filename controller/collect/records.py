"""What a collection records about itself: the columns and reasons, counts, report, progress, timing.

Everything here is plain data written to (or read back from) ``meta.json`` and ``samples.csv``,
plus the per-section timer the loop charges its time to.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.dataset.format import PLACER_TARGET_COLUMNS
from controller.placement import ReferencePoint
from drivers.base import Clock

COLLECTION_KIND = "rp-collection"
# Diagnostic columns of samples.csv (floats), after the core columns.
DIAGNOSTIC_COLUMNS: tuple[str, ...] = (
    "pose_attempt",  # attempt index at this RP (the resume key, with rp_id)
    "session",  # 0 for the first run, +1 per resume (t_s restarts with each session's clock)
    "t_right_s",  # right frame timestamp (t_s is the left one)
    "skew_s",  # right - left frame timestamp
    "encoder_age_s",  # largest time from the frame's exposure to the readings around it (0: between them)
    "humanoid_motion_deg",  # largest encoder change across the grab
    "placer_motion_deg",  # largest placer motor change across the grab
    "placer_moving",  # 1 if the placer reported a moving motor at the sample (never stored: 0)
    "placer_error_deg",  # largest |measured - planned| placer motor angle
    "target_vs_plan_m",  # distance between the stored target and the planned RP position
    "left_area_px",
    "right_area_px",
    # the stored target in the placer's own base frame (from its encoders, nominal kinematics; the
    # root-frame target is this through the registration in meta.json)
    *PLACER_TARGET_COLUMNS,
)
REJECTION_REASONS: tuple[str, ...] = (
    "no_view_pose",  # no pose found that sees the RP (nominal model)
    "guard_rejected",  # the planned move failed the collision check before starting
    "guard_stop",  # the guard stopped the move and the re-planned one could not finish
    "plan_error",  # ruckig refused the move
    "device_fault",  # a driver failed during the attempt (recovered afterwards)
    "settle_timeout",  # the robots did not settle at the target in time
    "humanoid_moving",  # motion not done, or the encoders changed across the grab
    "placer_moving",  # the placer reported motion or changed across the grab
    "placer_not_at_target",  # the placer is still but not where the RP needs it
    "encoder_stale",  # a joint reading too old to use
    "encoder_age",  # encoder readings too far in time from the frames
    "stereo_skew",  # left and right frames too far apart
    "camera_timeout",  # no stereo pair in time
    "not_found_left",
    "not_found_right",
    "truncated_left",
    "truncated_right",
)
TIME_KEYS = ("moving", "rendering", "bus", "detection", "planning", "io")


@dataclass
class CollectCounts:
    attempts: int = 0
    accepted: int = 0
    moves: int = 0  # trajectory runs started (moves of either robot, brakes and retreats excluded)
    placer_moves: int = 0
    plans_checked: int = 0
    plans_rejected: int = 0
    collisions_avoided: int = 0  # runs the guard stopped (brake + retreat + re-plan)
    retreats: int = 0
    device_faults: int = 0
    recoveries: int = 0
    rps_given_up: int = 0
    resumes: int = 0
    brake_check_errors: int = 0  # look-ahead brakes ruckig could not plan (the tick's distances were clear)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CollectCounts:
        return cls(**{k: int(v) for k, v in d.items() if k in cls.__dataclass_fields__})


@dataclass
class CollectReport:
    """What a collection did (also written, summarised, to ``meta.json``)."""

    folder: Path
    samples: int  # rows stored in the folder
    new_samples: int  # stored by this run
    samples_target: int
    reference_points: int  # RPs with at least one stored sample
    counts: CollectCounts
    rejections: dict[str, int]
    time_split_s: dict[str, float]  # wall time of this run per section
    wall_s: float  # this run
    clock_s: float  # collecting-clock time of this run
    complete: bool
    resumed: bool
    guard_rejected_share: float = 0.0
    clock_split_s: dict[str, float] = field(default_factory=dict)  # collecting-clock time per section

    @property
    def acceptance(self) -> float:
        return self.counts.accepted / self.counts.attempts if self.counts.attempts else 0.0


class SectionTimer:
    """Wall time (and collecting-clock time) per section; nested sections charge the innermost."""

    def __init__(self, initial: Mapping[str, float] | None = None, clock: Clock | None = None) -> None:
        self.total: dict[str, float] = dict.fromkeys(TIME_KEYS, 0.0)
        self.run: dict[str, float] = dict.fromkeys(TIME_KEYS, 0.0)
        self.clock_run: dict[str, float] = dict.fromkeys(TIME_KEYS, 0.0)
        for k, v in (initial or {}).items():
            self.total[k] = self.total.get(k, 0.0) + float(v)
        self.clock = clock
        self._stack: list[str] = []

    @contextmanager
    def __call__(self, key: str) -> Iterator[None]:
        t0 = time.perf_counter()
        c0 = self.clock.now() if self.clock is not None else 0.0
        outer = self._stack[-1] if self._stack else None
        self._stack.append(key)
        try:
            yield
        finally:
            self._stack.pop()
            dt = time.perf_counter() - t0
            dc = (self.clock.now() - c0) if self.clock is not None else 0.0
            self.total[key] += dt
            self.run[key] += dt
            self.clock_run[key] += dc
            if outer is not None:
                self.total[outer] -= dt
                self.run[outer] -= dt
                self.clock_run[outer] -= dc


@dataclass
class Progress:
    rp_index: int = 0
    attempt: int = 0
    accepted_at_rp: int = 0
    carry: int = 0  # samples still owed by RPs given up, taken over by the next ones

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Sample:
    """An accepted sample (what the row holds), passed to ``on_sample`` callbacks."""

    rp: ReferencePoint
    attempt: int
    row: dict
    target_root_m: np.ndarray
    placer_motors_deg: dict[str, float]
    joints_deg: dict[str, float]
