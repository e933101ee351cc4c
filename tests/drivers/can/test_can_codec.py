"""Byte-exact vectors and property tests for the iCub-style CAN codec and the unit conversion."""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import LimitError, ProtocolError
from drivers.can_joints.codec import (
    REPLY_LAYOUT,
    REQUEST_LAYOUT,
    Command,
    Frame,
    PeriodicMessage,
    PollingReply,
    PollingRequest,
    PositionBroadcast,
    decode_frame,
    decode_id,
    encode,
    encode_id,
    frame_bit_length,
)
from drivers.can_joints.units import JointScale

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "300"))


# ------------------------------------------------------------------ identifiers


@pytest.mark.parametrize(
    ("cls", "sender", "dest", "expected"),
    [
        (0, 0, 1, 0x001),  # host -> board 1 (polling request)
        (0, 3, 0, 0x030),  # board 3 -> host (polling reply)
        (1, 2, 1, 0x121),  # board 2 POSITION broadcast
        (1, 15, 3, 0x1F3),  # board 15 STATUS broadcast
        (7, 15, 15, 0x7FF),
    ],
)
def test_id_layout(cls, sender, dest, expected):
    assert encode_id(cls, sender, dest) == expected
    cid = decode_id(expected)
    assert (cid.msg_class, cid.sender, cid.dest) == (cls, sender, dest)


@pytest.mark.parametrize("bad", [-1, 0x800, 0x1FFFFFFF])
def test_id_out_of_range(bad):
    with pytest.raises(ProtocolError):
        decode_id(bad)


@pytest.mark.parametrize(("args"), [(8, 0, 0), (0, 16, 0), (0, 0, -1), (True, 0, 0)])
def test_encode_id_rejects_bad_fields(args):
    with pytest.raises(ProtocolError):
        encode_id(*args)


# ------------------------------------------------------------------ frames, byte exact


VECTORS = [
    # POSITION_MOVE to board 2, axis 1 (odd joint -> bit 7), 1820 ticks at 1820 x 10 ticks/s
    (PollingRequest(2, 1, Command.POSITION_MOVE, (1820, 1820)), 0x002, "9b1c0700001c07"),
    # POSITION_MOVE to board 1, axis 0, -1 tick at speed 1
    (PollingRequest(1, 0, Command.POSITION_MOVE, (-1, 1)), 0x001, "1bffffffff0100"),
    (PollingRequest(3, 0, Command.SET_BCAST_POLICY, (0x01,)), 0x003, "4901000000"),
    (PollingRequest(1, 1, Command.SET_CONTROL_MODE, (0x01,)), 0x001, "8901"),
    (PollingRequest(4, 0, Command.GET_CONTROL_MODE, ()), 0x004, "07"),
    (PollingRequest(4, 1, Command.GET_ENCODER_POSITION, ()), 0x004, "94"),
    (PollingRequest(5, 0, Command.STOP_TRAJECTORY, ()), 0x005, "2e"),
    (PollingRequest(5, 1, Command.MOTION_DONE, ()), 0x005, "88"),
    (PollingRequest(1, 0, Command.SET_MIN_POSITION, (-5461,)), 0x001, "40abeaffff"),
    (PollingRequest(1, 0, Command.SET_MAX_VELOCITY, (1820,)), 0x001, "441c07"),
    (PollingRequest(2, 0, Command.SET_COMMAND_POSITION, (65536,)), 0x002, "3e00000100"),
    # replies: board -> host, data[0] echoes the request
    (PollingReply(1, 0, Command.GET_ENCODER_POSITION, (4551, -3)), 0x010, "14c7110000fdff"),
    (PollingReply(4, 1, Command.GET_CONTROL_MODE, (0x01,)), 0x040, "8701"),
    (PollingReply(5, 1, Command.MOTION_DONE, (1,)), 0x050, "880100"),
    (PollingReply(2, 0, Command.GET_DESIRED_POSITION, (-2,)), 0x020, "16feffffff"),
    # periodic POSITION: two little-endian int32
    (PositionBroadcast(1, (-1, 65536)), 0x111, "ffffffff00000100"),
    (PositionBroadcast(2, (4551, 0)), 0x121, "c711000000000000"),
]


@pytest.mark.parametrize(("msg", "can_id", "hexdata"), VECTORS)
def test_vectors(msg, can_id, hexdata):
    frame = encode(msg)
    assert frame.arbitration_id == can_id
    assert frame.data.hex() == hexdata
    assert decode_frame(can_id, bytes.fromhex(hexdata)) == msg


def test_other_periodic_types_are_kept_raw():
    m = decode_frame(0x133, bytes(8))
    assert m == PeriodicMessage(3, 3, bytes(8))
    assert encode(m) == Frame(0x133, bytes(8))


@pytest.mark.parametrize(
    ("can_id", "hexdata"),
    [
        (0x111, "ffffffff000001"),  # POSITION with 7 bytes
        (0x111, "ffffffff0000010000"),  # 9 bytes
        (0x001, ""),  # polling without command byte
        (0x001, "7f"),  # unknown command 127
        (0x001, "1b00"),  # POSITION_MOVE truncated
        (0x001, "1b0000000000000000"),  # too long
        (0x010, "2e"),  # a reply to STOP_TRAJECTORY does not exist
        (0x012, "07"),  # board 1 to board 2: neither from nor to the host
        (0x000, "07"),  # host to itself
        (0x201, "00"),  # class 2 is not motor control
        (0x800, "00"),  # not an 11-bit id
    ],
)
def test_malformed_frames_raise_protocol_error(can_id, hexdata):
    with pytest.raises(ProtocolError):
        decode_frame(can_id, bytes.fromhex(hexdata))


@pytest.mark.parametrize(
    "msg",
    [
        PollingRequest(0, 0, Command.STOP_TRAJECTORY),  # board address = host
        PollingRequest(16, 0, Command.STOP_TRAJECTORY),
        PollingRequest(1, 2, Command.STOP_TRAJECTORY),
        PollingRequest(1, 0, Command.POSITION_MOVE, (1,)),  # missing speed
        PollingRequest(1, 0, Command.POSITION_MOVE, (2**31, 1)),  # int32 overflow
        PollingRequest(1, 0, Command.POSITION_MOVE, (1, 40000)),  # int16 overflow
        PollingRequest(1, 0, Command.SET_CONTROL_MODE, (1.0,)),
        PollingRequest(1, 0, 99, ()),
        PollingReply(1, 0, Command.STOP_TRAJECTORY, ()),
        PositionBroadcast(1, (1, 2, 3)),
        PeriodicMessage(1, 3, 5),
        "not a message",
    ],
)
def test_bad_messages_do_not_encode(msg):
    with pytest.raises(ProtocolError):
        encode(msg)


def test_host_address_is_configurable():
    frame = encode(PollingRequest(1, 0, Command.GET_CONTROL_MODE, (), sender=14))
    assert frame.arbitration_id == 0x0E1
    assert decode_frame(0x0E1, frame.data, host_address=14) == PollingRequest(1, 0, Command.GET_CONTROL_MODE, (), 14)
    with pytest.raises(ProtocolError):
        decode_frame(0x0E1, frame.data, host_address=0)


def test_frame_bit_length():
    # unstuffed: 47 bits + 8 per data byte (SOF..CRC, delimiters, ACK, EOF, interframe space)
    for n in range(9):
        assert frame_bit_length(0x555, bytes(n), stuffing=False) == 47 + 8 * n
    # alternating bits need no stuffing; all-zero fields need many stuff bits
    assert frame_bit_length(0x555, b"\x55" * 8) >= 111
    zeros = frame_bit_length(0x000, bytes(8))
    assert 111 + 15 <= zeros <= 111 + 24
    with pytest.raises(ProtocolError):
        frame_bit_length(0x800, b"")


# ------------------------------------------------------------------ property tests


def _int_for(code: str):
    return {
        "i": st.integers(-(2**31), 2**31 - 1),
        "h": st.integers(-(2**15), 2**15 - 1),
        "B": st.integers(0, 255),
    }[code]


@st.composite
def requests(draw):
    cmd = draw(st.sampled_from(sorted(REQUEST_LAYOUT)))
    args = tuple(draw(_int_for(c)) for c in REQUEST_LAYOUT[cmd])
    return PollingRequest(draw(st.integers(1, 15)), draw(st.integers(0, 1)), cmd, args)


@st.composite
def replies(draw):
    cmd = draw(st.sampled_from(sorted(REPLY_LAYOUT)))
    args = tuple(draw(_int_for(c)) for c in REPLY_LAYOUT[cmd])
    return PollingReply(draw(st.integers(1, 15)), draw(st.integers(0, 1)), cmd, args)


broadcasts = st.builds(
    PositionBroadcast,
    st.integers(0, 15),
    st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1)),
)


@settings(max_examples=EXAMPLES)
@given(st.one_of(requests(), replies(), broadcasts))
def test_round_trip(msg):
    frame = encode(msg)
    assert len(frame.data) <= 8
    assert decode_frame(frame.arbitration_id, frame.data) == msg


@settings(max_examples=EXAMPLES)
@given(st.one_of(requests(), replies(), broadcasts), st.data())
def test_truncated_or_extended_frames_raise(msg, data):
    frame = encode(msg)
    if data.draw(st.booleans()) and frame.data:
        bad = frame.data[: data.draw(st.integers(0, len(frame.data) - 1))]
    else:
        bad = frame.data + data.draw(st.binary(min_size=1, max_size=8 - len(frame.data) or 1))
    if bad == frame.data:
        return
    with pytest.raises(ProtocolError):
        decode_frame(frame.arbitration_id, bad)


@settings(max_examples=EXAMPLES)
@given(st.integers(-10, 0x900), st.binary(max_size=12), st.integers(0, 15))
def test_random_frames_decode_or_raise_protocol_error(can_id, data, host):
    try:
        msg = decode_frame(can_id, data, host_address=host)
    except ProtocolError:
        return
    # whatever decodes is canonical: it re-encodes to the same bytes
    assert encode(msg) == Frame(can_id, data)


@settings(max_examples=EXAMPLES)
@given(st.one_of(st.integers(), st.none(), st.text(max_size=3), st.floats()), st.one_of(st.binary(), st.none()))
def test_decode_never_raises_anything_else(can_id, data):
    try:
        decode_frame(can_id, data)  # type: ignore[arg-type]
    except ProtocolError:
        pass


# ------------------------------------------------------------------ units


def test_icub_conversion():
    sc = JointScale(182.044, 2.0)
    assert sc.deg_to_ticks(23.0) == round(25.0 * 182.044)
    assert sc.ticks_to_deg(4551) == pytest.approx(4551 / 182.044 - 2.0)
    flipped = JointScale(-182.044, 0.0)
    assert flipped.deg_to_ticks(10.0) == -1820
    assert flipped.ticks_to_deg(-1820) == pytest.approx(1820 / 182.044)
    assert sc.speed_to_wire(100.0) == 1820  # 18204.4 ticks/s in units of 10 ticks/s
    assert sc.speed_from_wire(1820) == pytest.approx(99.97583, abs=1e-4)
    assert sc.speed_to_wire(1e-6) == 1  # never zero: zero speed means no motion
    assert sc.tick_rate_to_deg_s(18) == pytest.approx(18000 / 182.044)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 2e7])
def test_unrepresentable_angles_raise_limit_error(bad):
    with pytest.raises(LimitError):
        JointScale(182.044).deg_to_ticks(bad)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), 1e6])
def test_bad_speeds_raise_limit_error(bad):
    with pytest.raises(LimitError):
        JointScale(182.044).speed_to_wire(bad)


@pytest.mark.parametrize("bad", [0.0, float("nan")])
def test_bad_encoder_factor(bad):
    with pytest.raises(ValueError):
        JointScale(bad)


@settings(max_examples=EXAMPLES)
@given(
    st.floats(-170, 170),
    st.sampled_from([182.044, -182.044, 11.375, -1951.29, 284.44]),
    st.floats(-20, 20),
)
def test_unit_round_trip_within_one_tick(deg, enc, zero):
    sc = JointScale(enc, zero)
    back = sc.ticks_to_deg(sc.deg_to_ticks(deg))
    assert abs(back - deg) <= 0.5 * sc.resolution_deg + 1e-9
