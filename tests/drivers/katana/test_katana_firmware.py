"""The emulated Katana controller, command by command (payloads in, payloads out; no serial line)."""

from __future__ import annotations

import pytest

from drivers.base import ManualClock
from drivers.katana import codec
from drivers.katana.units import KATANA_450_MOTORS, MAX_SPEED_ENC_PER_10MS
from sim_devices.katana_config import KatanaFirmwareConfig, SerialFaults, katana_servo_bank
from sim_devices.katana_fw import KatanaFirmware


def _fw(calibrated: bool = False, collided=None, faults=None, clear_collided=None):
    clock = ManualClock()
    bank = katana_servo_bank()
    fw = KatanaFirmware(bank, clock, config=KatanaFirmwareConfig(calibrated=calibrated, pace=False),
                        collided=collided, clear_collided=clear_collided, faults=faults, step_plant=True)
    return fw, clock, bank


def _status(fw) -> tuple[int, ...]:
    return codec.AllStatus.decode(fw.handle(codec.req_all(codec.N_STATUS))).flags


def _positions(fw) -> tuple[int, ...]:
    return codec.AllPositions.decode(fw.handle(codec.req_all(codec.N_POSITIONS))).positions_enc


def _ack(fw, payload: bytes) -> bool:
    return codec.CommandAck.decode(fw.handle(payload)).ok


def _run(clock, seconds: float, step: float = 0.01) -> None:
    for _ in range(round(seconds / step)):
        clock.advance(step)


def test_power_up_state_and_identity() -> None:
    fw, _, _ = _fw()
    assert codec.FirmwareVersion.decode(fw.handle(b"B")).version == 3
    assert "6M90A" in codec.Identification.decode(fw.handle(b"Y")).text
    assert fw.handle(b"Z") == b"z"
    assert _status(fw) == (codec.STATUS_OFF,) * 6
    assert _positions(fw) == (0,) * 6  # incremental encoders start at 0
    v = codec.MotorVersion.decode(fw.handle(codec.req_motor_version(3)))
    assert v.ok and v.controller_type == 0
    assert not codec.MotorVersion.decode(fw.handle(codec.req_motor_version(9))).ok


def test_moves_refused_until_calibrated_then_calibration_sequence() -> None:
    fw, clock, bank = _fw()
    before = dict((n, bank.joint_position_deg(n)) for n in bank.joint_names())
    assert not _ack(fw, codec.req_set_motor(1, codec.FLAG_ON, 0))
    _run(clock, 0.5)
    assert all(bank.joint_position_deg(n) == before[n] for n in before)
    assert _ack(fw, codec.req_set_motor(0, codec.FLAG_CALIBRATE, codec.CALIBRATION_TARGET))
    assert _status(fw) == (codec.STATUS_CALIBRATING,) * 6
    # a repeated command (a host retry) does not restart the sequence
    _run(clock, 0.3)
    assert _ack(fw, codec.req_set_motor(0, codec.FLAG_CALIBRATE, codec.CALIBRATION_TARGET))
    seen_motor1_last = []
    for _ in range(3000):
        clock.advance(0.01)
        flags = _status(fw)
        seen_motor1_last.append(flags[0])
        if all(f == codec.STATUS_HOLDING for f in flags):
            break
    assert fw.calibrated
    # motor 1 is calibrated last: it reports "calibrating" while the others finish
    assert seen_motor1_last[0] == codec.STATUS_CALIBRATING
    assert _positions(fw) == tuple(m.enc_after_calibration for m in KATANA_450_MOTORS)
    assert codec.MotorState.decode(fw.handle(codec.req_read_motor(1))).status == codec.STATUS_HOLDING
    assert _ack(fw, codec.req_set_motor(1, codec.FLAG_ON, 0))
    assert fw.counters["calibrations"] == 1


def test_move_reports_moving_then_holding_under_the_speed_limit() -> None:
    fw, clock, bank = _fw(calibrated=True)
    start = _positions(fw)[0]
    assert _ack(fw, codec.req_set_motor(1, codec.FLAG_ON, start - 20000))
    assert _status(fw)[0] == codec.STATUS_MOVING
    prev, fastest = start, 0
    for _ in range(1000):
        clock.advance(0.01)
        pos = _positions(fw)[0]
        fastest = max(fastest, abs(pos - prev))
        prev = pos
        if _status(fw)[0] == codec.STATUS_HOLDING:
            break
    assert prev == start - 20000
    assert fastest <= MAX_SPEED_ENC_PER_10MS + 1  # encoder counts per 10 ms
    assert fastest > 0.9 * MAX_SPEED_ENC_PER_10MS


def test_speed_limit_setting_slows_the_motor_and_bad_values_are_refused() -> None:
    fw, clock, _ = _fw(calibrated=True)
    ok = codec.ParamReply.decode(fw.handle(codec.req_set_param(1, codec.S_SPEED_LIMITS, 30, 30)))
    assert ok.ok and (ok.r1, ok.r2) == (30, 30)
    assert not codec.ParamReply.decode(fw.handle(codec.req_set_param(1, codec.S_SPEED_LIMITS, 181, 30))).ok
    assert not codec.ParamReply.decode(fw.handle(codec.req_set_param(1, codec.S_ACCEL_LIMIT, 3))).ok
    assert codec.ParamReply.decode(fw.handle(codec.req_set_param(1, codec.S_ACCEL_LIMIT, 1))).ok
    start = _positions(fw)[0]
    assert _ack(fw, codec.req_set_motor(1, codec.FLAG_ON, start - 6000))
    _run(clock, 1.0)
    moved = abs(_positions(fw)[0] - start)
    assert 0 < moved <= 30 * 100 + 1  # at most 30 counts / 10 ms over 1 s


def test_target_outside_the_encoder_range_is_refused() -> None:
    fw, _, _ = _fw(calibrated=True)
    assert not _ack(fw, codec.req_set_motor(1, codec.FLAG_ON, 31500))
    assert not _ack(fw, codec.req_set_motor(2, codec.FLAG_ON, 5000))


def test_collision_crashes_every_motor_and_freeze_clears_it() -> None:
    contact = {"on": False}
    cleared = []
    fw, clock, bank = _fw(calibrated=True, collided=lambda: contact["on"],
                          clear_collided=lambda: cleared.append(contact.update(on=False)))
    start = _positions(fw)
    assert _ack(fw, codec.req_set_motor(1, codec.FLAG_ON, start[0] - 20000))
    _run(clock, 0.5)
    contact["on"] = True
    clock.advance(0.01)
    assert _status(fw) == (codec.STATUS_CRASHED,) * 6
    _run(clock, 1.0)
    stopped = _positions(fw)[0]
    _run(clock, 0.5)
    assert _positions(fw)[0] == stopped != start[0] - 20000  # braked, not following its target
    assert not _ack(fw, codec.req_set_motor(1, codec.FLAG_ON, start[0]))  # crashed motors refuse moves
    for sid in range(1, 7):
        pos = codec.MotorState.decode(fw.handle(codec.req_read_motor(sid))).position_enc
        assert _ack(fw, codec.req_set_motor(sid, codec.FLAG_FREEZE, pos))
    assert _status(fw) == (codec.STATUS_HOLDING,) * 6
    assert len(cleared) == 1 and not contact["on"]
    assert fw.counters["crashes"] == 1


def test_crash_limits_disabled_ignore_contacts() -> None:
    contact = {"on": False}
    fw, clock, _ = _fw(calibrated=True, collided=lambda: contact["on"])
    assert codec.SimpleAck.decode(ord("A"), fw.handle(codec.req_crash_limits(0, False))).ok
    contact["on"] = True
    _run(clock, 0.1)
    assert codec.STATUS_CRASHED not in _status(fw)


def test_scheduled_single_motor_crash() -> None:
    fw, clock, _ = _fw(calibrated=True, faults=SerialFaults(crash_at_s=(0.5,), crash_motor=3))
    _run(clock, 0.4)
    assert codec.STATUS_CRASHED not in _status(fw)
    _run(clock, 0.2)
    assert _status(fw) == (8, 8, 40, 8, 8, 8)


def test_unsupported_or_invalid_commands_answer_not_ok_with_the_right_size() -> None:
    fw, _, _ = _fw(calibrated=True)
    for payload in (b"H" + bytes(74), b"I\x00", b"M" + bytes(4), b"T" + bytes(4), b"E\x03", b"G" + bytes(13)):
        reply = fw.handle(payload)
        assert len(reply) == codec.COMMANDS[payload[0]].read_size
        assert reply[0] == codec.reply_letter(payload[0]) and reply[1] == 0
    assert fw.handle(codec.req_all(2)) is None  # unknown 'N' subcommand: no reply


def test_inject_crash_of_one_motor() -> None:
    fw, _, _ = _fw(calibrated=True)
    fw.inject_crash(5)
    assert _status(fw) == (8, 8, 8, 8, 40, 8)
    with pytest.raises(ValueError):
        SerialFaults(corrupt_byte_rate=1.5)


def test_faults_from_a_profile_table() -> None:
    f = SerialFaults.from_dict({"seed": 4, "corrupt_byte_rate": 0.01, "crash_at_s": [30, 60]})
    assert f.crash_at_s == (30, 60) and f.corrupt_byte_rate == 0.01
    with pytest.raises(ValueError, match=r"sim\.faults\.katana\.drop_rate: unknown field"):
        SerialFaults.from_dict({"drop_rate": 0.1}, where="sim.faults.katana")
    with pytest.raises(ValueError, match="within"):
        SerialFaults.from_dict({"drop_reply_rate": 2})
