"""Katana framing and CRC: byte-exact vectors from the facts, and property tests on every codec path."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import ProtocolError
from drivers.katana import codec

SPECS = sorted(codec.COMMANDS.values(), key=lambda s: s.code)


def test_crc16_arc_check_value() -> None:
    assert codec.crc16_arc(b"123456789") == 0xBB3D
    assert codec.crc16_arc(b"") == 0


@pytest.mark.parametrize(
    ("payload", "frame"),
    [
        (b"B", "01 18 01 42 31 80"),
        (codec.req_all(codec.N_POSITIONS), "01 18 03 4E 03 00 E7 60"),
        (codec.req_read_motor(1), "01 18 02 44 01 C0 F2"),
    ],
)
def test_request_vectors(payload: bytes, frame: str) -> None:
    assert codec.encode_request(payload) == bytes.fromhex(frame)
    assert codec.decode_request(bytes.fromhex(frame)) == (24, payload)


def test_reply_vector() -> None:
    assert codec.encode_reply(bytes((0x62, 0x03, 0x00))) == bytes.fromhex("62 03 00 2E A1")
    assert codec.FirmwareVersion.decode(codec.decode_reply(ord("B"), bytes.fromhex("62 03 00 2E A1"))) == (
        codec.FirmwareVersion(3, 0)
    )


def test_command_table_sizes_from_the_facts() -> None:
    sizes = {chr(s.code) if s.code < 128 else "G+128": (s.send_size, s.read_size) for s in SPECS}
    assert sizes["B"] == (1, 3) and sizes["Y"] == (1, 84) and sizes["C"] == (5, 3) and sizes["D"] == (2, 8)
    assert sizes["V"] == (3, 13) and sizes["N"] == (3, 13) and sizes["S"] == (6, 6) and sizes["A"] == (3, 2)
    assert sizes["G"] == (14, 2) and sizes["G+128"] == (3, 2) and sizes["H"] == (75, 3)
    assert codec.reply_frame_size(ord("N")) == 15


def test_positions_are_big_endian_int16() -> None:
    payload = codec.AllPositions((31000, -31000, 1, -1, 0, -17213)).encode()
    assert payload[1:5] == bytes.fromhex("79 18 86 E8")
    assert codec.AllPositions.decode(payload).positions_enc == (31000, -31000, 1, -1, 0, -17213)
    assert codec.req_set_motor(2, codec.FLAG_ON, -30000) == bytes.fromhex("43 02 18 8A D0")


def test_wrong_letter_and_error_flag_are_protocol_errors() -> None:
    with pytest.raises(ProtocolError, match="expected"):
        codec.decode_reply(ord("B"), codec.encode_reply(b"c\x03\x00"))
    with pytest.raises(ProtocolError, match="error flag"):
        codec.decode_reply(ord("B"), codec.encode_reply(b"\xc0\x03\x00"))
    with pytest.raises(ProtocolError, match="CRC"):
        codec.decode_reply(ord("B"), bytes.fromhex("62 03 00 2E A0"))
    with pytest.raises(ProtocolError):
        codec.encode_request(b"N\x03")  # 'N' needs 3 payload bytes
    with pytest.raises(ProtocolError):
        codec.encode_request(b"\x99")  # unknown command
    with pytest.raises(ProtocolError):
        codec.req_set_motor(1, codec.FLAG_ON, 40000)  # does not fit int16


@st.composite
def requests(draw):
    spec = draw(st.sampled_from(SPECS))
    body = draw(st.binary(min_size=spec.send_size - 1, max_size=spec.send_size - 1))
    return bytes((spec.code,)) + body


@st.composite
def replies(draw):
    spec = draw(st.sampled_from(SPECS))
    body = draw(st.binary(min_size=spec.read_size - 1, max_size=spec.read_size - 1))
    return spec.code, bytes((codec.reply_letter(spec.code),)) + body


@given(requests(), st.integers(0, 255))
def test_request_round_trip(payload: bytes, address: int) -> None:
    frame = codec.encode_request(payload, address)
    assert len(frame) == len(payload) + 5
    assert codec.decode_request(frame) == (address, payload)


@given(replies())
def test_reply_round_trip(item) -> None:
    code, payload = item
    assert codec.decode_reply(code, codec.encode_reply(payload)) == payload


@given(replies(), st.data())
def test_corrupted_reply_never_passes_as_valid(item, data) -> None:
    code, payload = item
    frame = bytearray(codec.encode_reply(payload))
    k = data.draw(st.integers(0, len(frame) - 1))
    bit = data.draw(st.integers(0, 7))
    frame[k] ^= 1 << bit
    with pytest.raises(ProtocolError):
        codec.decode_reply(code, bytes(frame))


@given(replies(), st.data())
def test_truncated_reply_is_a_protocol_error(item, data) -> None:
    code, payload = item
    frame = codec.encode_reply(payload)
    cut = data.draw(st.integers(0, len(frame) - 1))
    with pytest.raises(ProtocolError):
        codec.decode_reply(code, frame[:cut])


@settings(max_examples=300)
@given(st.sampled_from(SPECS), st.binary(max_size=200))
def test_random_reply_bytes_only_raise_protocol_error(spec, raw: bytes) -> None:
    try:
        payload = codec.decode_reply(spec.code, raw)
    except ProtocolError:
        return
    assert len(payload) == spec.read_size and payload[0] == codec.reply_letter(spec.code)


@settings(max_examples=300)
@given(st.binary(max_size=90))
def test_random_request_bytes_only_raise_protocol_error(raw: bytes) -> None:
    try:
        address, payload = codec.decode_request(raw)
    except ProtocolError:
        return
    assert codec.encode_request(payload, address) == raw


@given(st.booleans(), st.integers(0, 255), st.integers(-32768, 32767), st.integers(-32768, 32767),
       st.integers(-128, 127))
def test_motor_state_round_trip(ok, status, pos, vel, pwm) -> None:
    s = codec.MotorState(ok, status, pos, vel, pwm)
    assert codec.MotorState.decode(codec.decode_reply(ord("D"), codec.encode_reply(s.encode()))) == s


@given(st.lists(st.integers(0, 255), min_size=6, max_size=6))
def test_status_round_trip(flags) -> None:
    s = codec.AllStatus(tuple(flags))
    assert codec.AllStatus.decode(codec.decode_reply(ord("N"), codec.encode_reply(s.encode()))) == s


@given(st.lists(st.integers(-32768, 32767), min_size=6, max_size=6))
def test_positions_round_trip(values) -> None:
    s = codec.AllPositions(tuple(values))
    assert codec.AllPositions.decode(s.encode()) == s


@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=83))
def test_identification_round_trip(text: str) -> None:
    assert codec.Identification.decode(codec.Identification(text).encode()).text == text.split("\x00")[0]


@given(st.booleans(), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255))
def test_param_and_version_round_trip(ok, a, b, c, d) -> None:
    p = codec.ParamReply(ok, a, b, c, d)
    assert codec.ParamReply.decode(p.encode()) == p
    v = codec.MotorVersion(ok, a, b, c, d, a)
    assert codec.MotorVersion.decode(v.encode()) == v
    ack = codec.CommandAck(ok, a)
    assert codec.CommandAck.decode(ack.encode()) == ack
