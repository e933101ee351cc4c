"""The production Dynamixel driver against emulated XM430 servos over a pty: setup, faults, config."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dxl_rig import HEAD_LIMITS, make_rig  # noqa: E402

from drivers.base import DeviceError, DeviceFault, DeviceState, DeviceTimeout, LimitError  # noqa: E402
from drivers.can_joints import ControlMode, StaleReadingError  # noqa: E402
from drivers.dynamixel import DynamixelConfig  # noqa: E402
from drivers.dynamixel import control_table as ct  # noqa: E402
from sim_devices.dxl_servos import DxlFaults  # noqa: E402

PULSE = ct.DEG_PER_PULSE


def test_connect_configures_the_servos_from_the_profile() -> None:
    with make_rig() as rig:
        for name, s in rig.config.joints.items():
            assert rig.chain.read_table(s.id, ct.ADDR_RETURN_DELAY_TIME, 1) == 0
            lo, hi = sorted((s.deg_to_pulse(s.min_deg), s.deg_to_pulse(s.max_deg)))
            assert rig.chain.read_table(s.id, ct.ADDR_MIN_POSITION_LIMIT, 4) == lo, name
            assert rig.chain.read_table(s.id, ct.ADDR_MAX_POSITION_LIMIT, 4) == hi, name
            assert rig.chain.read_table(s.id, ct.ADDR_TORQUE_ENABLE, 1) == 0  # not active yet
        # mounting: neck_roll is reversed, neck_yaw's zero is a quarter turn off; readings are joint angles
        for name, r in rig.bus.positions().items():
            assert r.value == pytest.approx(rig.bank.joint_position_deg(name), abs=PULSE / 2), name
        assert rig.chain.read_table(2, ct.ADDR_PRESENT_POSITION, 4) < 2048  # reversed servo, +5 deg
        assert rig.bus.control_mode("neck_pitch") is ControlMode.IDLE
        rig.bus.activate()
        assert rig.bus.control_mode("neck_pitch") is ControlMode.POSITION
        assert all(rig.chain.read_table(i, ct.ADDR_TORQUE_ENABLE, 1) == 1 for i in range(1, 7))


def test_moves_use_the_profile_velocity_and_limits_are_refused_before_sending() -> None:
    with make_rig() as rig:
        bus = rig.bus
        bus.activate()
        writes = bus.stats["sync_writes"]
        with pytest.raises(LimitError, match="eyes_vergence"):
            bus.move_to({"neck_yaw": 10.0, "eyes_vergence": -5.0})
        with pytest.raises(LimitError, match="exceeds"):
            bus.move_to({"neck_yaw": 10.0}, 120.0)
        assert bus.stats["sync_writes"] == writes
        bus.move_to({"neck_yaw": 40.0}, 35.0)
        t0 = rig.clock.now()
        assert bus.wait_until_done(timeout_s=5.0)
        assert rig.clock.now() - t0 == pytest.approx(35.0 / 35.0, abs=0.15)  # 35 deg at ~35 deg/s
        assert bus.position("neck_yaw").value == pytest.approx(40.0, abs=PULSE)


def test_clamp_policy_and_motion_inhibit() -> None:
    with make_rig(limit_policy="clamp") as rig:
        bus = rig.bus
        bus.activate()
        bus.move_to({"neck_pitch": 50.0})
        assert bus.wait_until_done(timeout_s=3.0)
        assert bus.position("neck_pitch").value == pytest.approx(22.0, abs=PULSE)
        assert bus.stats["clamped"] == 1
        bus.inhibit_motion("guard tripped")
        with pytest.raises(LimitError, match="guard tripped"):
            bus.move_to({"neck_pitch": 0.0})
        bus.release_motion()
        bus.move_to({"neck_pitch": 0.0})


def test_direct_mode_streams_set_points_within_the_speed_limit() -> None:
    with make_rig() as rig:
        bus = rig.bus
        bus.activate()
        bus.set_control_mode(ControlMode.DIRECT, ["eyes_version"])
        with pytest.raises(DeviceError, match="DIRECT"):
            bus.move_direct({"neck_pitch": 1.0})
        target = 5.0
        for _ in range(20):
            target += 1.0  # 100 deg/s at 10 ms steps, limit 150
            bus.move_direct({"eyes_version": target})
            rig.clock.sleep(0.01)
        with pytest.raises(LimitError, match="step"):
            bus.move_direct({"eyes_version": target + 5.0})  # 500 deg/s
        rig.clock.sleep(0.1)
        assert rig.bank.joint_position_deg("eyes_version") == pytest.approx(target, abs=PULSE)


def test_corrupted_and_lost_status_packets_never_give_wrong_readings() -> None:
    with make_rig(faults=DxlFaults(seed=4, corrupt_byte_rate=0.003, drop_status_rate=0.02)) as rig:
        bus = rig.bus
        bus.activate()
        bus.move_to({n: 0.5 * (lo + hi) for n, (lo, hi, _) in HEAD_LIMITS.items()}, 30.0)
        fresh = 0
        for _ in range(60):
            rig.clock.sleep(0.01)
            bus.poll()
            for name in bus.joint_names:
                r = bus.latest(name)
                if r.timestamp == rig.clock.now():
                    fresh += 1
                    assert r.value == pytest.approx(rig.bank.joint_position_deg(name), abs=PULSE / 2 + 1e-9)
        assert fresh > 0.9 * 60 * 6
        assert rig.chain.counters["corrupted_bytes"] > 0 and rig.chain.counters["dropped_status"] > 0
        assert bus.stats["retries"] > 0


def test_a_silent_servo_goes_stale_alone_and_comes_back() -> None:
    with make_rig() as rig:
        bus = rig.bus
        bus.activate()
        rig.chain.set_silent(4)
        rig.clock.sleep(0.2)
        assert bus.is_stale("eyes_tilt")
        with pytest.raises(StaleReadingError):
            bus.position("eyes_tilt")
        assert not bus.is_stale("neck_pitch")
        with pytest.raises(StaleReadingError):
            bus.move_to({"eyes_tilt": 3.0})
        rig.chain.set_silent(4, False)
        rig.clock.sleep(0.01)
        assert not bus.is_stale("eyes_tilt")
        bus.move_to({"eyes_tilt": 3.0})


def test_hardware_error_faults_the_bus_and_recover_reboots_the_servo() -> None:
    with make_rig() as rig:
        bus = rig.bus
        bus.activate()
        rig.chain.inject_hardware_error(3)
        rig.clock.sleep(0.01)
        bus.poll()
        assert bus.state is DeviceState.FAULT
        assert "neck_yaw" in bus.hardware_errors()
        with pytest.raises(DeviceFault):
            bus.move_to({"neck_pitch": 1.0})
        bus.recover()
        assert bus.state is DeviceState.CONNECTED and not bus.hardware_errors()
        assert rig.chain.read_table(3, ct.ADDR_HARDWARE_ERROR_STATUS, 1) == 0
        bus.activate()
        bus.move_to({"neck_yaw": 10.0})
        assert bus.wait_until_done(timeout_s=2.0)


def test_a_chain_that_does_not_answer() -> None:
    with make_rig(connect=False, retries=0) as rig:
        rig.chain.set_silent(5)
        with pytest.raises(DeviceTimeout, match="eyes_version"):
            rig.bus.connect()
        assert not rig.bus.is_connected
        rig.chain.set_silent(5, False)
        wrong_model = make_rig(connect=False, model_number=1060)
        with pytest.raises(DeviceError, match="model 1020, expected 1060"):
            wrong_model.bus.connect()
        wrong_model.close()


def test_config_from_a_profile_table_names_the_field() -> None:
    table = {
        "type": "dynamixel", "port": "/dev/ttyUSB1", "baudrate": 1000000, "stale_after_s": 0.1,
        "joints": {
            "neck_pitch": {"id": 1, "zero_pulse": 2048, "direction": 1, "min_deg": -30.0, "max_deg": 22.0,
                           "max_speed_deg_s": 100.0},
            "neck_roll": {"id": 2, "min_deg": -20, "max_deg": 20, "max_speed_deg_s": 100},
        },
    }
    cfg = DynamixelConfig.from_dict(table, where="sim-dxl.toml [joints.head]")
    assert cfg.joint_names == ("neck_pitch", "neck_roll") and cfg.joints["neck_roll"].min_deg == -20.0
    bad_cases = [
        ({"baudrate": 1234}, r"\[joints\.head\]\.baudrate: must be a standard rate"),
        ({"colour": "red"}, r"\.colour: unknown field"),
        ({"stale_after_s": "soon"}, r"stale_after_s: must be a finite number"),
        ({"joints": {"neck_pitch": {"id": 1, "min_deg": 0, "max_deg": 1}}},
         r"neck_pitch\.max_speed_deg_s: is required"),
        ({"joints": {"a": {"id": 1, "min_deg": 0, "max_deg": 1, "max_speed_deg_s": 1},
                     "b": {"id": 1, "min_deg": 0, "max_deg": 1, "max_speed_deg_s": 1}}},
         r"joints\.b\.id: 1 is already"),
        ({"joints": {"a": {"id": 1, "min_deg": -200, "max_deg": 1, "max_speed_deg_s": 1}}}, r"outside 0\.\.4095"),
        ({"joints": {"a": {"id": 1, "min_deg": 0, "max_deg": 1, "max_speed_deg_s": 1, "gear": 2}}},
         r"joints\.a\.gear: unknown field"),
    ]
    for change, msg in bad_cases:
        with pytest.raises(ValueError, match=msg):
            DynamixelConfig.from_dict({**table, **change}, where="sim-dxl.toml [joints.head]")
