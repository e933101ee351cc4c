"""Dynamixel Protocol 2.0 codec: the e-manual's byte-exact vectors, the SDK's stuffing, property tests."""

from __future__ import annotations

import struct

import pytest
from dynamixel_sdk import Protocol2PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import ProtocolError
from drivers.dynamixel import protocol as p2

PING_1 = "FF FF FD 00 01 03 00 01 19 4E"
PING_1_STATUS = "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"
READ_POS_1 = "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"
EMPTY_OK = "FF FF FD 00 01 04 00 55 00 A1 0C"


def test_crc16_buypass_check_value_and_sdk_agreement() -> None:
    assert p2.crc16_buypass(b"123456789") == 0xFEE8
    data = bytes(range(256)) * 3
    assert p2.crc16_buypass(data) == Protocol2PacketHandler().updateCRC(0, list(data), len(data))


def test_emanual_vectors() -> None:
    assert p2.encode_instruction(p2.InstructionPacket(1, p2.INST_PING)) == bytes.fromhex(PING_1)
    assert p2.encode_status(p2.StatusPacket(1, 0, bytes((0x06, 0x04, 0x26)))) == bytes.fromhex(PING_1_STATUS)
    read = p2.InstructionPacket(1, p2.INST_READ, struct.pack("<HH", 132, 4))
    assert p2.encode_instruction(read) == bytes.fromhex(READ_POS_1)
    assert p2.encode_status(p2.StatusPacket(1, 0)) == bytes.fromhex(EMPTY_OK)
    assert p2.decode_status(bytes.fromhex(PING_1_STATUS)) == p2.StatusPacket(1, 0, bytes((6, 4, 0x26)))
    assert p2.decode_instruction(bytes.fromhex(READ_POS_1)) == read


def test_stuffing_example() -> None:
    body = bytes.fromhex("03 10 00 FF FF FD 01")
    stuffed = p2.stuff(body)
    assert stuffed == bytes.fromhex("03 10 00 FF FF FD FD 01")
    assert p2.unstuff(stuffed) == body
    frame = p2.encode_instruction(p2.InstructionPacket(5, body[0], body[1:]))
    assert frame[5] == len(stuffed) + 2  # LEN counts the stuffed bytes
    with pytest.raises(ProtocolError, match="stuffing"):
        p2.unstuff(body)


def _sdk_frame(dxl_id: int, body: bytes) -> bytes:
    ph = Protocol2PacketHandler()
    pkt = [0] * 7 + list(body) + [0, 0]
    length = len(body) + 2
    pkt[4], pkt[5], pkt[6] = dxl_id, length & 0xFF, length >> 8
    pkt = ph.addStuffing(pkt)
    pkt[0:4] = [0xFF, 0xFF, 0xFD, 0x00]
    total = (pkt[5] | pkt[6] << 8) + 7
    crc = ph.updateCRC(0, pkt, total - 2)
    pkt[total - 2], pkt[total - 1] = crc & 0xFF, crc >> 8
    return bytes(pkt[:total])


stuffy = st.binary(max_size=40).map(lambda b: bytes(x if x % 3 else (0xFF, 0xFD, 0x00)[x % 9 // 3] for x in b))


@given(st.integers(0, 252), st.sampled_from([p2.INST_WRITE, p2.INST_SYNC_WRITE, p2.INST_READ]), stuffy)
def test_instruction_bytes_equal_the_sdk(dxl_id: int, inst: int, params: bytes) -> None:
    ours = p2.encode_instruction(p2.InstructionPacket(dxl_id, inst, params))
    assert ours == _sdk_frame(dxl_id, bytes((inst,)) + params)
    assert p2.decode_instruction(ours) == p2.InstructionPacket(dxl_id, inst, params)


@given(st.integers(0, 252), st.integers(0, 255), stuffy)
def test_status_round_trip(dxl_id: int, err: int, params: bytes) -> None:
    frame = p2.encode_status(p2.StatusPacket(dxl_id, err, params))
    assert p2.decode_status(frame) == p2.StatusPacket(dxl_id, err, params)
    # the SDK removes the same stuffing
    ph = Protocol2PacketHandler()
    assert bytes(ph.removeStuffing(list(frame)))[: 9 + len(params)] == bytes.fromhex("FF FF FD 00") + bytes(
        (dxl_id, (len(params) + 4) & 0xFF, (len(params) + 4) >> 8, 0x55, err)
    ) + params


@given(st.integers(0, 252), st.integers(0, 255), stuffy, st.data())
def test_any_bit_flip_is_detected(dxl_id: int, err: int, params: bytes, data) -> None:
    frame = bytearray(p2.encode_status(p2.StatusPacket(dxl_id, err, params)))
    k = data.draw(st.integers(0, len(frame) - 1))
    frame[k] ^= 1 << data.draw(st.integers(0, 7))
    with pytest.raises(ProtocolError):
        p2.decode_status(bytes(frame))


@given(st.integers(0, 252), stuffy, st.data())
def test_truncated_packets_are_protocol_errors(dxl_id: int, params: bytes, data) -> None:
    frame = p2.encode_status(p2.StatusPacket(dxl_id, 0, params))
    cut = data.draw(st.integers(0, len(frame) - 1))
    with pytest.raises(ProtocolError):
        p2.decode_status(frame[:cut])


@settings(max_examples=400)
@given(st.binary(max_size=64))
def test_random_bytes_only_raise_protocol_error(raw: bytes) -> None:
    for decode in (p2.decode_status, p2.decode_instruction):
        try:
            pkt = decode(raw)
        except ProtocolError:
            continue
        again = p2.encode_status(pkt) if isinstance(pkt, p2.StatusPacket) else p2.encode_instruction(pkt)
        assert again == raw


@given(st.lists(st.tuples(st.integers(0, 252), stuffy), min_size=1, max_size=4), st.binary(max_size=8))
def test_stream_scanner_finds_every_packet_after_garbage(packets, garbage: bytes) -> None:
    frames = [p2.encode_status(p2.StatusPacket(i, 0, prm)) for i, prm in packets]
    buf = bytearray(garbage.replace(b"\xff", b"\x00") + b"".join(frames))
    found = []
    for _ in range(10_000):
        frame, drop = p2.find_packet(buf)
        if frame is None and drop == 0:
            break
        del buf[:drop]
        if frame is not None:
            found.append(frame)
    assert found == frames


def test_error_descriptions() -> None:
    assert p2.describe_error(0) == "no error"
    assert p2.describe_error(0x80 | p2.ERR_ACCESS) == "hardware alert, access error"
