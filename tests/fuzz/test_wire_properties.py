"""Property tests (hypothesis) over the wire codecs: what decodes re-encodes to the same bytes, every
corruption a 16-bit CRC must catch is caught, and garbage raises the protocol error only."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.base import ProtocolError
from drivers.can_joints import codec as cc
from drivers.dynamixel import protocol as p2
from drivers.katana import codec as kc
from sim_devices.slcan_adapter import SlcanFrame, format_frame, parse_line
from tools.fuzzing.wire_katana import check_katana_canonical, random_katana_reply

FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ------------------------------------------------------------------ CAN


@FAST
@given(st.integers(0, 0x7FF), st.binary(max_size=8), st.integers(0, 15))
def test_can_decode_then_encode_is_the_identity(ident, data, host):
    try:
        msg = cc.decode_frame(ident, data, host_address=host)
    except ProtocolError:
        return
    frame = cc.encode(msg)
    assert (frame.arbitration_id, frame.data) == (ident, data)


@FAST
@given(st.integers(-(2**40), 2**40), st.binary(max_size=16))
def test_can_decode_raises_only_protocol_error(ident, data):
    try:
        cc.decode_frame(ident, data)
    except ProtocolError:
        pass


# ------------------------------------------------------------------ SLCAN

slcan_frames = st.one_of(
    st.builds(lambda i, d: SlcanFrame(i, d, False, False, len(d)), st.integers(0, 0x7FF), st.binary(max_size=8)),
    st.builds(lambda i, d: SlcanFrame(i, d, True, False, len(d)), st.integers(0, 0x1FFFFFFF), st.binary(max_size=8)),
    st.builds(lambda i, n: SlcanFrame(i, b"", False, True, n), st.integers(0, 0x7FF), st.integers(0, 8)),
)


@FAST
@given(slcan_frames)
def test_slcan_format_then_parse_is_the_identity(frame):
    cmd = parse_line(format_frame(frame)[:-1])
    assert cmd.kind == "frame" and cmd.frame == frame


@FAST
@given(st.binary(max_size=80))
def test_slcan_parse_raises_only_protocol_error(line):
    try:
        cmd = parse_line(line)
    except ProtocolError:
        return
    assert cmd.kind


# ------------------------------------------------------------------ Katana


@FAST
@given(st.sampled_from(sorted(kc.COMMANDS)), st.randoms(use_true_random=False))
def test_katana_reply_round_trip(code, rnd):
    payload, variant = random_katana_reply(code, rnd)
    assert kc.decode_reply(code, kc.encode_reply(payload)) == payload
    check_katana_canonical(code, variant, payload)


@FAST
@given(st.sampled_from(sorted(kc.COMMANDS)), st.randoms(use_true_random=False), st.data())
def test_katana_crc_catches_every_burst_within_16_bits_of_the_payload(code, rnd, data):
    payload, _ = random_katana_reply(code, rnd)
    frame = bytearray(kc.encode_reply(payload))
    # within the payload (the CRC's high byte goes first, so a burst across that boundary is not covered)
    n_bits = 8 * len(payload)
    if n_bits < 16:
        return
    start = data.draw(st.integers(0, n_bits - 16))
    mask = data.draw(st.integers(1, 0xFFFF))
    for i in range(16):  # CRC-16/ARC is reflected: the window is contiguous least significant bit first
        if mask >> i & 1:
            frame[(start + i) // 8] ^= 1 << ((start + i) % 8)
    with pytest.raises(ProtocolError):
        kc.decode_reply(code, bytes(frame))


@FAST
@given(st.integers(0, 255), st.binary(max_size=90))
def test_katana_decode_reply_raises_only_protocol_error(code, frame):
    try:
        kc.decode_reply(code, frame)
    except ProtocolError:
        pass


@FAST
@given(st.binary(max_size=90))
def test_katana_request_decode_then_encode_is_the_identity(frame):
    try:
        address, payload = kc.decode_request(frame)
    except ProtocolError:
        return
    assert kc.encode_request(payload, address) == frame


# ------------------------------------------------------------------ Dynamixel

status_packets = st.builds(p2.StatusPacket, st.integers(0, p2.MAX_ID), st.integers(0, 255),
                           st.lists(st.sampled_from([0x00, 0xFF, 0xFD, 0x55, 0x12]), max_size=40).map(bytes))


@FAST
@given(status_packets)
def test_dxl_status_round_trip_with_stuffing(pkt):
    wire = p2.encode_status(pkt)
    assert p2.decode_status(wire) == pkt
    body = bytes((p2.INST_STATUS, pkt.error)) + pkt.params
    assert p2.unstuff(p2.stuff(body)) == body


@FAST
@given(st.binary(max_size=64))
def test_dxl_decode_then_encode_is_the_identity(frame):
    try:
        pkt = p2.decode_status(frame)
    except ProtocolError:
        return
    assert p2.encode_status(pkt) == frame


@FAST
@given(status_packets, st.data())
def test_dxl_crc_catches_every_burst_within_16_bits_before_the_crc(pkt, data):
    frame = bytearray(p2.encode_status(pkt))
    # within header and data (the CRC goes low byte first: a burst across that boundary is not covered)
    start = data.draw(st.integers(0, 8 * (len(frame) - 2) - 16))
    mask = data.draw(st.integers(1, 0xFFFF))
    for i in range(16):
        if mask >> i & 1:
            frame[(start + i) // 8] ^= 0x80 >> ((start + i) % 8)
    with pytest.raises(ProtocolError):
        p2.decode_status(bytes(frame))


@FAST
@given(st.lists(status_packets, min_size=1, max_size=5), st.binary(max_size=20))
def test_dxl_find_packet_splits_a_stream_of_packets(pkts, garbage):
    wires = [p2.encode_status(p) for p in pkts]
    buf = bytearray(b"".join(wires))
    out = []
    while buf:
        frame, drop = p2.find_packet(buf)
        assert drop > 0 or frame is None
        if frame is None:
            break
        del buf[:drop]
        out.append(frame)
    assert out == wires
    # garbage in front: the scanner always makes progress and ends
    buf = bytearray(garbage + b"".join(wires))
    for _ in range(4 * len(buf) + 4):
        frame, drop = p2.find_packet(buf)
        if frame is None and drop == 0:
            break
        del buf[:drop]
    else:
        pytest.fail("find_packet made no progress")
