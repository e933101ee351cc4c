"""The iCub-style motor-control protocol on CAN (MC4/BLL generation): identifiers and frame payloads.

More in ``docs/modules.md`` (section ``drivers.can_joints.codec``).
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from drivers.base import ProtocolError

HOST_ADDRESS = 0
MAX_ADDRESS = 15
MAX_STANDARD_ID = 0x7FF
MAX_DATA_LEN = 8

CLASS_POLLING_MC = 0x0
CLASS_PERIODIC_MC = 0x1
CLASS_POLLING_ANALOG = 0x2
CLASS_PERIODIC_ANALOG = 0x3
CLASS_BOOTLOADER = 0x7

ODD_AXIS_BIT = 0x80


class Command(enum.IntEnum):
    """Class-0 motor-control command numbers (the 7 low bits of ``data[0]``)."""

    GET_CONTROL_MODE = 7
    MOTION_DONE = 8
    SET_CONTROL_MODE = 9
    GET_ENCODER_POSITION = 20
    GET_DESIRED_POSITION = 22
    POSITION_MOVE = 27
    STOP_TRAJECTORY = 46
    SET_COMMAND_POSITION = 62
    SET_MIN_POSITION = 64
    GET_MIN_POSITION = 65
    SET_MAX_POSITION = 66
    GET_MAX_POSITION = 67
    SET_MAX_VELOCITY = 68
    GET_MAX_VELOCITY = 69
    SET_BCAST_POLICY = 73
    GET_FIRMWARE_VERSION = 91


class PeriodicType(enum.IntEnum):
    """Class-1 message types (the low 4 bits of the identifier)."""

    POSITION = 1
    PID_VAL = 2
    STATUS = 3
    CURRENT = 4
    OVERFLOW = 5
    PRINT = 6
    VELOCITY = 7
    PID_ERROR = 8
    MOTOR_POSITION = 10
    MOTOR_SPEED = 11
    ADDITIONAL_STATUS = 12


class ControlMode(enum.IntEnum):
    """Control-mode byte values of SET/GET_CONTROL_MODE."""

    IDLE = 0x00
    POSITION = 0x01
    VELOCITY = 0x02
    TORQUE = 0x03
    IMPEDANCE_POS = 0x04
    IMPEDANCE_VEL = 0x05
    CURRENT = 0x06
    MIXED = 0x07
    DIRECT = 0x08
    FORCE_IDLE = 0x09
    OPENLOOP = 0x50
    CALIBRATION = 0x60
    HW_FAULT = 0xA0
    NOT_CONFIGURED = 0xB0
    CONFIGURED = 0xB1
    UNKNOWN = 0xFF


def bcast_bit(msg_type: PeriodicType | int) -> int:
    """The SET_BCAST_POLICY mask bit that enables periodic message ``msg_type``."""
    return 1 << (int(msg_type) - 1)


BCAST_POSITION = bcast_bit(PeriodicType.POSITION)

# Argument layouts after data[0] (struct codes, little-endian). Requests from the host ...
REQUEST_LAYOUT: dict[Command, str] = {
    Command.GET_CONTROL_MODE: "",
    Command.MOTION_DONE: "",
    Command.SET_CONTROL_MODE: "B",
    Command.GET_ENCODER_POSITION: "",
    Command.GET_DESIRED_POSITION: "",
    Command.POSITION_MOVE: "ih",  # target [ticks], reference speed [10 ticks/s]
    Command.STOP_TRAJECTORY: "",
    Command.SET_COMMAND_POSITION: "i",  # position-direct set point [ticks]
    Command.SET_MIN_POSITION: "i",
    Command.GET_MIN_POSITION: "",
    Command.SET_MAX_POSITION: "i",
    Command.GET_MAX_POSITION: "",
    Command.SET_MAX_VELOCITY: "h",  # [10 ticks/s]
    Command.GET_MAX_VELOCITY: "",
    Command.SET_BCAST_POLICY: "i",
    Command.GET_FIRMWARE_VERSION: "",
}
# ... and the replies of the commands that have one.
REPLY_LAYOUT: dict[Command, str] = {
    Command.GET_CONTROL_MODE: "B",
    Command.MOTION_DONE: "h",  # 1 = done
    Command.GET_ENCODER_POSITION: "ih",  # position [ticks], speed [ticks/ms]
    Command.GET_DESIRED_POSITION: "i",
    Command.GET_MIN_POSITION: "i",
    Command.GET_MAX_POSITION: "i",
    Command.GET_MAX_VELOCITY: "h",
    Command.GET_FIRMWARE_VERSION: "BBB",  # board type, major, minor
}

_STRUCTS: dict[str, struct.Struct] = {
    fmt: struct.Struct("<" + fmt) for fmt in set(REQUEST_LAYOUT.values()) | set(REPLY_LAYOUT.values()) | {"ii"}
}
_POSITION = struct.Struct("<ii")


def expects_reply(command: Command | int) -> bool:
    return command in REPLY_LAYOUT


@dataclass(frozen=True, slots=True)
class Frame:
    """A standard CAN data frame as this protocol sees it."""

    arbitration_id: int
    data: bytes

    def __post_init__(self) -> None:
        if not isinstance(self.arbitration_id, int) or not 0 <= self.arbitration_id <= MAX_STANDARD_ID:
            raise ProtocolError(f"CAN id {self.arbitration_id!r} is not a standard 11-bit identifier")
        if not isinstance(self.data, bytes):
            raise ProtocolError(f"frame data must be bytes, got {type(self.data).__name__}")
        if len(self.data) > MAX_DATA_LEN:
            raise ProtocolError(f"CAN frame carries {len(self.data)} bytes (at most 8)")


@dataclass(frozen=True, slots=True)
class CanId:
    """The three fields of an identifier: class, sender address, recipient address or message type."""

    msg_class: int
    sender: int
    dest: int


@dataclass(frozen=True, slots=True)
class PositionBroadcast:
    """Class 1 type POSITION: the encoder ticks of both joints of ``address``."""

    address: int
    ticks: tuple[int, int]


@dataclass(frozen=True, slots=True)
class PeriodicMessage:
    """Any other class-1 message, kept raw (status, currents, ...)."""

    address: int
    msg_type: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class PollingRequest:
    """A class-0 command from the host to joint ``axis`` of board ``address``."""

    address: int
    axis: int
    command: Command
    args: tuple[int, ...] = ()
    sender: int = HOST_ADDRESS


@dataclass(frozen=True, slots=True)
class PollingReply:
    """A board's answer to a polling request; ``command``/``axis`` echo the request's ``data[0]``."""

    address: int
    axis: int
    command: Command
    args: tuple[int, ...] = ()
    recipient: int = HOST_ADDRESS


Message = PositionBroadcast | PeriodicMessage | PollingRequest | PollingReply


# ---------------------------------------------------------------------------------------------
# identifiers


def _check_nibble(value: object, what: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= 0xF:
        raise ProtocolError(f"{what} must be an integer 0..15, got {value!r}")
    return value


def encode_id(msg_class: int, sender: int, dest: int) -> int:
    if not isinstance(msg_class, int) or isinstance(msg_class, bool) or not 0 <= msg_class <= 7:
        raise ProtocolError(f"message class must be 0..7, got {msg_class!r}")
    return (msg_class << 8) | (_check_nibble(sender, "sender address") << 4) | _check_nibble(dest, "recipient")


def decode_id(arbitration_id: int) -> CanId:
    if not isinstance(arbitration_id, int) or not 0 <= arbitration_id <= MAX_STANDARD_ID:
        raise ProtocolError(f"CAN id {arbitration_id!r} is not a standard 11-bit identifier")
    return CanId((arbitration_id >> 8) & 0x7, (arbitration_id >> 4) & 0xF, arbitration_id & 0xF)


# ---------------------------------------------------------------------------------------------
# encoding


def _pack(fmt: str, args: object, what: str) -> bytes:
    if not isinstance(args, (tuple, list)):
        raise ProtocolError(f"{what}: arguments must be a tuple of integers, got {args!r}")
    if len(args) != len(fmt):
        raise ProtocolError(f"{what} takes {len(fmt)} argument(s), got {len(args)}")
    for a in args:
        if not isinstance(a, int) or isinstance(a, bool):
            raise ProtocolError(f"{what}: arguments must be integers, got {a!r}")
    try:
        return _STRUCTS[fmt].pack(*args)
    except struct.error as exc:
        raise ProtocolError(f"{what}: argument out of range ({exc})") from None


def _first_byte(command: Command | int, axis: int) -> int:
    try:
        cmd = Command(command)
    except ValueError:
        raise ProtocolError(f"unknown motor-control command {command!r}") from None
    if not isinstance(axis, int) or isinstance(axis, bool) or axis not in (0, 1):
        raise ProtocolError(f"axis must be 0 or 1, got {axis!r}")
    return int(cmd) | (ODD_AXIS_BIT if axis else 0)


def _board_address(address: object, host: int) -> int:
    addr = _check_nibble(address, "board address")
    if addr == host:
        raise ProtocolError(f"board address {addr} is the host's address")
    return addr


def encode_request(req: PollingRequest) -> Frame:
    host = _check_nibble(req.sender, "host address")
    addr = _board_address(req.address, host)
    first = _first_byte(req.command, req.axis)
    cmd = Command(req.command)
    payload = _pack(REQUEST_LAYOUT[cmd], req.args, cmd.name)
    return Frame(encode_id(CLASS_POLLING_MC, host, addr), bytes([first]) + payload)


def encode_reply(rep: PollingReply) -> Frame:
    host = _check_nibble(rep.recipient, "host address")
    addr = _board_address(rep.address, host)
    first = _first_byte(rep.command, rep.axis)
    cmd = Command(rep.command)
    if cmd not in REPLY_LAYOUT:
        raise ProtocolError(f"{cmd.name} has no reply")
    payload = _pack(REPLY_LAYOUT[cmd], rep.args, f"{cmd.name} reply")
    return Frame(encode_id(CLASS_POLLING_MC, addr, host), bytes([first]) + payload)


def encode_position_broadcast(msg: PositionBroadcast) -> Frame:
    addr = _check_nibble(msg.address, "board address")
    payload = _pack("ii", msg.ticks, "POSITION broadcast")
    return Frame(encode_id(CLASS_PERIODIC_MC, addr, PeriodicType.POSITION), payload)


def encode_periodic(msg: PeriodicMessage) -> Frame:
    addr = _check_nibble(msg.address, "board address")
    mtype = _check_nibble(msg.msg_type, "message type")
    if not isinstance(msg.payload, (bytes, bytearray)):
        raise ProtocolError(f"periodic payload must be bytes, got {type(msg.payload).__name__}")
    if mtype == PeriodicType.POSITION:
        return encode_position_broadcast(PositionBroadcast(addr, decode_position_payload(msg.payload)))
    return Frame(encode_id(CLASS_PERIODIC_MC, addr, mtype), bytes(msg.payload))


def encode(msg: Message) -> Frame:
    """Encode any message dataclass of this module."""
    if isinstance(msg, PositionBroadcast):
        return encode_position_broadcast(msg)
    if isinstance(msg, PollingRequest):
        return encode_request(msg)
    if isinstance(msg, PollingReply):
        return encode_reply(msg)
    if isinstance(msg, PeriodicMessage):
        return encode_periodic(msg)
    raise ProtocolError(f"not a motor-control message: {type(msg).__name__}")


# ---------------------------------------------------------------------------------------------
# decoding


def position_payload(ticks_axis0: int, ticks_axis1: int) -> bytes:
    """The 8 data bytes of a POSITION broadcast (the emulator's per-cycle fast path)."""
    try:
        return _POSITION.pack(ticks_axis0, ticks_axis1)
    except struct.error as exc:
        raise ProtocolError(f"POSITION broadcast: position out of int32 range ({exc})") from None


def decode_position_payload(data: bytes) -> tuple[int, int]:
    if len(data) != 8:
        raise ProtocolError(f"POSITION broadcast needs 8 data bytes, got {len(data)}")
    return _POSITION.unpack(data)


def _unpack(fmt: str, data: bytes, what: str) -> tuple[int, ...]:
    s = _STRUCTS[fmt]
    if len(data) != s.size:
        raise ProtocolError(f"{what} needs {1 + s.size} data bytes, got {1 + len(data)}")
    return s.unpack(data)


def decode_frame(arbitration_id: int, data: bytes, *, host_address: int = HOST_ADDRESS) -> Message:
    """Decode one standard data frame of the motor-control classes (0 and 1)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"frame data must be bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) > MAX_DATA_LEN:
        raise ProtocolError(f"CAN frame carries {len(data)} bytes (at most 8)")
    cid = decode_id(arbitration_id)
    if cid.msg_class == CLASS_PERIODIC_MC:
        if cid.dest == PeriodicType.POSITION:
            return PositionBroadcast(cid.sender, decode_position_payload(data))
        return PeriodicMessage(cid.sender, cid.dest, data)
    if cid.msg_class != CLASS_POLLING_MC:
        raise ProtocolError(f"CAN id 0x{arbitration_id:03X}: class {cid.msg_class} is not motor control")
    if not data:
        raise ProtocolError(f"CAN id 0x{arbitration_id:03X}: polling frame without a command byte")
    command_number = data[0] & 0x7F
    try:
        cmd = Command(command_number)
    except ValueError:
        raise ProtocolError(f"CAN id 0x{arbitration_id:03X}: unknown command {command_number}") from None
    axis = 1 if data[0] & ODD_AXIS_BIT else 0
    if cid.sender == host_address and cid.dest != host_address:
        args = _unpack(REQUEST_LAYOUT[cmd], data[1:], cmd.name)
        return PollingRequest(cid.dest, axis, cmd, args, sender=cid.sender)
    if cid.dest == host_address and cid.sender != host_address:
        if cmd not in REPLY_LAYOUT:
            raise ProtocolError(f"CAN id 0x{arbitration_id:03X}: {cmd.name} has no reply")
        args = _unpack(REPLY_LAYOUT[cmd], data[1:], f"{cmd.name} reply")
        return PollingReply(cid.sender, axis, cmd, args, recipient=cid.dest)
    raise ProtocolError(
        f"CAN id 0x{arbitration_id:03X}: polling frame neither from nor to the host (address {host_address})"
    )


# ---------------------------------------------------------------------------------------------
# bus load


def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bit_length(arbitration_id: int, data: bytes, *, stuffing: bool = True) -> int:
    """Bits a standard data frame occupies on the wire, bit stuffing and interframe space included.

    Used to pace a saturated bus: at 1 Mbit/s an 8-byte frame takes 111 bits unstuffed (about 9,000
    frames/s) and up to about 130 with worst-case stuffing.
    """
    frame = Frame(arbitration_id, bytes(data))
    dlc = len(frame.data)
    bits = [0]  # SOF
    bits += [(frame.arbitration_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]  # RTR, IDE, r0
    bits += [(dlc >> (3 - i)) & 1 for i in range(4)]
    for byte in frame.data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    n_stuff = 0
    if stuffing:
        run_bit, run_len = bits[0], 1
        for b in bits[1:]:
            if b == run_bit:
                run_len += 1
                if run_len == 5:
                    n_stuff += 1
                    run_bit, run_len = 1 - b, 1  # the stuff bit starts a new run
            else:
                run_bit, run_len = b, 1
    # CRC delimiter, ACK slot + delimiter, 7-bit EOF, 3-bit interframe space
    return len(bits) + n_stuff + 1 + 2 + 7 + 3
