"""What KNI's runtime uses, against the emulated controller: 'G' spline segments started with 0xC7
(through the production driver and command by command), 'E' sensor reads, the 'X' command table,
'C' sid+128 and the crashed-motor 'C' semantics. Requests are built with the driver's codec, the
emulator decodes them with its own (sim_devices.katana_wire)."""

from __future__ import annotations

import struct

import pytest
from katana_rig import PARK_DEG, make_rig

from drivers.base import ManualClock
from drivers.katana import codec
from drivers.katana.units import KATANA_450_MOTORS
from sim_devices.katana_config import KatanaFirmwareConfig, katana_servo_bank
from sim_devices.katana_fw import KatanaFirmware


def _fw():
    clock = ManualClock()
    bank = katana_servo_bank()
    fw = KatanaFirmware(bank, clock, config=KatanaFirmwareConfig(calibrated=True, pace=False), step_plant=True)
    return fw, clock, bank


def _status(fw) -> tuple[int, ...]:
    return codec.AllStatus.decode(fw.handle(codec.req_all(codec.N_STATUS))).flags


def _run(clock, seconds: float, step: float = 0.01) -> None:
    for _ in range(round(seconds / step)):
        clock.advance(step)


def _ok(reply: bytes) -> bool:
    return reply[1] != 0


def test_spline_move_through_the_driver() -> None:
    rig = make_rig(calibrated=True, pace=False)
    try:
        rig.arm.activate()
        targets = {"katana_m1": PARK_DEG["katana_m1"] + 40.0, "katana_m2": PARK_DEG["katana_m2"] - 25.0,
                   "katana_m4": PARK_DEG["katana_m4"] + 30.0}
        duration = rig.arm.move_spline(targets)
        assert rig.fw.counters["splines"] == 1 and rig.arm.stats.splines == 1
        assert 0.5 < duration < 10.0
        start = {n: PARK_DEG[n] for n in targets}
        _run(rig.clock, duration / 2)
        flags = rig.arm.read_status().value
        assert all(flags[KATANA_450_MOTORS.index(m)] == codec.STATUS_MOVING
                   for m in KATANA_450_MOTORS if m.name in targets)
        mid = rig.truth()
        for n, t in targets.items():  # time-synchronised: every motor about half way at half time
            frac = (mid[n] - start[n]) / (t - start[n])
            assert 0.25 < frac < 0.75, (n, frac)
        _run(rig.clock, duration / 2 + 0.5)
        got = rig.arm.wait_arrived(timeout_s=5.0).value
        for n, t in targets.items():
            assert got[n] == pytest.approx(t, abs=0.3)
            assert rig.truth()[n] == pytest.approx(t, abs=0.3)
        # the point-to-point path is still there
        rig.arm.move_to({"katana_m1": PARK_DEG["katana_m1"]})
        _run(rig.clock, 5.0)
        assert rig.arm.wait_arrived(timeout_s=5.0).value["katana_m1"] == pytest.approx(PARK_DEG["katana_m1"], abs=0.3)
    finally:
        rig.close()


def _segment(fw, sid: int, target: int, duration: int, p1: int, p2: int = 0, p3: int = 0, p4: int = 0) -> bool:
    return _ok(fw.handle(codec.req_load_spline(sid, target, duration, p1, p2, p3, p4)))


def test_spline_segments_wait_for_the_start_and_report_done() -> None:
    fw, clock, bank = _fw()
    pos = codec.MotorState.decode(fw.handle(codec.req_read_motor(1))).position_enc
    # a linear ramp of -2000 encoders over 1 s: p2 = 64 * -20 enc/10 ms
    assert _segment(fw, 1, pos - 2000, 100, pos, -64 * 20)
    assert _ok(fw.handle(codec.req_start_spline(2, 0)))  # moreflag 2: keep loading
    _run(clock, 0.2)
    assert codec.MotorState.decode(fw.handle(codec.req_read_motor(1))).position_enc == pos
    assert _ok(fw.handle(codec.req_start_spline(1, 0)))
    _run(clock, 0.5)
    mid = codec.MotorState.decode(fw.handle(codec.req_read_motor(1)))
    assert mid.status == codec.STATUS_MOVING and pos - 1400 < mid.position_enc < pos - 600
    _run(clock, 1.5)
    done = codec.MotorState.decode(fw.handle(codec.req_read_motor(1)))
    assert done.status == 88 and abs(done.position_enc - (pos - 2000)) <= 2  # finished, no exact flag
    assert _ok(fw.handle(codec.req_start_spline(1, 1))) is False  # nothing loaded: nothing started
    # with the exact flag the motor holds the target (status 8)
    assert _segment(fw, 1, pos, 50, pos - 2000, 64 * 40)
    assert _ok(fw.handle(codec.req_start_spline(1, 1)))
    _run(clock, 1.5)
    assert _status(fw)[0] == codec.STATUS_HOLDING


def test_spline_buffer_fills_and_bad_segments_are_refused() -> None:
    fw, _, _ = _fw()
    pos = codec.MotorState.decode(fw.handle(codec.req_read_motor(2))).position_enc
    for _ in range(16):
        assert _segment(fw, 2, pos, 10, pos)
    assert _status(fw)[1] == 152  # buffer full
    assert not _segment(fw, 2, pos, 10, pos)
    assert not _segment(fw, 3, 31000 + 500, 10, 0)  # target outside the encoder range
    assert not _segment(fw, 3, 0, 0, 0)  # zero duration
    assert not _segment(fw, 7, 0, 10, 0)  # no such motor
    assert _ok(fw.handle(codec.req_set_motor(0, codec.FLAG_CLEAR_BUFFER, 0)))
    assert _status(fw)[1] == codec.STATUS_HOLDING


def test_sensor_read_and_command_table() -> None:
    fw, clock, bank = _fw()
    e = fw.handle(b"E\x0f")
    assert len(e) == 18 and e[0] == ord("e") and e[1] == 1
    open_ir = e[6:14]
    g = KATANA_450_MOTORS[5]
    fw.handle(codec.req_set_motor(6, codec.FLAG_ON, g.enc_min + 100))  # close the gripper
    _run(clock, 6.0)
    closed_ir = fw.handle(b"E\x0f")[6:14]
    assert min(closed_ir) > max(open_ir) + 50
    assert fw.handle(b"E\x03")[1] == 0  # only the sensor controller (15) answers
    x = fw.handle(b"X")
    assert len(x) == 181 and x[0] == ord("x")
    table = {x[k]: (x[k + 1], x[k + 2]) for k in range(1, 181, 3) if x[k]}
    assert table[ord("B")] == (1, 3) and table[ord("G")] == (14, 2) and table[ord("G") + 128] == (3, 2)
    assert all(codec.COMMANDS[c].send_size == s and codec.COMMANDS[c].read_size == r for c, (s, r) in table.items())


def test_set_actual_position_and_crashed_motor_switched_off() -> None:
    fw, clock, _ = _fw()
    assert _ok(fw.handle(codec.req_set_motor(128 + 3, codec.FLAG_FREEZE, -31000)))  # 'C' sid+128: APS
    assert codec.MotorState.decode(fw.handle(codec.req_read_motor(3))).position_enc == -31000
    fw.inject_crash(4)
    assert _status(fw)[3] == codec.STATUS_CRASHED
    assert not _ok(fw.handle(codec.req_set_motor(4, codec.FLAG_ON, 30000)))  # crashed motors refuse moves
    assert _ok(fw.handle(codec.req_set_motor(4, codec.FLAG_OFF, 0)))
    assert _status(fw)[3] == codec.STATUS_OFF  # off, out of collision mode
    pos = codec.MotorState.decode(fw.handle(codec.req_read_motor(4))).position_enc
    assert _ok(fw.handle(codec.req_set_motor(4, codec.FLAG_ON, pos)))
    _run(clock, 0.1)
    assert _status(fw)[3] == codec.STATUS_HOLDING
    assert struct.unpack(">h", fw.handle(codec.req_read_motor(4))[3:5])[0] == pos


def _crc_arc(data: bytes) -> int:
    """CRC-16/ARC written out here (poly 0xA001 reflected, init 0), as a KNI-less client would."""
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def _frame(payload: bytes) -> bytes:
    crc = _crc_arc(payload)
    return bytes((0x01, 24, len(payload))) + payload + bytes((crc >> 8, crc & 0xFF))


def test_raw_serial_client_loads_and_starts_a_spline() -> None:
    """A hand-written client on the pty (pyserial, its own CRC): 'D', 'G', 0xC7, as KNI sends them."""
    import serial

    clock = ManualClock()
    bank = katana_servo_bank()
    fw = KatanaFirmware(bank, clock, config=KatanaFirmwareConfig(calibrated=True, pace=False), step_plant=True)
    fw.start()
    try:
        with serial.Serial(fw.port, 57600, timeout=0.3) as s:
            s.write(_frame(b"D\x02"))
            d = s.read(10)
            assert d[0] == ord("d") and (d[8] << 8 | d[9]) == _crc_arc(d[:8])
            pos = struct.unpack(">h", d[3:5])[0]
            seg = struct.pack(">BBhhhhhh", ord("G"), 2, pos + 3000, 150, pos, 64 * 20, 0, 0)
            s.write(_frame(seg))
            g = s.read(4)
            assert g[:2] == b"g\x01" and (g[2] << 8 | g[3]) == _crc_arc(g[:2])
            s.write(_frame(bytes((0xC7, 1, 1))))
            start = s.read(4)
            assert start[:2] == bytes((0xE7, 1))
            _run(clock, 2.0)
            s.write(_frame(b"D\x02"))
            d = s.read(10)
            assert abs(struct.unpack(">h", d[3:5])[0] - (pos + 3000)) <= 2 and d[2] == codec.STATUS_HOLDING
    finally:
        fw.close()
