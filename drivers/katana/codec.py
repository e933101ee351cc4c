"""Katana serial protocol: framing, CRC-16/ARC, command sizes, and typed request/reply layouts.

The Katana controller speaks a fixed-size request/reply protocol (KNI ``CCplSerialCRC``):

* request: ``01 <address> N payload[N] CRC_hi CRC_lo`` where ``payload[0]`` is the command letter and
  ``N`` its send size; the CRC covers the payload only;
* reply: ``payload[R] CRC_hi CRC_lo`` with no header, ``R`` the command's read size, the first byte the
  command letter in lower case.

Multi-byte values are big-endian signed 16-bit. Everything here is pure (bytes in, bytes or
dataclasses out) and shared by the driver and by the emulated controller. Malformed input of any
kind raises :class:`drivers.base.ProtocolError` and nothing else.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from drivers.base import ProtocolError

START_BYTE = 0x01
DEFAULT_ADDRESS = 24
ERROR_FLAG = 0xC0  # a reply starting with this byte is a firmware error report
N_MOTORS = 6


@dataclass(frozen=True, slots=True)
class CommandSpec:
    code: int
    send_size: int  # payload bytes of the request, command byte included
    read_size: int  # payload bytes of the reply (CRC excluded)
    name: str


_SPECS = (
    CommandSpec(ord("B"), 1, 3, "firmware version"),
    CommandSpec(ord("X"), 1, 181, "command table"),
    CommandSpec(ord("Y"), 1, 84, "identification"),
    CommandSpec(ord("Z"), 1, 1, "echo"),
    CommandSpec(ord("C"), 5, 3, "set motor"),
    CommandSpec(ord("D"), 2, 8, "read motor"),
    CommandSpec(ord("E"), 2, 18, "read sensors"),
    CommandSpec(ord("V"), 3, 13, "motor version"),
    CommandSpec(ord("N"), 3, 13, "all motors"),
    CommandSpec(ord("G"), 14, 2, "load spline segment"),
    CommandSpec(ord("G") + 128, 3, 2, "start spline"),
    CommandSpec(ord("H"), 75, 3, "polynomial move"),
    CommandSpec(ord("A"), 3, 2, "crash limits"),
    CommandSpec(ord("S"), 6, 6, "set/read parameter"),
    CommandSpec(ord("I"), 2, 3, "I"),
    CommandSpec(ord("M"), 5, 4, "modbus word"),
    CommandSpec(ord("T"), 5, 2, "digital inputs"),
)
COMMANDS: dict[int, CommandSpec] = {s.code: s for s in _SPECS}

# 'C' motor command flags
FLAG_OFF = 0
FLAG_CALIBRATE = 4
FLAG_FREEZE = 8
FLAG_ON = 24
FLAG_CLEAR_BUFFER = 32
CALIBRATION_TARGET = 32000  # 'C' 0,4,32000 starts the K4xx self calibration

# 'N' subcommands
N_STATUS = 1
N_POSITIONS = 3

# 'S' subcommands
S_SPEED_LIMITS = 3
S_ACCEL_LIMIT = 4

# motor status flags (TMotStsFlg)
STATUS_OFF = 0
STATUS_CALIBRATING = 4
STATUS_HOLDING = 8  # at the desired position
STATUS_NORMAL = 16  # moving (KNI MSF_NORMOPR)
STATUS_MOVING = 24  # moving (Katana 4D manual)
STATUS_CRASHED = 40
STATUS_INVALID = 128
MOVING_STATUSES = frozenset({STATUS_NORMAL, STATUS_MOVING})


def crc16_arc(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/ARC: poly 0x8005 reflected (0xA001), init 0, no final XOR. "123456789" -> 0xBB3D."""
    crc = 0
    for b in data:
        crc = _ARC_TABLE[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc


def _make_arc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
        table.append(c)
    return tuple(table)


_ARC_TABLE = _make_arc_table()


def spec_for(code: int) -> CommandSpec:
    try:
        return COMMANDS[code]
    except KeyError:
        raise ProtocolError(f"unknown Katana command byte 0x{code:02X}") from None


def reply_letter(code: int) -> int:
    """The first reply byte: the command letter in lower case (bit 5 set)."""
    return code | 0x20


def reply_frame_size(code: int) -> int:
    """Bytes on the wire for the reply to ``code`` (payload + 2 CRC bytes)."""
    return spec_for(code).read_size + 2


def encode_request(payload: bytes, address: int = DEFAULT_ADDRESS) -> bytes:
    """Frame a request payload. The payload length must equal the command's send size."""
    payload = bytes(payload)
    if not payload:
        raise ProtocolError("empty Katana request payload")
    spec = spec_for(payload[0])
    if len(payload) != spec.send_size:
        raise ProtocolError(
            f"Katana '{_show(spec.code)}' request must have {spec.send_size} payload bytes, got {len(payload)}"
        )
    if not 0 <= address <= 255:
        raise ProtocolError(f"Katana address {address} is not a byte")
    crc = crc16_arc(payload)
    return bytes((START_BYTE, address, len(payload))) + payload + bytes((crc >> 8, crc & 0xFF))


def decode_request(frame: bytes) -> tuple[int, bytes]:
    """Parse one complete request frame into (address, payload)."""
    frame = bytes(frame)
    if len(frame) < 6:
        raise ProtocolError(f"Katana request too short ({len(frame)} bytes)")
    if frame[0] != START_BYTE:
        raise ProtocolError(f"Katana request must start with 0x01, got 0x{frame[0]:02X}")
    n = frame[2]
    if len(frame) != n + 5:
        raise ProtocolError(f"Katana request length byte says {n} payload bytes but frame has {len(frame) - 5}")
    payload = frame[3 : 3 + n]
    spec = spec_for(payload[0])
    if n != spec.send_size:
        raise ProtocolError(f"Katana '{_show(spec.code)}' request must have {spec.send_size} payload bytes, got {n}")
    _check_crc(payload, frame[3 + n :], "request")
    return frame[1], payload


def encode_reply(payload: bytes) -> bytes:
    """Frame a reply payload (no header): ``payload CRC_hi CRC_lo``."""
    payload = bytes(payload)
    crc = crc16_arc(payload)
    return payload + bytes((crc >> 8, crc & 0xFF))


def decode_reply(code: int, frame: bytes) -> bytes:
    """Check a reply frame to command ``code`` (size, CRC, letter) and return its payload."""
    spec = spec_for(code)
    frame = bytes(frame)
    if len(frame) != spec.read_size + 2:
        raise ProtocolError(
            f"Katana '{_show(code)}' reply must be {spec.read_size + 2} bytes, got {len(frame)}"
        )
    payload = frame[: spec.read_size]
    _check_crc(payload, frame[spec.read_size :], "reply")
    if payload[0] == ERROR_FLAG:
        raise ProtocolError(f"Katana firmware error flag in reply to '{_show(code)}'")
    if payload[0] != reply_letter(code):
        raise ProtocolError(
            f"Katana reply to '{_show(code)}' starts with 0x{payload[0]:02X}, expected 0x{reply_letter(code):02X}"
        )
    return payload


def _check_crc(payload: bytes, crc_bytes: bytes, what: str) -> None:
    got = (crc_bytes[0] << 8) | crc_bytes[1]
    want = crc16_arc(payload)
    if got != want:
        raise ProtocolError(f"Katana {what} CRC mismatch: got 0x{got:04X}, computed 0x{want:04X}")


def _show(code: int) -> str:
    return chr(code) if 0x20 < code < 0x7F else f"0x{code:02X}"


def _i16(value: int, field: str) -> bytes:
    if not -32768 <= value <= 32767:
        raise ProtocolError(f"{field} {value} does not fit a signed 16-bit value")
    return struct.pack(">h", value)


def _u8(value: int, field: str) -> int:
    if not 0 <= value <= 255:
        raise ProtocolError(f"{field} {value} is not a byte")
    return value


def _need(payload: bytes, code: int) -> bytes:
    """Validate a reply payload handed to a ``decode`` classmethod (length and letter)."""
    payload = bytes(payload)
    spec = spec_for(code)
    if len(payload) != spec.read_size:
        raise ProtocolError(f"Katana '{_show(code)}' reply payload must be {spec.read_size} bytes, got {len(payload)}")
    if payload[0] != reply_letter(code):
        raise ProtocolError(f"Katana '{_show(code)}' reply payload starts with 0x{payload[0]:02X}")
    return payload


# ---------------------------------------------------------------- requests


def req_version() -> bytes:
    return b"B"


def req_identification() -> bytes:
    return b"Y"


def req_echo() -> bytes:
    return b"Z"


def req_set_motor(sid: int, flag: int, position_enc: int) -> bytes:
    """'C': ``sid`` 1..6 sets the target, 0 addresses all motors, sid+128 sets the actual encoder value."""
    return bytes((ord("C"), _u8(sid, "motor id"), _u8(flag, "motor flag"))) + _i16(position_enc, "target encoder")


def req_read_motor(sid: int) -> bytes:
    return bytes((ord("D"), _u8(sid, "motor id")))


def req_motor_version(sid: int) -> bytes:
    return bytes((ord("V"), _u8(sid, "motor id"), 32))


def req_all(sub: int) -> bytes:
    return bytes((ord("N"), _u8(sub, "N subcommand"), 0))


def req_set_param(sid: int, sub: int, b1: int, b2: int = 0, b3: int = 0) -> bytes:
    return bytes(
        (ord("S"), _u8(sid, "motor id"), _u8(sub, "S subcommand"), _u8(b1, "S byte 1"), _u8(b2, "S byte 2"),
         _u8(b3, "S byte 3"))
    )


def req_load_spline(sid: int, target_enc: int, duration_10ms: int, p1: int, p2: int, p3: int, p4: int) -> bytes:
    """'G': one spline segment into motor ``sid``'s move buffer (KNI ``sendSpline``): target, duration in
    10 ms units and the coefficients of ``p1 + p2/64 t + p3/1024 t^2 + p4/32768 t^3`` (t in 10 ms)."""
    words = (target_enc, duration_10ms, p1, p2, p3, p4)
    names = ("target encoder", "spline duration", "p1", "p2", "p3", "p4")
    return bytes((ord("G"), _u8(sid, "motor id"))) + b"".join(_i16(w, n) for w, n in zip(words, names, strict=True))


def req_start_spline(moreflag: int, exactflag: int) -> bytes:
    """'G'+128 (0xC7): start the loaded segments on all motors. moreflag 0 = start, more follow; 1 = last
    (start); 2 = keep loading. exactflag bit 0: hold the target after; bit 1: without the gripper."""
    return bytes((ord("G") + 128, _u8(moreflag, "moreflag"), _u8(exactflag, "exactflag")))


def req_crash_limits(motor: int, enable: bool) -> bytes:
    return bytes((ord("A"), _u8(motor, "motor"), 1 if enable else 0))


# ---------------------------------------------------------------- replies


@dataclass(frozen=True, slots=True)
class FirmwareVersion:
    """'B' reply: master firmware version and revision."""

    version: int
    revision: int

    def encode(self) -> bytes:
        return bytes((ord("b"), _u8(self.version, "version"), _u8(self.revision, "revision")))

    @classmethod
    def decode(cls, payload: bytes) -> FirmwareVersion:
        p = _need(payload, ord("B"))
        return cls(p[1], p[2])


@dataclass(frozen=True, slots=True)
class Identification:
    """'Y' reply: an ASCII identification string (NUL padded to 83 bytes)."""

    text: str

    def encode(self) -> bytes:
        raw = self.text.encode("ascii")
        if len(raw) > 83:
            raise ProtocolError(f"identification string longer than 83 bytes ({len(raw)})")
        return b"y" + raw.ljust(83, b"\x00")

    @classmethod
    def decode(cls, payload: bytes) -> Identification:
        p = _need(payload, ord("Y"))
        raw = p[1:].split(b"\x00", 1)[0]
        try:
            return cls(raw.decode("ascii"))
        except UnicodeDecodeError:
            raise ProtocolError("identification string is not ASCII") from None


@dataclass(frozen=True, slots=True)
class CommandAck:
    """'C' reply: ``ok`` is byte 1 non-zero; byte 2 echoes the motor id."""

    ok: bool
    sid: int

    def encode(self) -> bytes:
        return bytes((ord("c"), 1 if self.ok else 0, _u8(self.sid, "motor id")))

    @classmethod
    def decode(cls, payload: bytes) -> CommandAck:
        p = _need(payload, ord("C"))
        return cls(p[1] != 0, p[2])


@dataclass(frozen=True, slots=True)
class MotorState:
    """'D' reply: status flag, position (encoder), velocity (encoder / 10 ms), PWM (signed byte)."""

    ok: bool
    status: int
    position_enc: int
    velocity_enc: int
    pwm: int

    def encode(self) -> bytes:
        if not -128 <= self.pwm <= 127:
            raise ProtocolError(f"pwm {self.pwm} does not fit a signed byte")
        return (
            bytes((ord("d"), 1 if self.ok else 0, _u8(self.status, "status")))
            + _i16(self.position_enc, "position")
            + _i16(self.velocity_enc, "velocity")
            + struct.pack(">b", self.pwm)
        )

    @classmethod
    def decode(cls, payload: bytes) -> MotorState:
        p = _need(payload, ord("D"))
        pos, vel, pwm = struct.unpack(">hhb", p[3:8])
        return cls(p[1] != 0, p[2], pos, vel, pwm)


@dataclass(frozen=True, slots=True)
class MotorVersion:
    """'V' reply: motor controller firmware and type (0 position, 1 current)."""

    ok: bool
    version: int
    subversion: int
    revision: int
    controller_type: int
    subtype: int

    def encode(self) -> bytes:
        body = bytes(
            (ord("v"), 1 if self.ok else 0, 0, _u8(self.version, "version"), _u8(self.subversion, "subversion"),
             _u8(self.revision, "revision"), _u8(self.controller_type, "controller type"),
             _u8(self.subtype, "subtype"))
        )
        return body.ljust(13, b"\x00")

    @classmethod
    def decode(cls, payload: bytes) -> MotorVersion:
        p = _need(payload, ord("V"))
        return cls(p[1] != 0, p[3], p[4], p[5], p[6], p[7])


@dataclass(frozen=True, slots=True)
class AllStatus:
    """'N' 1 reply: the status flag of motors 1..6."""

    flags: tuple[int, ...]

    def encode(self) -> bytes:
        if len(self.flags) != N_MOTORS:
            raise ProtocolError(f"'N' status needs {N_MOTORS} flags, got {len(self.flags)}")
        return (b"n" + bytes(_u8(f, "status") for f in self.flags)).ljust(13, b"\x00")

    @classmethod
    def decode(cls, payload: bytes) -> AllStatus:
        p = _need(payload, ord("N"))
        return cls(tuple(p[1 : 1 + N_MOTORS]))


@dataclass(frozen=True, slots=True)
class AllPositions:
    """'N' 3 reply: the encoder position of motors 1..6."""

    positions_enc: tuple[int, ...]

    def encode(self) -> bytes:
        if len(self.positions_enc) != N_MOTORS:
            raise ProtocolError(f"'N' positions needs {N_MOTORS} values, got {len(self.positions_enc)}")
        return b"n" + b"".join(_i16(v, "position") for v in self.positions_enc)

    @classmethod
    def decode(cls, payload: bytes) -> AllPositions:
        p = _need(payload, ord("N"))
        return cls(struct.unpack(">6h", p[1:13]))


@dataclass(frozen=True, slots=True)
class ParamReply:
    """'S' reply: byte 1 non-zero = OK, byte 2 the subcommand, bytes 3..5 return values R1..R3."""

    ok: bool
    sub: int
    r1: int
    r2: int
    r3: int

    def encode(self) -> bytes:
        return bytes(
            (ord("s"), 1 if self.ok else 0, _u8(self.sub, "subcommand"), _u8(self.r1, "R1"), _u8(self.r2, "R2"),
             _u8(self.r3, "R3"))
        )

    @classmethod
    def decode(cls, payload: bytes) -> ParamReply:
        p = _need(payload, ord("S"))
        return cls(p[1] != 0, p[2], p[3], p[4], p[5])


@dataclass(frozen=True, slots=True)
class SimpleAck:
    """A reply whose byte 1 (when present) is OK / not OK: 'A', 'G', 'G'+128, 'H', 'E', 'I', 'M', 'T', 'X', 'Z'."""

    code: int
    ok: bool

    def encode(self) -> bytes:
        size = spec_for(self.code).read_size
        body = bytes((reply_letter(self.code),)) + (bytes((1 if self.ok else 0,)) if size > 1 else b"")
        return body.ljust(size, b"\x00")

    @classmethod
    def decode(cls, code: int, payload: bytes) -> SimpleAck:
        p = _need(payload, code)
        return cls(code, len(p) < 2 or p[1] != 0)
