"""The humanoid's joints on CAN: the iCub-style protocol codec, unit conversion and the ``JointBus`` driver."""

from drivers.can_joints.bus import (
    HUMANOID_ADDRESS_MAP,
    CanJointsConfig,
    ConfigError,
    JointBus,
    JointSpec,
    StaleReadingError,
    head_torso_config,
    humanoid_can_config,
)
from drivers.can_joints.codec import Command, ControlMode, PeriodicType
from drivers.can_joints.units import DEFAULT_TICKS_PER_DEG, JointScale

__all__ = [
    "CanJointsConfig",
    "Command",
    "ConfigError",
    "ControlMode",
    "DEFAULT_TICKS_PER_DEG",
    "HUMANOID_ADDRESS_MAP",
    "JointBus",
    "JointScale",
    "JointSpec",
    "PeriodicType",
    "StaleReadingError",
    "head_torso_config",
    "humanoid_can_config",
]
