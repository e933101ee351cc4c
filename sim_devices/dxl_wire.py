"""The servo's side of Dynamixel Protocol 2.0: packet framing, byte stuffing and CRC-16/BUYPASS.

Written from the reference facts (robot-facts 4.1, the ROBOTIS e-manual ``protocol2.md``), not from
the driver's protocol module, so that a byte-level mistake on one side of the wire shows in the tests.
Packets: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H``; status INST = 0x55 + ERR.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.base import ProtocolError

HEADER = b"\xff\xff\xfd\x00"
BROADCAST = 0xFE
LAST_ID = 252
LONGEST_PACKET = 1024  # the SDK's packet buffer

PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT, CLEAR = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10
STATUS = 0x55
SYNC_READ, SYNC_WRITE, FAST_SYNC_READ, BULK_READ, BULK_WRITE, FAST_BULK_READ = 0x82, 0x83, 0x8A, 0x92, 0x93, 0x9A

# ERR byte: bit 7 alert, low bits the error number
RESULT_FAIL, BAD_INSTRUCTION, CRC_ERROR, DATA_RANGE, DATA_LENGTH, DATA_LIMIT, ACCESS = 1, 2, 3, 4, 5, 6, 7
ALERT = 0x80


def _crc_bytewise(byte: int) -> int:
    """CRC-16/BUYPASS of one byte from a zero register, bit by bit (poly 0x8005, MSB first)."""
    crc = byte << 8
    for _ in range(8):
        crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


_CRC_TABLE = tuple(_crc_bytewise(b) for b in range(256))


def crc16_buypass(data: bytes, crc: int = 0) -> int:
    """CRC-16/BUYPASS (poly 0x8005, not reflected, init 0, no final XOR): "123456789" -> 0xFEE8."""
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def add_stuffing(body: bytes) -> bytes:
    """After every ``FF FF FD`` in the instruction/parameter field, an extra ``FD``."""
    return bytes(body).replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def remove_stuffing(body: bytes) -> bytes:
    return bytes(body).replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def packet(dxl_id: int, body: bytes) -> bytes:
    """A complete packet around ``body`` (instruction + parameters, or 0x55 + ERR + parameters)."""
    stuffed = add_stuffing(body)
    n = len(stuffed) + 2
    head = HEADER + bytes((dxl_id, n & 0xFF, n >> 8))
    crc = crc16_buypass(head + stuffed)
    return head + stuffed + bytes((crc & 0xFF, crc >> 8))


def status_packet(dxl_id: int, err: int, params: bytes = b"") -> bytes:
    return packet(dxl_id, bytes((STATUS, err)) + bytes(params))


@dataclass(frozen=True, slots=True)
class Instruction:
    dxl_id: int
    code: int
    params: bytes


def parse_instruction(frame: bytes) -> Instruction:
    """One complete packet from :func:`next_packet`; ``ProtocolError`` mentions "CRC" on a CRC mismatch."""
    if len(frame) < 10 or frame[:4] != HEADER:
        raise ProtocolError("not a Protocol 2.0 packet")
    n = frame[5] | frame[6] << 8
    if len(frame) != n + 7:
        raise ProtocolError("Protocol 2.0 packet length mismatch")
    crc = crc16_buypass(frame[:-2])
    if crc != (frame[-2] | frame[-1] << 8):
        raise ProtocolError("Protocol 2.0 CRC mismatch")
    body = remove_stuffing(frame[7:-2])
    return Instruction(frame[4], body[0], body[1:])


def next_packet(buf: bytearray) -> tuple[bytes | None, int]:
    """(complete packet or None, bytes to drop from the front of ``buf``).

    A header is ``FF FF FD`` not followed by ``FD`` (that would be stuffing) and then ``00``; bytes
    before it are dropped, an impossible length drops one byte, ``(None, n)`` waits for more bytes.
    """
    k = buf.find(b"\xff\xff\xfd")
    while k != -1 and k + 3 < len(buf) and buf[k + 3] == 0xFD:
        k = buf.find(b"\xff\xff\xfd", k + 1)
    if k == -1:
        tail = 2 if buf.endswith(b"\xff\xff") else 1 if buf.endswith(b"\xff") else 0
        return None, len(buf) - tail
    if len(buf) < k + 7:
        return None, k
    n = buf[k + 5] | buf[k + 6] << 8
    if buf[k + 3] != 0 or n < 3 or n + 7 > LONGEST_PACKET:
        return None, k + 1
    if len(buf) < k + 7 + n:
        return None, k
    return bytes(buf[k : k + 7 + n]), k + 7 + n


@dataclass(frozen=True, slots=True)
class Status:
    """A status packet to send; ``raw`` holds a packet built whole (FAST_SYNC_READ)."""

    dxl_id: int
    error: int
    params: bytes = b""
    raw: bytes | None = None

    def wire(self) -> bytes:
        return self.raw if self.raw is not None else status_packet(self.dxl_id, self.error, self.params)


def fast_status_packet(parts: list[tuple[int, int, bytes]]) -> bytes:
    """FAST_SYNC_READ answer (e-manual): ``FF FF FD 00 FE LEN 55`` then per servo ``ERR ID data`` and a CRC,
    the last CRC being the packet's; each inner CRC covers the packet up to it. Not stuffed: the
    SDK reads the fast packet without removing stuffing."""
    n = 1 + sum(2 + len(d) for _, _, d in parts) + 2 * len(parts)
    out = bytearray(HEADER + bytes((BROADCAST, n & 0xFF, n >> 8, STATUS)))
    for dxl_id, err, data in parts:
        out += bytes((err, dxl_id)) + data
        crc = crc16_buypass(bytes(out))
        out += bytes((crc & 0xFF, crc >> 8))
    return bytes(out)
