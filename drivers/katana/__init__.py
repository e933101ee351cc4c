"""The Katana placer arm: serial protocol codec, encoder/angle units and the pyserial driver."""

from drivers.katana.arm import KatanaArm
from drivers.katana.config_katana import KatanaConfig
from drivers.katana.placer import ArmIdentity, LinkStats, PlacerArm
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
