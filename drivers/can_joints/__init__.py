"""The humanoid's joints on CAN: the iCub-style protocol codec, unit conversion and the ``JointBus`` driver."""

from drivers.can_joints.bus import (
    CanJointsConfig,
    ConfigError,
    JointBus,
    JointSpec,
    StaleReadingError,
)
from drivers.can_joints.codec import Command, ControlMode, PeriodicType
from drivers.can_joints.units import DEFAULT_TICKS_PER_DEG, JointScale

__all__ = [
    "CanJointsConfig",
    "Command",
    "ConfigError",
    "ControlMode",
    "DEFAULT_TICKS_PER_DEG",
    "JointBus",
    "JointScale",
    "JointSpec",
    "PeriodicType",
    "StaleReadingError",
]
