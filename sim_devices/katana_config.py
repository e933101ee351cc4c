"""What an emulated Katana controller is built from: its EEPROM-like configuration, its seeded faults,
and the plant joints (speed, acceleration and range of each motor, from the facts)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from sim_devices import katana_wire as kw
from sim_devices.fault_table import FaultTable
from sim_devices.katana_motors import (
    K450_MOTOR_NAMES,
    K450_MOTORS,
    MAX_ACCEL_ENC_PER_10MS2,
    MAX_SPEED_ENC_PER_10MS,
    KatanaMotor,
)
from sim_devices.plant import ServoBank


@dataclass(frozen=True)
class SerialFaults(FaultTable):
    """Seeded faults of the serial link and the arm."""

    RATES: ClassVar[tuple[str, ...]] = ("corrupt_byte_rate", "drop_reply_rate", "late_reply_rate")
    TABLE: ClassVar[str] = "faults.katana"

    seed: int = 0
    corrupt_byte_rate: float = 0.0  # probability that a byte (either direction) gets a bit flipped
    drop_reply_rate: float = 0.0  # probability that a reply is not sent at all
    late_reply_rate: float = 0.0  # probability that a reply is sent late (after late_reply_s of wall time)
    late_reply_s: float = 0.35
    crash_at_s: tuple[float, ...] = ()  # clock times at which the arm crashes
    crash_motor: int | None = None  # 1..6 for a single crashed motor, None = all motors

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.crash_motor is not None and not 1 <= self.crash_motor <= kw.N_MOTORS:
            raise ValueError(f"SerialFaults.crash_motor must be 1..6 or None, got {self.crash_motor}")


@dataclass(frozen=True)
class KatanaFirmwareConfig:
    address: int = kw.JUMPER_ADDRESS
    baudrate: int = 57600
    pace: bool = True  # pace bytes at the baud rate on the wall clock
    firmware_version: int = 3
    revision: int = 29
    identification: str = "Katana 6M90A_F (K-450) controller"
    motors: tuple[KatanaMotor, ...] = K450_MOTORS
    # plant joint of each motor; None (or a name the plant lacks) = the motor is modelled internally
    motor_joints: tuple[str | None, ...] = K450_MOTOR_NAMES
    calibrated: bool = False  # start already calibrated (encoders absolute, motors holding)
    crash_limits_enabled: bool = True
    inter_byte_timeout_s: float = 0.01  # a partial request followed by this much silence is dropped

    def __post_init__(self) -> None:
        # the EEPROM data may come from any record with the fields (a profile); the emulator computes with its own
        object.__setattr__(self, "motors", tuple(m if isinstance(m, KatanaMotor) else KatanaMotor.like(m)
                                                 for m in self.motors))
        if len(self.motors) != kw.N_MOTORS or len(self.motor_joints) != kw.N_MOTORS:
            raise ValueError("KatanaFirmwareConfig needs 6 motors and 6 motor_joints entries")
        if self.baudrate <= 0:
            raise ValueError(f"KatanaFirmwareConfig.baudrate must be positive, got {self.baudrate}")


def katana_joint_dynamics(
    motors: tuple[KatanaMotor, ...] = K450_MOTORS,
) -> dict[str, dict[str, float]]:
    """Per-motor plant limits from the facts: max speed, acceleration (deg/s, deg/s^2) and range (deg)."""
    out = {}
    for m in motors:
        lo, hi = m.range_deg
        out[m.name] = {
            "max_speed_deg_s": m.deg_s_of(MAX_SPEED_ENC_PER_10MS),
            "max_accel_deg_s2": m.deg_s2_of(MAX_ACCEL_ENC_PER_10MS2),
            "lower_deg": lo,
            "upper_deg": hi,
        }
    return out


def katana_servo_bank(
    initial_deg: dict[str, float] | None = None, motors: tuple[KatanaMotor, ...] = K450_MOTORS
) -> ServoBank:
    """A ``ServoBank`` with the six Katana motors; they start at the post-calibration (parking) pose."""
    bank = ServoBank()
    for m, (name, d) in zip(motors, katana_joint_dynamics(motors).items(), strict=True):
        start = m.deg_of_enc(m.enc_after_calibration)
        if initial_deg and name in initial_deg:
            start = initial_deg[name]
        bank.add_joint(name, start, d["max_speed_deg_s"], d["max_accel_deg_s2"], d["lower_deg"], d["upper_deg"])
    return bank
