"""Golden byte vectors from the protocol documents, run against each driver's codec and, independently,
against each emulator's own decoder (a byte-level mistake cannot hide on both sides of the wire).

Sources: robot-facts 2.1-2.3 (iCub CAN identifiers and layouts), 3.4 (Katana frames, CRC-16/ARC
examples), 4.1 (Dynamixel e-manual packets, CRC-16/BUYPASS); the SLCAN lines are the Lawicel CANUSB
manual's examples. Every vector is a hex literal, never the output of code under test.
"""

from __future__ import annotations

import os
import tty

import can
import pytest

from drivers.base import ManualClock, ProtocolError
from drivers.can_joints import codec as can_codec
from drivers.dynamixel import protocol as dxl_codec
from drivers.katana import codec as kat_codec
from sim_devices import dxl_wire, icub_can_wire, katana_wire
from sim_devices.dxl_servo import DxlServoSpec
from sim_devices.dxl_servos import DxlServoChain
from sim_devices.katana_config import KatanaFirmwareConfig, katana_servo_bank
from sim_devices.katana_fw import KatanaFirmware
from sim_devices.plant import ServoBank
from sim_devices.slcan_adapter import SlcanFrame, format_frame, parse_line


def hx(text: str) -> bytes:
    return bytes.fromhex(text)


# ------------------------------------------------------------------------------------------ Katana
KATANA_REQUESTS = [  # (payload, frame) from robot-facts 3.4
    (b"B", hx("01 18 01 42 31 80")),
    (b"N\x03\x00", hx("01 18 03 4E 03 00 E7 60")),
    (b"D\x01", hx("01 18 02 44 01 C0 F2")),
]
KATANA_B_REPLY = hx("62 03 00 2E A1")


@pytest.mark.parametrize(("payload", "frame"), KATANA_REQUESTS)
def test_katana_requests_driver_and_emulator(payload, frame):
    assert kat_codec.encode_request(payload) == frame
    assert katana_wire.request_frame(payload) == frame
    assert katana_wire.parse_request(frame) == (24, payload)
    with pytest.raises(ProtocolError):
        katana_wire.parse_request(frame[:-1] + bytes((frame[-1] ^ 1,)))


def test_katana_reply_and_crc_check_values():
    assert kat_codec.crc16_arc(b"123456789") == 0xBB3D
    assert katana_wire.crc16_arc(b"123456789") == 0xBB3D
    assert kat_codec.decode_reply(ord("B"), KATANA_B_REPLY) == hx("62 03 00")
    assert katana_wire.reply_frame(hx("62 03 00")) == KATANA_B_REPLY


def test_katana_emulator_answers_the_documented_bytes():
    fw = KatanaFirmware(katana_servo_bank(), ManualClock(), config=KatanaFirmwareConfig(
        pace=False, firmware_version=3, revision=0))
    assert katana_wire.reply_frame(fw.handle(b"B")) == KATANA_B_REPLY


# ------------------------------------------------------------------------------------------ Dynamixel
DXL_PING_1 = hx("FF FF FD 00 01 03 00 01 19 4E")
DXL_PING_STATUS = hx("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")  # model 1030, firmware 0x26
DXL_READ_POSITION_1 = hx("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
DXL_EMPTY_OK = hx("FF FF FD 00 01 04 00 55 00 A1 0C")


def test_dynamixel_driver_codec():
    assert dxl_codec.crc16_buypass(b"123456789") == 0xFEE8
    assert dxl_codec.encode_instruction(dxl_codec.InstructionPacket(1, 0x01)) == DXL_PING_1
    assert dxl_codec.encode_instruction(dxl_codec.InstructionPacket(1, 0x02, hx("84 00 04 00"))) == DXL_READ_POSITION_1
    assert dxl_codec.decode_status(DXL_PING_STATUS) == dxl_codec.StatusPacket(1, 0, hx("06 04 26"))
    assert dxl_codec.encode_status(dxl_codec.StatusPacket(1, 0)) == DXL_EMPTY_OK


def test_dynamixel_emulator_wire():
    assert dxl_wire.crc16_buypass(b"123456789") == 0xFEE8
    assert dxl_wire.parse_instruction(DXL_PING_1) == dxl_wire.Instruction(1, 0x01, b"")
    assert dxl_wire.parse_instruction(DXL_READ_POSITION_1) == dxl_wire.Instruction(1, 0x02, hx("84 00 04 00"))
    assert dxl_wire.status_packet(1, 0, hx("06 04 26")) == DXL_PING_STATUS
    assert dxl_wire.status_packet(1, 0) == DXL_EMPTY_OK
    assert dxl_wire.next_packet(bytearray(b"\x00\xff" + DXL_PING_1)) == (DXL_PING_1, 12)
    # stuffing rule (e-manual): FF FF FD in the parameters travels as FF FF FD FD
    wire = dxl_wire.packet(1, hx("03 74 00 FF FF FD 01"))
    assert hx("FF FF FD FD 01") in wire and wire[5] == 10
    assert dxl_wire.parse_instruction(wire).params == hx("74 00 FF FF FD 01")


def test_dynamixel_emulator_answers_the_documented_ping():
    bank = ServoBank()
    bank.add_joint("j", 0.0, 276.0, 3000.0, -180.0, 180.0)
    chain = DxlServoChain(bank, ManualClock(), [DxlServoSpec(1, "j", model_number=1030, firmware_version=0x26)])
    ((_, status),) = chain.process(dxl_wire.parse_instruction(DXL_PING_1))
    assert status.wire() == DXL_PING_STATUS


# ------------------------------------------------------------------------------------------ iCub CAN
# (id, data, meaning) built by hand from the layouts of robot-facts 2.2/2.3
CAN_BCAST_POLICY = (0x001, hx("49 45 00 00 00"))  # board 1, SET_BCAST_POLICY mask 0x45 (pos|status|vel)
CAN_SET_MODE_ODD = (0x002, hx("89 01"))  # board 2, axis 1, SET_CONTROL_MODE position
CAN_POSITION_MOVE = (0x001, hx("1B C7 11 00 00 6C 01"))  # board 1 axis 0, POSITION_MOVE 4551 ticks, speed 364
CAN_GET_ENCODER_ODD = (0x003, hx("94"))  # board 3 axis 1, GET_ENCODER_POSITION
CAN_ENCODER_REPLY = (0x030, hx("94 E4 F8 FF FF 02 00"))  # -1820 ticks, 2 ticks/ms
CAN_POSITION_BCAST = (0x111, hx("C7 11 00 00 E4 F8 FF FF"))  # board 1: 4551, -1820
CAN_STATUS_BCAST = (0x113, hx("00 01 02 A0 00 00 00 00"))  # axis A position mode; axis B overload, hwFault
CAN_VELOCITY_BCAST = (0x117, hx("20 00 F0 FF 00 00 00 00"))


def test_can_driver_codec():
    C = can_codec.Command
    assert can_codec.encode_request(can_codec.PollingRequest(1, 0, C.SET_BCAST_POLICY, (0x45,))) == \
        can_codec.Frame(*CAN_BCAST_POLICY)
    assert can_codec.encode_request(can_codec.PollingRequest(2, 1, C.SET_CONTROL_MODE, (1,))) == \
        can_codec.Frame(*CAN_SET_MODE_ODD)
    assert can_codec.encode_request(can_codec.PollingRequest(1, 0, C.POSITION_MOVE, (4551, 364))) == \
        can_codec.Frame(*CAN_POSITION_MOVE)
    assert can_codec.encode_request(can_codec.PollingRequest(3, 1, C.GET_ENCODER_POSITION)) == \
        can_codec.Frame(*CAN_GET_ENCODER_ODD)
    assert can_codec.decode_frame(*CAN_ENCODER_REPLY) == can_codec.PollingReply(3, 1, C.GET_ENCODER_POSITION,
                                                                                  (-1820, 2))
    assert can_codec.decode_frame(*CAN_POSITION_BCAST) == can_codec.PositionBroadcast(1, (4551, -1820))
    status = can_codec.decode_frame(*CAN_STATUS_BCAST)
    assert (status.address, status.msg_type, status.payload) == (1, 3, CAN_STATUS_BCAST[1])


def test_can_emulator_wire():
    w = icub_can_wire
    assert w.parse_poll(*CAN_BCAST_POLICY) == w.Poll(0, 1, 0, 73, (0x45,))
    assert w.parse_poll(*CAN_SET_MODE_ODD) == w.Poll(0, 2, 1, 9, (1,))
    assert w.parse_poll(*CAN_POSITION_MOVE) == w.Poll(0, 1, 0, 27, (4551, 364))
    assert w.parse_poll(*CAN_GET_ENCODER_ODD) == w.Poll(0, 3, 1, 20, ())
    assert w.parse_poll(*CAN_POSITION_BCAST) is None  # class 1 is not a request
    assert (w.polling_id(3, 0), w.reply_payload(0x94, (-1820, 2))) == CAN_ENCODER_REPLY
    assert (w.periodic_id(1, w.POSITION), w.position_payload(4551, -1820)) == CAN_POSITION_BCAST
    assert (w.periodic_id(1, w.STATUS), w.status_payload((0, w.FAULT_OVERLOAD), (1, w.HW_FAULT))) == CAN_STATUS_BCAST
    assert (w.periodic_id(1, w.VELOCITY), w.velocity_payload((32, -16), (0, 0))) == CAN_VELOCITY_BCAST
    assert w.bcast_bit(w.POSITION) | w.bcast_bit(w.STATUS) | w.bcast_bit(w.VELOCITY) == 0x45


# ------------------------------------------------------------------------------------------ SLCAN
SLCAN_LINES = [  # Lawicel CANUSB manual examples
    (b"t10021133", SlcanFrame(0x100, hx("11 33"), dlc=2)),
    (b"T12ABCDEF2AA55", SlcanFrame(0x12ABCDEF, hx("AA 55"), extended=True, dlc=2)),
    (b"r1002", SlcanFrame(0x100, b"", remote=True, dlc=2)),
]


@pytest.mark.parametrize(("line", "frame"), SLCAN_LINES)
def test_slcan_lines_emulator(line, frame):
    cmd = parse_line(line)
    assert cmd.kind == "frame"
    assert cmd.frame == frame
    assert format_frame(frame) == line + b"\r"


def test_slcan_bit_rate_and_open_lines():
    assert parse_line(b"S8").value == 8  # 1 Mbit/s
    assert parse_line(b"O").kind == "open" and parse_line(b"C").kind == "close"


def test_slcan_lines_python_can():
    """python-can's slcan interface (the vendor client) writes the documented line for a frame."""
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        bus = can.Bus(interface="slcan", channel=os.ttyname(slave), bitrate=1_000_000, sleep_after_open=0)
        try:
            os.read(master, 4096)  # the opening lines
            bus.send(can.Message(arbitration_id=0x100, data=hx("11 33"), is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x12ABCDEF, data=hx("AA 55"), is_extended_id=True))
            sent = b""
            # the opening lines (bitrate, open) may still arrive after the first read: keep frames only
            while len(_frame_lines(sent)) < 2:
                sent += os.read(master, 4096)
        finally:
            bus.shutdown()
    finally:
        os.close(master)
        os.close(slave)
    frames = b"".join(_frame_lines(sent))
    assert frames.upper() == b"T10021133\rT12ABCDEF2AA55\r".upper()
    assert frames.startswith(b"t10021133\r")


def _frame_lines(sent: bytes) -> list[bytes]:
    """The complete SLCAN frame lines (``t``/``T`` ... CR) in what was written."""
    return [line + b"\r" for line in sent.split(b"\r")[:-1] if line[:1] in (b"t", b"T")]
