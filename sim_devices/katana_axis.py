"""One emulated Katana motor as its controller drives it: counter, position commands, braking and the
'G' spline segments it interpolates every 10 ms, moving a joint of the plant."""

from __future__ import annotations

from dataclasses import dataclass, field

from sim_devices.katana_motors import (
    KATANA_TICK_S,
    MAX_ACCEL_ENC_PER_10MS2,
    MAX_SPEED_ENC_PER_10MS,
    KatanaMotor,
)
from sim_devices.plant import JointPlant


def wrap_i16(v: int) -> int:
    return (v + 32768) % 65536 - 32768


SPLINE_BUFFER_SEGMENTS = 16  # move-buffer depth per motor (the facts do not give it; KNI sends at most 0.4 s ahead)
SPLINE_UNITS = (1.0, 64.0, 1024.0, 32768.0)  # p1..p4 scaling used by KNI / katana_driver (vendor source)


@dataclass(frozen=True)
class SplineSegment:
    """One 'G' spline segment: counter target, duration [10 ms], p1..p4 of
    ``pos(tau) = p1 + p2/64 tau + p3/1024 tau^2 + p4/32768 tau^3`` with tau in 10 ms units."""

    target: int
    duration: int
    coeffs: tuple[int, ...]

    def position(self, tau: float) -> float:
        return sum(c / u * tau**k for k, (c, u) in enumerate(zip(self.coeffs, SPLINE_UNITS, strict=True)))


@dataclass
class MotorAxis:
    cal: KatanaMotor
    plant: JointPlant
    joint: str
    offset_enc: float = 0.0  # true encoder (calibrated frame) minus the counter value
    calibrated: bool = False
    on: bool = False
    crashed: bool = False
    target_enc: float = 0.0  # calibrated frame
    speed_pos: int = MAX_SPEED_ENC_PER_10MS
    speed_neg: int = MAX_SPEED_ENC_PER_10MS
    accel: int = MAX_ACCEL_ENC_PER_10MS2
    params: dict[int, tuple[int, int, int]] = field(default_factory=dict)
    loaded: list[SplineSegment] = field(default_factory=list)  # 'G' segments not yet started
    running: list[SplineSegment] = field(default_factory=list)  # started segments, the first one in progress
    spline_t0: float = 0.0
    spline_exact: bool = False
    spline_done: bool = False  # the last spline move finished without the exact flag (status 88)

    def true_enc(self) -> float:
        return self.cal.enc_of_deg(self.plant.joint_position_deg(self.joint))

    def counter(self) -> int:
        return wrap_i16(round(self.true_enc() - self.offset_enc))

    def velocity_enc_per_10ms(self) -> int:
        v = self.cal.enc_per_10ms_of(self.plant.joint_velocity_deg_s(self.joint))
        return max(-32768, min(32767, round(v)))

    def moving(self) -> bool:
        return self.plant.joint_moving(self.joint)

    def command(self, target_true_enc: float) -> None:
        self.target_enc = target_true_enc
        speed = self.speed_pos if target_true_enc >= self.true_enc() else self.speed_neg
        self.plant.set_joint_target_deg(self.joint, self.cal.deg_of_enc(target_true_enc), self.cal.deg_s_of(speed))

    def brake(self) -> None:
        self.plant.stop_joint(self.joint)

    def end_spline(self) -> None:
        self.running.clear()
        self.spline_done = False

    def follow_spline(self, t: float) -> None:
        """Drive the plant along the running segments (the firmware's 10 ms interpolation)."""
        tau = (t - self.spline_t0) / KATANA_TICK_S
        while self.running and tau >= self.running[0].duration:
            seg = self.running.pop(0)
            tau -= seg.duration
            self.spline_t0 += seg.duration * KATANA_TICK_S
            if not self.running:
                self.target_enc = seg.target + self.offset_enc
                speed = max(self.speed_pos, self.speed_neg)
                self.plant.set_joint_target_deg(self.joint, self.cal.deg_of_enc(self.target_enc),
                                                self.cal.deg_s_of(speed))
                self.spline_done = not self.spline_exact
                return
        if self.running:
            seg = self.running[0]
            enc = seg.position(max(0.0, tau)) + self.offset_enc
            self.target_enc = enc
            self.plant.set_joint_target_deg(self.joint, self.cal.deg_of_enc(enc),
                                            self.cal.deg_s_of(MAX_SPEED_ENC_PER_10MS))
