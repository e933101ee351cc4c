"""The byte examples of docs/protocols.md are what the codecs produce (the page cannot drift from the code)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from drivers.can_joints import codec as can
from drivers.can_joints.units import JointScale
from drivers.dynamixel import protocol as dxl
from drivers.katana import codec as kat
from sim_devices.slcan_adapter import SlcanFrame, format_frame, parse_line

DOC = (Path(__file__).resolve().parents[2] / "docs" / "protocols.md").read_text()
SCALE = JointScale(182.044, 0.0)


def hx(b: bytes) -> str:
    return b.hex(" ").upper()


def can_row(msg) -> tuple[str, str]:
    f = can.encode(msg)
    return f"`0x{f.arbitration_id:03X}`", f"`{hx(f.data)}`"


CAN_EXAMPLES = [
    can.PositionBroadcast(1, (SCALE.deg_to_ticks(25.0), SCALE.deg_to_ticks(-10.0))),
    can.PollingRequest(2, 1, can.Command.POSITION_MOVE, (SCALE.deg_to_ticks(-15.0), SCALE.speed_to_wire(30.0))),
    can.PollingRequest(1, 0, can.Command.SET_BCAST_POLICY, (can.BCAST_POSITION,)),
    can.PollingRequest(1, 1, can.Command.SET_CONTROL_MODE, (int(can.ControlMode.POSITION),)),
    can.PollingRequest(3, 0, can.Command.GET_ENCODER_POSITION, ()),
    can.PollingReply(3, 0, can.Command.GET_ENCODER_POSITION, (SCALE.deg_to_ticks(12.5), 0)),
    can.PollingRequest(2, 0, can.Command.MOTION_DONE, ()),
    can.PollingReply(2, 0, can.Command.MOTION_DONE, (1,)),
    can.PollingRequest(5, 0, can.Command.STOP_TRAJECTORY, ()),
]


@pytest.mark.parametrize("msg", CAN_EXAMPLES, ids=lambda m: type(m).__name__)
def test_can_examples(msg):
    can_id, data = can_row(msg)
    assert f"| {can_id} | {data} |" in DOC
    f = can.encode(msg)
    assert can.decode_frame(f.arbitration_id, f.data) == msg


def test_can_frame_length_and_units():
    assert f"takes {can.frame_bit_length(0x111, can.encode(CAN_EXAMPLES[0]).data)} bits" in DOC
    assert SCALE.speed_to_wire(30.0) == 546 and "= 546" in DOC


def test_slcan_examples():
    move = can.encode(CAN_EXAMPLES[1])
    bcast = can.encode(CAN_EXAMPLES[0])
    line_move = format_frame(SlcanFrame(move.arbitration_id, move.data)).decode()[:-1]
    line_bcast = format_frame(SlcanFrame(bcast.arbitration_id, bcast.data)).decode()[:-1]
    assert f"`{line_move}\\r`" in DOC and f"`{line_bcast}\\r`" in DOC
    assert parse_line(line_move.encode()).frame.data == move.data


KATANA_REQUESTS = {
    "01 18 01 42 31 80": kat.req_version(),
    "01 18 03 4E 03 00 E7 60": kat.req_all(kat.N_POSITIONS),
    "01 18 03 4E 01 00 87 61": kat.req_all(kat.N_STATUS),
    "01 18 02 44 01 C0 F2": kat.req_read_motor(1),
    "01 18 05 43 02 18 8A D0 8C A2": kat.req_set_motor(2, kat.FLAG_ON, -30000),
    "01 18 05 43 00 04 7D 00 5E 25": kat.req_set_motor(0, kat.FLAG_CALIBRATE, kat.CALIBRATION_TARGET),
    "01 18 06 53 01 03 B4 B4 00 C1 06": kat.req_set_param(1, kat.S_SPEED_LIMITS, 180, 180, 0),
    "01 18 03 41 00 01 D4 91": kat.req_crash_limits(0, True),
}
KATANA_REPLIES = {
    "62 03 00 2E A1": kat.FirmwareVersion(3, 0).encode(),
    "6E 75 30 8A D0 8A D0 75 30 75 30 75 30 64 B1": kat.AllPositions((30000, -30000, -30000, 30000, 30000, 30000))
    .encode(),
    "6E 08 08 08 08 08 08 00 00 00 00 00 00 DD 32": kat.AllStatus((kat.STATUS_HOLDING,) * 6).encode(),
    "6E 28 28 28 28 28 28 00 00 00 00 00 00 D3 A3": kat.AllStatus((kat.STATUS_CRASHED,) * 6).encode(),
    "64 01 08 75 30 00 00 00 98 94": kat.MotorState(True, kat.STATUS_HOLDING, 30000, 0, 0).encode(),
    "63 01 02 4F 70": kat.CommandAck(True, 2).encode(),
}


@pytest.mark.parametrize("text", sorted(KATANA_REQUESTS))
def test_katana_requests(text):
    assert f"`{text}`" in DOC
    assert hx(kat.encode_request(KATANA_REQUESTS[text])) == text


@pytest.mark.parametrize("text", sorted(KATANA_REPLIES))
def test_katana_replies(text):
    assert f"`{text}`" in DOC
    assert hx(kat.encode_reply(KATANA_REPLIES[text])) == text


def test_katana_crc():
    assert kat.crc16_arc(b"123456789") == 0xBB3D and "`0xBB3D`" in DOC
    with pytest.raises(Exception, match="CRC"):
        kat.decode_reply(ord("B"), bytes.fromhex("62 03 00 2E A0"))
    assert "`62 03 00 2E A0`" in DOC


def _i(i, inst, params=b""):
    return dxl.encode_instruction(dxl.InstructionPacket(i, inst, params))


def _s(i, err, params=b""):
    return dxl.encode_status(dxl.StatusPacket(i, err, params))


def _sync_write():
    rows = [(1, 73, 1934), (2, 73, 2048)]
    body = b"".join(bytes([i]) + struct.pack("<Ii", v, p) for i, v, p in rows)
    return _i(dxl.BROADCAST_ID, dxl.INST_SYNC_WRITE, struct.pack("<HH", 112, 8) + body)


DXL_EXAMPLES = {
    "ping": _i(1, dxl.INST_PING),
    "ping status": _s(1, 0, bytes([0x06, 0x04, 0x26])),
    "read": _i(1, dxl.INST_READ, struct.pack("<HH", 132, 4)),
    "empty ok": _s(1, 0),
    "torque": _i(1, dxl.INST_WRITE, struct.pack("<HB", 64, 1)),
    "sync read": _i(dxl.BROADCAST_ID, dxl.INST_SYNC_READ, struct.pack("<HH", 132, 4) + bytes(range(1, 7))),
    "status pos": _s(1, 0, struct.pack("<i", 1934)),
    "status alert": _s(3, dxl.ERRBIT_ALERT, struct.pack("<i", 2048)),
    "sync write": _sync_write(),
    "stuffing": _i(1, dxl.INST_WRITE, bytes([0x20, 0x00, 0xFF, 0xFF, 0xFD, 0x01])),
    "range error": _s(1, dxl.ERR_DATA_RANGE),
}


@pytest.mark.parametrize("name", sorted(DXL_EXAMPLES))
def test_dynamixel_examples(name):
    pkt = DXL_EXAMPLES[name]
    assert f"`{hx(pkt)}`" in DOC
    dxl.decode_packet(pkt)  # and they are valid packets


def test_dynamixel_units_and_crc():
    from drivers.dynamixel import control_table as ct
    from drivers.dynamixel.joints import DxlJointSpec

    assert DxlJointSpec(1, -30.0, 22.0, 100.0).deg_to_pulse(-10.0) == 1934 and "pulse 1934" in DOC
    assert ct.deg_s_to_velocity_units(100.0) == 73
    assert dxl.crc16_buypass(b"123456789") == 0xFEE8 and "`0xFEE8`" in DOC


def test_fourcc_values():
    from drivers.camera import fourcc

    for code in ("YUYV", "MJPG", "BGR3", "GREY"):
        assert f"`{code}` = `0x{fourcc(code):08X}`" in DOC
