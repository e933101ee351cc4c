"""The Katana 450's motors as its controller knows them: encoder data, calibration order, speed units.

Written from the reference facts (robot-facts 3.2, KNI ``setInitialParameters`` and the ROS
``KNIConverter``), independently of the driver's unit conversion, so a mistake on one side shows.

Angles are the katana_description URDF joint angles in degrees::

    deg = angleOffset - (enc - encoderOffset) * 360 / (encodersPerCycle * rotDir) - 180 (motors 1, 3, 4, 5)
"""

from __future__ import annotations

from dataclasses import dataclass

KATANA_TICK_S = 0.01  # the firmware's time unit: speeds in encoders / 10 ms, accelerations / (10 ms)^2
MAX_SPEED_ENC_PER_10MS = 180
MAX_ACCEL_ENC_PER_10MS2 = 2


@dataclass(frozen=True, slots=True)
class KatanaMotor:
    """One motor's KNI parameters and encoder range (a row of the robot-facts 3.2 table)."""

    name: str
    encoder_offset: int
    encoders_per_cycle: int
    angle_offset_deg: float
    angle_range_deg: float
    rot_dir: int
    urdf_shift_deg: float  # the ROS converter subtracts pi for motors 1, 3, 4, 5
    enc_min: int
    enc_max: int
    enc_after_calibration: int

    @classmethod
    def like(cls, other: object) -> KatanaMotor:
        """The same motor from any record with these fields (e.g. a profile's calibration data)."""
        shift = getattr(other, "urdf_shift_deg", None)
        if shift is None:
            shift = other.shift_deg
        return cls(
            str(other.name), int(other.encoder_offset),
            int(other.encoders_per_cycle), float(other.angle_offset_deg),
            float(other.angle_range_deg), int(other.rot_dir), float(shift),
            int(other.enc_min), int(other.enc_max),
            int(other.enc_after_calibration),
        )

    @property
    def enc_per_deg(self) -> float:
        return self.encoders_per_cycle / 360.0

    def deg_of_enc(self, enc: float) -> float:
        turned_deg = (enc - self.encoder_offset) / (self.enc_per_deg * self.rot_dir)
        return self.angle_offset_deg - turned_deg - self.urdf_shift_deg

    def enc_of_deg(self, deg: float) -> float:
        turned_deg = self.angle_offset_deg - self.urdf_shift_deg - deg
        return self.encoder_offset + turned_deg * self.enc_per_deg * self.rot_dir

    @property
    def range_deg(self) -> tuple[float, float]:
        a, b = self.deg_of_enc(self.enc_min), self.deg_of_enc(self.enc_max)
        return (min(a, b), max(a, b))

    def deg_s_of(self, enc_per_10ms: float) -> float:
        return abs(enc_per_10ms) / (KATANA_TICK_S * self.enc_per_deg)

    def deg_s2_of(self, enc_per_10ms2: float) -> float:
        return abs(enc_per_10ms2) / (KATANA_TICK_S**2 * self.enc_per_deg)

    def enc_per_10ms_of(self, deg_s: float) -> float:
        """Encoder rate of a joint velocity (signed: the encoder runs against the angle when rotDir = +1)."""
        return -deg_s * self.enc_per_deg * self.rot_dir * KATANA_TICK_S


# robot-facts 3.2, 6M90A_F (K450): offset, enc/cycle, angleOffset, angleRange, rotDir, URDF shift, range, after-cal
K450_MOTORS: tuple[KatanaMotor, ...] = (
    KatanaMotor("katana_m1", 31000, 51200, 6.65, 339.0, +1, 180.0, -17213, 31000, 30000),
    KatanaMotor("katana_m2", -31000, 94976, 124.25, -132.0, +1, 0.0, -31000, 3824, -30000),
    KatanaMotor("katana_m3", -31000, 47488, 52.7, 245.0, -1, 180.0, -31000, 1318, -30000),
    KatanaMotor("katana_m4", 31000, 51200, 63.5, 224.0, +1, 180.0, -857, 31000, 30000),
    KatanaMotor("katana_m5", 31000, 51200, 8.5, 336.0, +1, 180.0, -16786, 31000, 30000),
    KatanaMotor("katana_gripper", 31000, 51200, -119.5, 329.0, +1, 0.0, -15791, 31000, 30000),
)
K450_MOTOR_NAMES: tuple[str, ...] = tuple(m.name for m in K450_MOTORS)
# KNI calibrates motor 2, 3, 4, 5, 6, then 1 (0-based indices)
K450_CALIBRATION_ORDER: tuple[int, ...] = (1, 2, 3, 4, 5, 0)
