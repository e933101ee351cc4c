"""Encoder <-> motor angle: the URDF convention reproduces the URDF limits of the facts exactly."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.katana import units

# robot-facts 3.2, URDF limits [rad] derived from the 450 encoder ranges
URDF_LIMITS_RAD = {
    "katana_m1": (-3.0255, 2.8911),
    "katana_m2": (-0.1352, 2.1686),
    "katana_m3": (-2.2218, 2.0542),
    "katana_m4": (-2.0333, 1.8761),
    "katana_m5": (-2.9932, 2.8710),
}


@pytest.mark.parametrize("name", list(URDF_LIMITS_RAD))
def test_encoder_range_maps_to_urdf_limits(name: str) -> None:
    lo, hi = units.KATANA_450_MOTORS[units.motor_index(name)].limits_deg
    assert math.radians(lo) == pytest.approx(URDF_LIMITS_RAD[name][0], abs=6e-5)
    assert math.radians(hi) == pytest.approx(URDF_LIMITS_RAD[name][1], abs=6e-5)


def test_known_points() -> None:
    assert units.enc_to_deg(0, 31000) == pytest.approx(-173.35)
    assert units.enc_to_deg(1, -31000) == pytest.approx(124.25)
    assert units.enc_to_deg(2, -31000) == pytest.approx(-127.3)
    # rotDir -1 on motor 3: more encoder counts = larger angle
    assert units.enc_to_deg(2, 0) > units.enc_to_deg(2, -1000)
    assert units.deg_to_enc(0, -173.35) == 31000


def test_kni_convention_is_the_urdf_angle_plus_the_shift() -> None:
    for i, m in enumerate(units.KATANA_450_MOTORS):
        urdf = m.enc_to_deg(12345)
        kni = m.angle_offset_deg - (12345 - m.encoder_offset) * 360.0 / (m.encoders_per_cycle * m.rot_dir)
        assert units.urdf_deg_to_kni_deg(i, urdf) == pytest.approx(kni)
        assert units.kni_deg_to_urdf_deg(i, kni) == pytest.approx(urdf)


def test_speed_and_acceleration_units() -> None:
    m1, m2, m3 = units.KATANA_450_MOTORS[:3]
    assert m1.speed_deg_s(180) == pytest.approx(126.56, abs=0.01)
    assert m2.speed_deg_s(180) == pytest.approx(68.22, abs=0.01)
    assert m3.speed_deg_s(180) == pytest.approx(136.46, abs=0.01)
    assert m1.accel_deg_s2(2) == pytest.approx(140.6, abs=0.1)
    assert m1.speed_enc_per_10ms(m1.speed_deg_s(77)) == pytest.approx(77)


def test_calibration_stop_is_an_end_of_the_range() -> None:
    for m in units.KATANA_450_MOTORS:
        assert m.encoder_offset in (m.enc_min, m.enc_max)
        assert abs(m.enc_stop_far - (m.enc_max if m.encoder_offset == m.enc_min else m.enc_min)) <= 1
        assert m.enc_min < m.enc_after_calibration < m.enc_max


@given(st.integers(0, 5), st.integers(-32768, 32767))
def test_round_trip(index: int, enc: int) -> None:
    assert units.deg_to_enc(index, units.enc_to_deg(index, enc)) == enc


def test_unknown_motor_name() -> None:
    with pytest.raises(KeyError, match="katana_m9"):
        units.motor_index("katana_m9")
