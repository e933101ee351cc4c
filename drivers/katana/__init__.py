"""The Katana placer arm: serial protocol codec, encoder/angle units and the pyserial driver."""

from drivers.katana.arm import ArmIdentity, KatanaArm, KatanaConfig, LinkStats, PlacerArm
from drivers.katana.units import ARM_MOTOR_NAMES, KATANA_450_MOTORS, MOTOR_NAMES, MotorCalibration

__all__ = [
    "ARM_MOTOR_NAMES",
    "KATANA_450_MOTORS",
    "MOTOR_NAMES",
    "ArmIdentity",
    "KatanaArm",
    "KatanaConfig",
    "LinkStats",
    "MotorCalibration",
    "PlacerArm",
]
