"""The production Katana driver against the emulated controller over a real pty: bytes, faults, config."""

from __future__ import annotations

import dataclasses
import os
import sys
import tty
from pathlib import Path

import pytest
import serial

sys.path.insert(0, str(Path(__file__).resolve().parent))
from katana_rig import make_rig  # noqa: E402

from drivers.base import DeviceError, DeviceTimeout, LimitError, ManualClock, NotConnectedError  # noqa: E402
from drivers.katana import KatanaArm, KatanaConfig, codec  # noqa: E402
from sim_devices.katana_config import SerialFaults  # noqa: E402


def test_byte_exact_exchange_on_the_wire() -> None:
    rig = make_rig(connect=False, fw_config={"revision": 0})
    try:
        with serial.Serial(rig.fw.port, 57600, timeout=0.5) as port:
            port.write(bytes.fromhex("01 18 01 42 31 80"))
            assert port.read(5) == bytes.fromhex("62 03 00 2E A1")
            port.write(bytes.fromhex("01 18 03 4E 03 00 E7 60"))
            reply = port.read(15)
            assert codec.AllPositions.decode(codec.decode_reply(ord("N"), reply)).positions_enc == (0,) * 6
            port.write(bytes.fromhex("01 18 01 42 31 81"))  # bad CRC: the controller stays silent
            assert port.read(5) == b""
            port.write(b"\x55\xaa" + bytes.fromhex("01 18 02 44 01 C0 F2"))  # garbage, then a valid request
            assert codec.MotorState.decode(codec.decode_reply(ord("D"), port.read(10))).ok
    finally:
        rig.close()


def test_lockstep_values_match_the_plant() -> None:
    rig = make_rig()
    try:
        arm = rig.arm
        with pytest.raises(NotConnectedError):
            arm.move_to({"katana_m1": 0.0})
        with pytest.raises(DeviceError, match="calibrate"):
            arm.activate()
        with pytest.raises(DeviceError, match="relative"):
            arm.read_positions_deg()
        arm.calibrate()
        arm.activate()
        arm.move_to({"katana_m1": -100.0, "katana_m2": 90.0}, {"katana_m1": 60.0, "katana_m2": 30.0})
        for _ in range(20):
            rig.clock.sleep(0.05)
            r = arm.read_positions_deg()
            truth = rig.truth()
            for name, deg in r.value.items():
                assert deg == pytest.approx(truth[name], abs=0.01), name
            assert r.timestamp == rig.clock.now()
        r = arm.wait_arrived()
        assert r.value["katana_m1"] == pytest.approx(-100.0, abs=0.01)
        assert r.value["katana_m2"] == pytest.approx(90.0, abs=0.01)
        assert arm.stats.retries == 0
    finally:
        rig.close()


def test_limit_refusal_sends_nothing() -> None:
    rig = make_rig(calibrated=True, limits_deg={"katana_m1": (-150.0, 150.0)},
                   max_speed_deg_s={"katana_m2": 40.0})
    try:
        rig.arm.activate()
        sent = rig.fw.counters["requests"]
        with pytest.raises(LimitError, match="katana_m1"):
            rig.arm.move_to({"katana_m2": 100.0, "katana_m1": -160.0})  # inside the hardware range, outside ours
        with pytest.raises(LimitError, match="exceeds"):
            rig.arm.move_to({"katana_m2": 100.0}, 50.0)
        with pytest.raises(LimitError):
            rig.arm.move_to_enc({"katana_m3": 2000})  # outside the encoder range
        assert rig.fw.counters["requests"] == sent
        assert rig.arm.max_speed_deg_s("katana_m2") == 40.0
    finally:
        rig.close()


def test_corrupted_bytes_are_retried_and_never_returned() -> None:
    rig = make_rig(calibrated=True, faults=SerialFaults(seed=3, corrupt_byte_rate=0.01), read_timeout_s=0.1)
    try:
        rig.arm.activate()
        rig.arm.move_to({"katana_m1": -60.0, "katana_m3": 0.0})
        checked = 0
        for _ in range(90):
            rig.clock.sleep(0.02)
            try:
                r = rig.arm.read_positions_enc()
            except (DeviceTimeout, codec.ProtocolError):
                continue  # every attempt failed: an error, never a wrong value
            truth = rig.truth()
            for m, enc in zip(rig.config.motors, r.value, strict=True):
                assert enc == m.deg_to_enc(truth[m.name]), m.name
            checked += 1
        assert checked > 80
        s = rig.arm.stats
        assert s.crc_errors + s.timeouts + s.protocol_errors > 0
        assert s.retries > 0
        assert rig.fw.counters["corrupted_bytes"] > 0
    finally:
        rig.close()


def test_late_replies_are_not_taken_for_the_next_request() -> None:
    # replies come 60 ms late, after the host's 40 ms timeout: they must be discarded, not handed back
    # as the answer to the retry or to the next request (the protocol has no sequence numbers)
    rig = make_rig(calibrated=True, read_timeout_s=0.04, drain_quiet_s=0.03)
    try:
        rig.arm.activate()
        rig.arm.move_to({"katana_m1": -60.0})
        rig.fw.faults = SerialFaults(seed=2, late_reply_rate=0.25, late_reply_s=0.06)
        for _ in range(30):
            rig.clock.sleep(0.03)
            try:
                r = rig.arm.read_positions_enc()
            except DeviceTimeout:
                continue
            m1 = rig.config.motors[0]
            assert r.value[0] == m1.deg_to_enc(rig.bank.joint_position_deg("katana_m1"))
        assert rig.fw.counters["late_replies"] > 0
        assert rig.arm.stats.late_bytes_dropped > 0
    finally:
        rig.close()


def test_dropped_replies_time_out_then_recover() -> None:
    rig = make_rig(calibrated=True, faults=SerialFaults(seed=1, drop_reply_rate=0.3), read_timeout_s=0.03)
    try:
        for _ in range(20):
            rig.arm.read_status()
        assert rig.arm.stats.timeouts > 0 and rig.fw.counters["dropped_replies"] > 0
        rig.fw.faults = SerialFaults(drop_reply_rate=1.0)
        with pytest.raises(DeviceTimeout, match="incomplete"):
            rig.arm.read_positions_enc()
        assert rig.arm.stats.failures == 1
        rig.fw.faults = SerialFaults()
        assert rig.arm.read_positions_enc().value  # the link is back
    finally:
        rig.close()


def test_firmware_too_new_for_the_configuration() -> None:
    rig = make_rig(connect=False, fw_config={"firmware_version": 4})
    try:
        with pytest.raises(DeviceError, match="firmware version 4"):
            rig.arm.connect()
        assert not rig.arm.is_connected
    finally:
        rig.close()


def test_nothing_on_the_line_is_a_timeout() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        arm = KatanaArm(KatanaConfig(port=os.ttyname(slave), read_timeout_s=0.02, retries=1), ManualClock())
        with pytest.raises(DeviceTimeout):
            arm.connect()
        assert arm.stats.requests == 2
        with pytest.raises(DeviceError, match="cannot open"):
            KatanaArm(KatanaConfig(port="/dev/does-not-exist"), ManualClock()).connect()
    finally:
        os.close(master)
        os.close(slave)


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"katana\.retries"):
        KatanaConfig(port="x", retries=-1).validate()
    with pytest.raises(ValueError, match=r"limits_deg\.katana_m1.*hardware range"):
        KatanaConfig(port="x", limits_deg={"katana_m1": (-200.0, 0.0)}).validate()
    with pytest.raises(ValueError, match=r"max_speed_deg_s\.katana_m2"):
        KatanaConfig(port="x", max_speed_deg_s={"katana_m2": 100.0}).validate()
    cfg = KatanaConfig.from_dict(
        {"type": "katana", "port": "/dev/ttyUSB0", "baudrate": 57600, "retries": 2,
         "limits_deg": {"katana_m1": [-170.0, 160.0], "katana_m2": {"min_deg": 0.0, "max_deg": 120.0}},
         "max_speed_deg_s": {"katana_m1": 100}},
        where="hw.toml [placer]",
    )
    assert cfg.limits_deg["katana_m2"] == (0.0, 120.0) and cfg.retries == 2
    for table, msg in (
        ({"port": "p", "baudrate": "fast"}, r"hw\.toml \[placer\]\.baudrate: must be an integer"),
        ({"port": "p", "speed": 1}, r"\.speed: unknown field"),
        ({"baudrate": 57600}, r"\.port: is required"),
        ({"port": "p", "limits_deg": {"katana_m1": [1]}}, r"limits_deg\.katana_m1: must be"),
        ({"port": "p", "assume_calibrated": 1}, r"assume_calibrated: must be true or false"),
    ):
        with pytest.raises(ValueError, match=msg):
            KatanaConfig.from_dict(table, where="hw.toml [placer]")
    assert dataclasses.replace(cfg, port="y").validate().port == "y"
