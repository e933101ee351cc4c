"""Dynamixel servo chains (Protocol 2.0) through dynamixel-sdk: packet codec, XM430 control table, driver."""

from drivers.dynamixel.joints import DxlJointSpec, DynamixelConfig, DynamixelJoints

__all__ = ["DxlJointSpec", "DynamixelConfig", "DynamixelJoints"]
