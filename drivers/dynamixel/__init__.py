"""Dynamixel servo chains (Protocol 2.0) through dynamixel-sdk: packet codec, XM430 control table, driver."""

from typing import Any

from drivers.dynamixel.config_dynamixel import DxlJointSpec, DynamixelConfig


def __getattr__(name: str) -> Any:
    # the driver imports dynamixel-sdk: only when it is asked for
    if name == "DynamixelJoints":
        from drivers.dynamixel.joints import DynamixelJoints

        return DynamixelJoints
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["DxlJointSpec", "DynamixelConfig", "DynamixelJoints"]
