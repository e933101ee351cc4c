"""Katana encoder <-> motor angle conversion, and the per-motor calibration data of the 450 (6M90A_F).

More in ``docs/modules.md`` (section ``drivers.katana.units``).
"""

from __future__ import annotations

from dataclasses import dataclass

MOTOR_NAMES: tuple[str, ...] = ("katana_m1", "katana_m2", "katana_m3", "katana_m4", "katana_m5", "katana_gripper")
ARM_MOTOR_NAMES: tuple[str, ...] = MOTOR_NAMES[:5]

# firmware time unit: speeds are encoder counts per 10 ms, accelerations per (10 ms)^2
FIRMWARE_TICK_S = 0.01
MAX_SPEED_ENC_PER_10MS = 180
DEFAULT_ACCEL_ENC_PER_10MS2 = 2


@dataclass(frozen=True, slots=True)
class MotorCalibration:
    """KNI ``setInitialParameters`` data for one motor plus its encoder range."""

    name: str
    encoder_offset: int  # encoder value at the calibration stop
    encoders_per_cycle: int
    angle_offset_deg: float
    angle_range_deg: float
    rot_dir: int  # +1 DIR_POSITIVE, -1 otherwise
    shift_deg: float  # subtracted to reach the URDF convention
    enc_min: int
    enc_max: int
    search_direction: int  # stopper search direction during calibration (+1 / -1)
    enc_after_calibration: int

    @property
    def ticks_per_deg(self) -> float:
        return self.encoders_per_cycle / 360.0

    @property
    def enc_stop_far(self) -> int:
        """The encoder value at the other end of the range (KNI: offset - rotDir*epc*range/360)."""
        return round(self.encoder_offset - self.rot_dir * self.encoders_per_cycle * self.angle_range_deg / 360.0)

    def enc_to_deg(self, enc: float) -> float:
        return (
            self.angle_offset_deg
            - (enc - self.encoder_offset) * 360.0 / (self.encoders_per_cycle * self.rot_dir)
            - self.shift_deg
        )

    def deg_to_enc_float(self, deg: float) -> float:
        return self.encoder_offset + (self.angle_offset_deg - self.shift_deg - deg) * (
            self.encoders_per_cycle * self.rot_dir
        ) / 360.0

    def deg_to_enc(self, deg: float) -> int:
        return round(self.deg_to_enc_float(deg))

    @property
    def limits_deg(self) -> tuple[float, float]:
        a, b = self.enc_to_deg(self.enc_min), self.enc_to_deg(self.enc_max)
        return (min(a, b), max(a, b))

    def speed_deg_s(self, enc_per_10ms: float) -> float:
        return abs(enc_per_10ms) / FIRMWARE_TICK_S / self.ticks_per_deg

    def speed_enc_per_10ms(self, deg_s: float) -> float:
        return abs(deg_s) * self.ticks_per_deg * FIRMWARE_TICK_S

    def accel_deg_s2(self, enc_per_10ms2: float) -> float:
        return abs(enc_per_10ms2) / FIRMWARE_TICK_S**2 / self.ticks_per_deg


# robot-facts 3.2, 6M90A_F (Katana 450): encoder ranges, KNI parameters, calibration order/directions
KATANA_450_MOTORS: tuple[MotorCalibration, ...] = (
    MotorCalibration("katana_m1", 31000, 51200, 6.65, 339.0, +1, 180.0, -17213, 31000, +1, 30000),
    MotorCalibration("katana_m2", -31000, 94976, 124.25, -132.0, +1, 0.0, -31000, 3824, -1, -30000),
    MotorCalibration("katana_m3", -31000, 47488, 52.7, 245.0, -1, 180.0, -31000, 1318, -1, -30000),
    MotorCalibration("katana_m4", 31000, 51200, 63.5, 224.0, +1, 180.0, -857, 31000, +1, 30000),
    MotorCalibration("katana_m5", 31000, 51200, 8.5, 336.0, +1, 180.0, -16786, 31000, +1, 30000),
    MotorCalibration("katana_gripper", 31000, 51200, -119.5, 329.0, +1, 0.0, -15791, 31000, +1, 30000),
)
# KNI calibration sequence: motor 2, 3, 4, 5, 6, then 1 (indices into KATANA_450_MOTORS)
CALIBRATION_ORDER: tuple[int, ...] = (1, 2, 3, 4, 5, 0)


def motor_index(name: str) -> int:
    try:
        return MOTOR_NAMES.index(name)
    except ValueError:
        raise KeyError(f"no Katana motor named '{name}' (expected one of {', '.join(MOTOR_NAMES)})") from None


def enc_to_deg(index: int, enc: float, motors: tuple[MotorCalibration, ...] = KATANA_450_MOTORS) -> float:
    return motors[index].enc_to_deg(enc)


def deg_to_enc(index: int, deg: float, motors: tuple[MotorCalibration, ...] = KATANA_450_MOTORS) -> int:
    return motors[index].deg_to_enc(deg)


def urdf_deg_to_kni_deg(index: int, deg: float, motors: tuple[MotorCalibration, ...] = KATANA_450_MOTORS) -> float:
    """URDF joint angle -> KNI "K4D" motor angle (the KNI kinematics convention)."""
    return deg + motors[index].shift_deg


def kni_deg_to_urdf_deg(index: int, deg: float, motors: tuple[MotorCalibration, ...] = KATANA_450_MOTORS) -> float:
    return deg - motors[index].shift_deg


def motor_limits_deg(motors: tuple[MotorCalibration, ...] = KATANA_450_MOTORS) -> dict[str, tuple[float, float]]:
    """Hardware limits of every motor in degrees (from the encoder ranges)."""
    return {m.name: m.limits_deg for m in motors}
