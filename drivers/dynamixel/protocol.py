"""Dynamixel Protocol 2.0 packets: CRC-16/BUYPASS, byte stuffing, instruction and status packets.

Packet layout (little-endian fields)::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | params... | CRC_L CRC_H        (status: INST = 0x55, then ERR)

``LEN`` counts the bytes after the length field (instruction, parameters after stuffing, CRC). In
the instruction + parameter field every ``FF FF FD`` is followed by an extra ``FD``; the CRC covers
the stuffed packet from the first ``FF``. The driver's traffic goes through dynamixel-sdk; this codec
is what the emulated servos and the tests use, and it follows the same rules byte for byte. Malformed
input raises :class:`drivers.base.ProtocolError` only.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.base import ProtocolError

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 252

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REG_WRITE = 0x04
INST_ACTION = 0x05
INST_FACTORY_RESET = 0x06
INST_REBOOT = 0x08
INST_CLEAR = 0x10
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INST_FAST_SYNC_READ = 0x8A
INST_BULK_READ = 0x92
INST_BULK_WRITE = 0x93

# status ERR field: bit 7 = alert (see Hardware Error Status), bits 0-6 = error number
ERR_NONE = 0
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7
ERRBIT_ALERT = 0x80

ERROR_NAMES = {
    ERR_RESULT_FAIL: "result fail",
    ERR_INSTRUCTION: "instruction error",
    ERR_CRC: "CRC error",
    ERR_DATA_RANGE: "data range error",
    ERR_DATA_LENGTH: "data length error",
    ERR_DATA_LIMIT: "data limit error",
    ERR_ACCESS: "access error",
}

MAX_PACKET_LEN = 1024  # the SDK's RXPACKET_MAX_LEN / TXPACKET_MAX_LEN


def describe_error(err: int) -> str:
    parts = []
    if err & ERRBIT_ALERT:
        parts.append("hardware alert")
    num = err & 0x7F
    if num:
        parts.append(ERROR_NAMES.get(num, f"unknown error {num}"))
    return ", ".join(parts) or "no error"


def crc16_buypass(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/BUYPASS (poly 0x8005, not reflected, init 0, no final XOR): "123456789" -> 0xFEE8."""
    for b in data:
        crc = ((crc << 8) ^ _BUYPASS_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def _make_buypass_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return tuple(table)


_BUYPASS_TABLE = _make_buypass_table()


def stuff(body: bytes) -> bytes:
    """Insert an ``FD`` after every ``FF FF FD`` of the instruction/parameter field."""
    out = bytearray()
    for i, b in enumerate(body):
        out.append(b)
        if b == 0xFD and i >= 2 and body[i - 1] == 0xFF and body[i - 2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the ``FD`` that follows every ``FF FF FD`` (the inverse of :func:`stuff`)."""
    out = bytearray()
    i = 0
    n = len(body)
    while i < n:
        b = body[i]
        out.append(b)
        i += 1
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            if i >= n or body[i] != 0xFD:
                raise ProtocolError("Dynamixel packet: 'FF FF FD' without its stuffing byte")
            i += 1
    return bytes(out)


@dataclass(frozen=True, slots=True)
class InstructionPacket:
    id: int
    instruction: int
    params: bytes = b""


@dataclass(frozen=True, slots=True)
class StatusPacket:
    id: int
    error: int
    params: bytes = b""


def _frame(dxl_id: int, body: bytes) -> bytes:
    stuffed = stuff(body)
    length = len(stuffed) + 2
    if length + 7 > MAX_PACKET_LEN:
        raise ProtocolError(f"Dynamixel packet too long ({length + 7} bytes)")
    head = HEADER + bytes((dxl_id, length & 0xFF, length >> 8))
    pkt = head + stuffed
    crc = crc16_buypass(pkt)
    return pkt + bytes((crc & 0xFF, crc >> 8))


def encode_instruction(pkt: InstructionPacket) -> bytes:
    if not (0 <= pkt.id <= MAX_ID or pkt.id == BROADCAST_ID):
        raise ProtocolError(f"Dynamixel id {pkt.id} is not 0..252 or broadcast")
    if not 0 <= pkt.instruction <= 0xFF or pkt.instruction == INST_STATUS:
        raise ProtocolError(f"Dynamixel instruction 0x{pkt.instruction:02X} is not an instruction")
    return _frame(pkt.id, bytes((pkt.instruction,)) + bytes(pkt.params))


def encode_status(pkt: StatusPacket) -> bytes:
    if not 0 <= pkt.id <= MAX_ID:
        raise ProtocolError(f"Dynamixel status id {pkt.id} is not 0..252")
    if not 0 <= pkt.error <= 0xFF:
        raise ProtocolError(f"Dynamixel error byte {pkt.error} is not a byte")
    return _frame(pkt.id, bytes((INST_STATUS, pkt.error)) + bytes(pkt.params))


def decode_packet(frame: bytes) -> tuple[int, bytes]:
    """Check one complete packet (header, length, CRC) and return (id, unstuffed instruction field)."""
    frame = bytes(frame)
    if len(frame) < 10:
        raise ProtocolError(f"Dynamixel packet too short ({len(frame)} bytes)")
    if frame[:4] != HEADER:
        raise ProtocolError(f"Dynamixel packet header is {frame[:4].hex(' ')}, expected ff ff fd 00")
    length = frame[5] | (frame[6] << 8)
    if length < 3:
        raise ProtocolError(f"Dynamixel packet length field {length} < 3")
    if len(frame) != length + 7:
        raise ProtocolError(f"Dynamixel packet length field says {length + 7} bytes, got {len(frame)}")
    crc = frame[-2] | (frame[-1] << 8)
    want = crc16_buypass(frame[:-2])
    if crc != want:
        raise ProtocolError(f"Dynamixel packet CRC mismatch: got 0x{crc:04X}, computed 0x{want:04X}")
    dxl_id = frame[4]
    if dxl_id > MAX_ID and dxl_id != BROADCAST_ID:
        raise ProtocolError(f"Dynamixel packet id 0x{dxl_id:02X} is reserved")
    return dxl_id, unstuff(frame[7:-2])


def decode_instruction(frame: bytes) -> InstructionPacket:
    dxl_id, body = decode_packet(frame)
    if body[0] == INST_STATUS:
        raise ProtocolError("Dynamixel packet is a status packet, expected an instruction")
    return InstructionPacket(dxl_id, body[0], body[1:])


def decode_status(frame: bytes) -> StatusPacket:
    dxl_id, body = decode_packet(frame)
    if body[0] != INST_STATUS:
        raise ProtocolError(f"Dynamixel packet instruction 0x{body[0]:02X} is not a status (0x55)")
    if len(body) < 2:
        raise ProtocolError("Dynamixel status packet without an error byte")
    if dxl_id == BROADCAST_ID:
        raise ProtocolError("Dynamixel status packet from the broadcast id")
    return StatusPacket(dxl_id, body[1], body[2:])


def find_packet(buf: bytearray) -> tuple[bytes | None, int]:
    """Scan a receive buffer: (complete packet or None, bytes to drop from the front).

    Leading bytes before a header (``FF FF FD 00``) are dropped; a header with an impossible length
    drops one byte (resynchronisation, as the SDK does). ``(None, 0)`` means: wait for more bytes.
    """
    start = buf.find(HEADER[:3])
    while start != -1:
        if start + 3 < len(buf) and buf[start + 3] == 0xFD:  # a stuffed sequence, not a header
            start = buf.find(HEADER[:3], start + 1)
            continue
        break
    if start == -1:
        # keep a possible partial header at the end
        keep = 0
        for k in (2, 1):
            if len(buf) >= k and bytes(buf[-k:]) == HEADER[:k]:
                keep = k
                break
        return None, len(buf) - keep
    if len(buf) < start + 7:
        return None, start
    if buf[start + 3] != 0x00:
        return None, start + 1
    length = buf[start + 5] | (buf[start + 6] << 8)
    if length < 3 or length + 7 > MAX_PACKET_LEN:
        return None, start + 1
    end = start + 7 + length
    if len(buf) < end:
        return None, start
    return bytes(buf[start:end]), end
