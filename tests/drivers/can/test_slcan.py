"""The emulated SLCAN adapter: line protocol, python-can's own slcan interface, and a separate process."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest
from can_rig import START_DEG, TEST_JOINTS, make_bank, new_channel
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import MonotonicClock, ProtocolError
from drivers.can_joints import CanJointsConfig
from sim_devices.can_boards import CanBoardsEmulator
from sim_devices.slcan_adapter import (
    BEL,
    FLAG_BUS_ERROR,
    OK,
    SlcanAdapter,
    SlcanCommand,
    SlcanFrame,
    format_frame,
    parse_line,
)

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "300"))
EIGHT = bytes.fromhex("1122334455667788")


# ------------------------------------------------------------------ the line protocol


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (b"t12381122334455667788", SlcanCommand("frame", frame=SlcanFrame(0x123, EIGHT, dlc=8))),
        (b"t0010", SlcanCommand("frame", frame=SlcanFrame(0x001, b"", dlc=0))),
        (b"t7FF2aBcD", SlcanCommand("frame", frame=SlcanFrame(0x7FF, b"\xab\xcd", dlc=2))),
        (b"T1ABCDEF01FF", SlcanCommand("frame", frame=SlcanFrame(0x1ABCDEF0, b"\xff", True, dlc=1))),
        (b"r1233", SlcanCommand("frame", frame=SlcanFrame(0x123, b"", False, True, 3))),
        (b"R000000FF8", SlcanCommand("frame", frame=SlcanFrame(0xFF, b"", True, True, 8))),
        (b"S8", SlcanCommand("bitrate", value=8)),
        (b"s031C", SlcanCommand("btr", value=0x031C)),
        (b"O", SlcanCommand("open")),
        (b"L", SlcanCommand("listen")),
        (b"C", SlcanCommand("close")),
        (b"V", SlcanCommand("version")),
        (b"N", SlcanCommand("serial")),
        (b"F", SlcanCommand("status")),
        (b"Z1", SlcanCommand("timestamp", value=1)),
        (b"M00000000", SlcanCommand("acceptance_code", value=0)),
        (b"mFFFFFFFF", SlcanCommand("acceptance_mask", value=0xFFFFFFFF)),
        (b"", SlcanCommand("noop")),
    ],
)
def test_parse_vectors(line, expected):
    assert parse_line(line) == expected


@pytest.mark.parametrize(
    "line",
    [b"t800", b"t12", b"t1239", b"t123211223", b"t1231112", b"t12310x", b"t 230", b"t+230", b"T2000000000",
     b"r12312", b"S", b"SA", b"S88", b"s03", b"Z2", b"X", b"OO", b"M123", b"\xff", b"t" + b"0" * 70],
)
def test_parse_rejects(line):
    with pytest.raises(ProtocolError):
        parse_line(line)


def test_format_vectors():
    assert format_frame(SlcanFrame(0x111, bytes.fromhex("ffffffff00000100"))) == b"t1118FFFFFFFF00000100\r"
    assert format_frame(SlcanFrame(0x1ABCDEF0, b"\x01", True)) == b"T1ABCDEF0101\r"
    assert format_frame(SlcanFrame(0x010, b"", False, True, 4)) == b"r0104\r"
    assert format_frame(SlcanFrame(0x010, b"\x07\x01"), timestamp_ms=61234) == b"t0102070104D2\r"


@settings(max_examples=EXAMPLES)
@given(st.binary(max_size=80))
def test_random_lines_parse_or_raise_protocol_error(line):
    try:
        cmd = parse_line(line)
    except ProtocolError:
        return
    assert isinstance(cmd, SlcanCommand)


frames = st.one_of(
    st.builds(lambda i, d: SlcanFrame(i, d, False, False, len(d)), st.integers(0, 0x7FF), st.binary(max_size=8)),
    st.builds(lambda i, d: SlcanFrame(i, d, True, False, len(d)), st.integers(0, 0x1FFFFFFF), st.binary(max_size=8)),
    st.builds(lambda i, n, e: SlcanFrame(i, b"", e, True, n), st.integers(0, 0x7FF), st.integers(0, 8), st.booleans()),
)


@settings(max_examples=EXAMPLES)
@given(frames)
def test_format_parse_round_trip(frame):
    line = format_frame(frame)
    assert line.endswith(b"\r")
    assert parse_line(line[:-1]) == SlcanCommand("frame", frame=frame)


def test_state_machine():
    ad = SlcanAdapter(new_channel())
    try:
        assert ad.handle_line(b"C") == BEL  # already closed
        assert ad.handle_line(b"S8") == OK and ad.bitrate == 1_000_000
        assert ad.handle_line(b"t0010") == BEL  # not open
        assert ad.handle_line(b"F") == BEL
        assert ad.handle_line(b"Z1") == OK and ad.timestamps
        assert ad.handle_line(b"V") == b"V1013\r"
        assert ad.handle_line(b"N") == b"NSIM0\r"
        assert ad.handle_line(b"O") == OK
        assert ad.handle_line(b"S6") == BEL  # bit rate only while closed
        assert ad.handle_line(b"O") == BEL
        assert ad.handle_line(b"t0010") == b"z\r"
        assert ad.handle_line(b"T000000010") == b"Z\r"
        assert ad.handle_line(b"F") == b"F00\r"
        assert ad.handle_line(b"bogus") == BEL
        assert ad.handle_line(b"C") == OK
        assert ad.handle_line(b"L") == OK
        assert ad.handle_line(b"t0010") == BEL  # listen-only
        assert ad.counts["frames_to_bus"] == 2
    finally:
        ad.close()


# ------------------------------------------------------------------ python-can's slcan interface


@pytest.fixture
def adapter_and_peer():
    channel = new_channel()
    ad = SlcanAdapter(channel).start()
    peer = can.Bus(interface="virtual", channel=channel)
    yield ad, peer
    peer.shutdown()
    ad.close()


def _relay(sender: can.BusABC, receiver: can.BusABC, messages: list[can.Message]) -> None:
    """Send every message one way; each arrives, in order, with its identifier, format and data."""
    for m in messages:
        sender.send(m)
    for m in messages:
        got = receiver.recv(timeout=2.0)
        assert got is not None
        assert (got.arbitration_id, bytes(got.data), got.is_extended_id) == (
            m.arbitration_id, bytes(m.data), m.is_extended_id)


def test_python_can_slcan_back_to_back(adapter_and_peer):
    ad, peer = adapter_and_peer
    host = can.Bus(interface="slcan", channel=ad.port, bitrate=1_000_000, sleep_after_open=0)
    try:
        assert host.get_version(timeout=1.0) == (10, 13)  # answered in order: the set-up lines are done
        assert ad.is_open and ad.bitrate == 1_000_000
        assert host.get_serial_number(timeout=1.0) == "SIM0"
        sent = [
            can.Message(arbitration_id=0x001, data=bytes.fromhex("9b1c0700001c07"), is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01\x02", is_extended_id=True),
            can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        ]
        _relay(host, peer, sent)
        back = [
            can.Message(arbitration_id=0x111, data=bytes.fromhex("ffffffff00000100"), is_extended_id=False),
            can.Message(arbitration_id=0x010, data=bytes.fromhex("14c7110000fdff"), is_extended_id=False),
            can.Message(arbitration_id=0x12345678, data=b"\xaa", is_extended_id=True),
        ]
        _relay(peer, host, back)
    finally:
        host.shutdown()
    clock = MonotonicClock()
    for _ in range(400):  # python-can closes the channel with 'C' on shutdown
        if not ad.is_open:
            break
        clock.sleep(0.005)
    assert not ad.is_open


def test_bus_off_sets_the_status_flags(adapter_and_peer):
    ad, peer = adapter_and_peer
    assert ad.handle_line(b"O") == OK
    peer.send(can.Message(arbitration_id=0x040, is_error_frame=True))
    for _ in range(200):
        if ad.status_flags:
            break
        MonotonicClock().sleep(0.005)
    assert ad.handle_line(b"F") == f"F{FLAG_BUS_ERROR | 0x20:02X}\r".encode()
    assert ad.handle_line(b"F") == b"F00\r"  # reading clears


# ------------------------------------------------------------------ hardware in the loop: another process


def test_separate_process_drives_the_boards_over_slcan():
    clock = MonotonicClock()
    bank = make_bank()
    channel = new_channel()
    cfg = CanJointsConfig(joints=TEST_JOINTS, channel=channel)
    targets = {"neck_pitch": -12.0, "neck_roll": 7.5, "neck_yaw": 30.0}
    job = {
        "joints": {n: dataclasses.asdict(s) for n, s in TEST_JOINTS.items()},
        "targets": targets,
        "speed_deg_s": 90.0,
    }
    # python-can's slcan reads the port a byte at a time. With the boards' default 5 ms broadcasts a
    # client process starved on a loaded machine falls behind, the pty's 4 KB buffer fills (about
    # 180 lines, over a second of reading for that process) and every reply waits behind it: the
    # separate process gets a 20 ms broadcast period, as a serial adapter's host would configure.
    with CanBoardsEmulator(bank, cfg, clock, step_plant=True, broadcast_period_s=0.02) as emu, \
            SlcanAdapter(channel) as ad:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.run(
            [sys.executable, str(Path(__file__).with_name("slcan_hil_client.py")), ad.port, json.dumps(job)],
            capture_output=True, text=True, timeout=60, env=env, cwd=str(ROOT),
        )
        assert proc.returncode == 0, f"{proc.stderr}\nadapter {dict(ad.counts)}, boards {dict(emu.counts)}"
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        assert result["done"] and result["receive_mode"] == "thread"
        assert result["modes"] == dict.fromkeys(TEST_JOINTS, "POSITION")
        for n in TEST_JOINTS:
            res = 1 / abs(TEST_JOINTS[n].encoder_ticks_per_deg)
            assert result["before"][n] == pytest.approx(START_DEG[n], abs=res)
            assert result["after"][n] == pytest.approx(targets[n], abs=res)
            assert result["encoders"][n] == pytest.approx(targets[n], abs=res)
            assert bank.joint_position_deg(n) == pytest.approx(targets[n], abs=res)
        assert ad.counts["frames_to_bus"] >= 10 and ad.counts["frames_to_host"] > 50
        assert emu.counts["moves_ignored_mode"] == 0
        # the client left the boards idle on its way out
        assert all(a.mode == 0 for b in emu._boards.values() for a in b.axes.values())
