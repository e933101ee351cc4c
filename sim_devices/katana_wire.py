"""The Katana controller's side of the serial protocol: frames, CRC-16/ARC and reply layouts.

More in ``docs/modules.md`` (section ``sim_devices.katana_wire``).
"""

from __future__ import annotations

import struct

from drivers.base import ProtocolError

START = 0x01
JUMPER_ADDRESS = 24
N_MOTORS = 6
SENSOR_CONTROLLER_ID = 15

# send size (request payload, command byte included) and read size (reply payload) per command
SIZES: dict[int, tuple[int, int]] = {
    ord("B"): (1, 3), ord("X"): (1, 181), ord("Y"): (1, 84), ord("Z"): (1, 1), ord("C"): (5, 3),
    ord("D"): (2, 8), ord("E"): (2, 18), ord("V"): (3, 13), ord("N"): (3, 13), ord("G"): (14, 2),
    ord("G") + 128: (3, 2), ord("H"): (75, 3), ord("A"): (3, 2), ord("S"): (6, 6), ord("I"): (2, 3),
    ord("M"): (5, 4), ord("T"): (5, 2),
}
MAX_SEND = max(s for s, _ in SIZES.values())

# 'C' motor command flags and the all-motors calibration target
OFF, CALIBRATE, FREEZE, ON, CLEAR_MOVE_BUFFER = 0, 4, 8, 24, 32
SET_ACTUAL_POSITION = 128  # 'C' sid + 128: set the encoder counter (APS) instead of the target
SELF_CALIBRATION_TARGET = 32000
# motor status flags (TMotStsFlg / Katana 4D manual)
ST_OFF, ST_CALIBRATING, ST_HOLDING, ST_MOVING, ST_CRASHED = 0, 4, 8, 24, 40
ST_SPLINE_DONE, ST_SPLINE_BUFFER_FULL = 88, 152
# 'S' subcommands
SPEED_LIMITS, ACCEL_LIMIT = 3, 4


def crc16_arc(data: bytes) -> int:
    """CRC-16/ARC, bit by bit (poly 0x8005 reflected = 0xA001, init 0, no final XOR)."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def request_frame(payload: bytes, address: int = JUMPER_ADDRESS) -> bytes:
    """A host request as it appears on the wire (used by tests that act as the host)."""
    crc = crc16_arc(payload)
    return bytes((START, address, len(payload))) + bytes(payload) + bytes((crc >> 8, crc & 0xFF))


def parse_request(frame: bytes) -> tuple[int, bytes]:
    """(address, payload) of one complete request frame; ``ProtocolError`` names what is wrong."""
    if len(frame) < 6 or frame[0] != START:
        raise ProtocolError("not a Katana request frame")
    n = frame[2]
    if len(frame) != n + 5:
        raise ProtocolError(f"Katana request length byte {n} does not match the frame")
    payload = bytes(frame[3 : 3 + n])
    sizes = SIZES.get(payload[0])
    if sizes is None or sizes[0] != n:
        raise ProtocolError(f"Katana request 0x{payload[0]:02X} with {n} payload bytes")
    if (frame[-2] << 8 | frame[-1]) != crc16_arc(payload):
        raise ProtocolError("Katana request CRC mismatch")
    return frame[1], payload


def reply_frame(payload: bytes) -> bytes:
    crc = crc16_arc(payload)
    return bytes(payload) + bytes((crc >> 8, crc & 0xFF))


def letter(code: int) -> int:
    """First reply byte: the command letter in lower case (0xC7 -> 0xE7)."""
    return code | 0x20


def reply(code: int, body: bytes = b"") -> bytes:
    """A reply payload of the command's read size: the letter, ``body``, zero padding."""
    size = SIZES[code][1]
    if len(body) + 1 > size:
        raise ProtocolError(f"Katana reply body for 0x{code:02X} longer than {size - 1} bytes")
    return (bytes((letter(code),)) + body).ljust(size, b"\x00")


def ok_reply(code: int, ok: bool, *rest: int) -> bytes:
    return reply(code, bytes((1 if ok else 0, *rest)))


def i16(value: int) -> bytes:
    """Big-endian signed 16-bit, the protocol's multi-byte format (values wrap like the counters)."""
    return struct.pack(">h", (int(value) + 32768) % 65536 - 32768)


def u16_words(data: bytes) -> tuple[int, ...]:
    return struct.unpack(f">{len(data) // 2}h", data)


def command_table() -> bytes:
    """'X' reply: the facts give only its size (181 = letter + 60 entries of 3 bytes); each entry is
    (command, send size, read size) as KNI's ``load_tbl`` lists them, unused entries zero."""
    entries = b"".join(bytes((c, s, r)) for c, (s, r) in sorted(SIZES.items()))
    return reply(ord("X"), entries)


def take_request(buf: bytearray, address: int) -> tuple[bytes | None, int]:
    """Remove and return the next valid request frame for ``address`` from ``buf`` (``None``: more bytes
    are needed), and how many bad frames were dropped on the way."""
    bad = 0
    while buf:
        if buf[0] != START:
            del buf[0]
            continue
        if len(buf) < 3:
            return None, bad
        n = buf[2]
        if n == 0 or n > 75:
            bad += 1
            del buf[0]
            continue
        if len(buf) < n + 5:
            # a corrupted length byte must not swallow the host's next (retried) request
            k = _later_request(buf)
            if k is None:
                return None, bad
            bad += 1
            del buf[:k]
            continue
        frame = bytes(buf[: n + 5])
        try:
            address_of, _ = parse_request(frame)
        except ProtocolError:
            bad += 1
            del buf[0]
            continue
        del buf[: n + 5]
        if address_of != address:
            continue
        return frame, bad
    return None, bad


def _later_request(buf: bytearray) -> int | None:
    """Offset of a complete valid request after position 0, if the buffer holds one."""
    k = buf.find(START, 1)
    while k != -1:
        if k + 3 <= len(buf):
            n = buf[k + 2]
            if 0 < n <= 75 and k + n + 5 <= len(buf):
                try:
                    parse_request(bytes(buf[k : k + n + 5]))
                    return k
                except ProtocolError:
                    pass
        k = buf.find(START, k + 1)
    return None
