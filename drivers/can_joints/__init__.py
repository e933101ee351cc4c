"""The humanoid's joints on CAN: the iCub-style protocol codec, unit conversion and the ``JointBus`` driver."""

from typing import Any

from drivers.can_joints.bus import (
    CanJointsConfig,
    ConfigError,
    JointBus,
    JointSpec,
    StaleReadingError,
)
from drivers.can_joints.codec import Command, ControlMode, PeriodicType
from drivers.can_joints.units import DEFAULT_TICKS_PER_DEG, JointScale

# the iCub placement lives in drivers.profiles.icub_can now; these names are re-exported from there
_MOVED = ("HUMANOID_ADDRESS_MAP", "head_torso_config", "humanoid_can_config")


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        from drivers.profiles import icub_can

        return getattr(icub_can, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
