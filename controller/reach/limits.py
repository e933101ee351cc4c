"""The left arm's joint limits for the reach: position, velocity, acceleration and jerk, in ARM order.

From a profile's ``[limits.*]`` tables, or the nominal robot's ranges and the simulated servos' speeds.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.reach.config import ARM, ReachError
from drivers.description import HUMANOID_JOINT_LIMITS_DEG, HUMANOID_MAX_ACCEL_DEG_S2, HUMANOID_MAX_SPEED_DEG_S


@dataclass(frozen=True)
class ArmLimits:
    """Position, velocity, acceleration and jerk limits of the arm joints (ARM order; deg units)."""

    min_deg: np.ndarray
    max_deg: np.ndarray
    velocity_deg_s: np.ndarray
    acceleration_deg_s2: np.ndarray
    jerk_deg_s3: np.ndarray

    @classmethod
    def from_profile(cls, limits: Mapping[str, Any]) -> ArmLimits:
        """From a profile's / workcell's ``[limits.*]`` tables (``JointLimits`` per joint)."""
        missing = [n for n in ARM if n not in limits]
        if missing:
            raise ReachError(f"profile limits: no [limits.{missing[0]}] table for the left arm")
        rows = np.array([[limits[n].min_deg, limits[n].max_deg, limits[n].max_speed_deg_s, limits[n].max_accel_deg_s2,
                          limits[n].max_jerk_deg_s3] for n in ARM], dtype=float)
        return cls(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4])

    @classmethod
    def nominal(cls, jerk_per_s: float = 10.0) -> ArmLimits:
        """The nominal arm: the real robot's ranges, the simulated servos' speeds and accelerations, and a jerk
        limit of ``jerk_per_s`` times the acceleration limit."""
        lo = np.array([HUMANOID_JOINT_LIMITS_DEG[n][0] for n in ARM])
        hi = np.array([HUMANOID_JOINT_LIMITS_DEG[n][1] for n in ARM])
        v = np.array([HUMANOID_MAX_SPEED_DEG_S[n] for n in ARM])
        a = np.array([HUMANOID_MAX_ACCEL_DEG_S2[n] for n in ARM])
        return cls(lo, hi, v, a, jerk_per_s * a)

