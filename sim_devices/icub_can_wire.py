"""The motor-control boards' side of the iCub CAN protocol (MC4/BLL): identifiers, commands, payloads.

Written from the reference facts (robot-facts 2.1-2.4), not from the driver's codec, so that a
byte-level mistake on one side of the bus shows in the tests. Where the facts give only the host
helper (``_readWord16``: i16, ``_readDWord``: i32, ``_readByte8``: u8), the reply layout follows it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from drivers.base import ProtocolError

PC_ADDRESS = 0
CLASS_POLLING = 0x000
CLASS_PERIODIC = 0x100
ODD_JOINT = 0x80

# SocketCAN error-frame classes (linux/can/error.h), as a real interface reports a bus-off and its restart
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100

# class-0 command numbers (fw-shared iCubCanProto_motorControlMessages.h)
SET_MOTOR_PARAM, GET_MOTOR_PARAM = 1, 2
GET_CONTROL_MODE, MOTION_DONE, SET_CONTROL_MODE = 7, 8, 9
GET_ENCODER_POSITION = 20
SET_DESIRED_POSITION, GET_DESIRED_POSITION = 21, 22
SET_DESIRED_VELOCITY, GET_DESIRED_VELOCITY = 23, 24
POSITION_MOVE, VELOCITY_MOVE = 27, 28
STOP_TRAJECTORY = 46
SET_BOARD_ID, GET_BOARD_ID = 50, 51
GET_PID_ERROR, GET_CALIBRATION_STATUS = 55, 56
GET_ERROR_STATUS, GET_ENCODER_VELOCITY, SET_COMMAND_POSITION = 60, 61, 62
SET_MIN_POSITION, GET_MIN_POSITION, SET_MAX_POSITION, GET_MAX_POSITION = 64, 65, 66, 67
SET_MAX_VELOCITY, GET_MAX_VELOCITY = 68, 69
SET_BCAST_POLICY, SET_VEL_SHIFT = 73, 74
GET_FIRMWARE_VERSION = 91
SET_INTERACTION_MODE, GET_INTERACTION_MODE = 116, 117
SET_PID, GET_PID = 125, 126

# arguments after data[0], little-endian struct codes: requests ...
REQUEST_ARGS: dict[int, str] = {
    SET_MOTOR_PARAM: "Bh", GET_MOTOR_PARAM: "B", GET_CONTROL_MODE: "", MOTION_DONE: "", SET_CONTROL_MODE: "B",
    GET_ENCODER_POSITION: "", GET_DESIRED_POSITION: "", SET_DESIRED_VELOCITY: "h", GET_DESIRED_VELOCITY: "",
    POSITION_MOVE: "ih", VELOCITY_MOVE: "hh", STOP_TRAJECTORY: "", GET_BOARD_ID: "", GET_PID_ERROR: "",
    GET_CALIBRATION_STATUS: "", GET_ERROR_STATUS: "", GET_ENCODER_VELOCITY: "", SET_COMMAND_POSITION: "i",
    SET_MIN_POSITION: "i", GET_MIN_POSITION: "", SET_MAX_POSITION: "i", GET_MAX_POSITION: "",
    SET_MAX_VELOCITY: "h", GET_MAX_VELOCITY: "", SET_BCAST_POLICY: "i", SET_VEL_SHIFT: "h",
    GET_FIRMWARE_VERSION: "", SET_INTERACTION_MODE: "B", GET_INTERACTION_MODE: "", SET_PID: "Bhhh", GET_PID: "B",
}
# ... and the replies (data[0] echoed first)
REPLY_ARGS: dict[int, str] = {
    GET_MOTOR_PARAM: "Bh", GET_CONTROL_MODE: "B", MOTION_DONE: "h", GET_ENCODER_POSITION: "ih",
    GET_DESIRED_POSITION: "i", GET_DESIRED_VELOCITY: "h", GET_BOARD_ID: "B", GET_PID_ERROR: "h",
    GET_CALIBRATION_STATUS: "B", GET_ERROR_STATUS: "h", GET_ENCODER_VELOCITY: "hh", GET_MIN_POSITION: "i",
    GET_MAX_POSITION: "i", GET_MAX_VELOCITY: "h", GET_FIRMWARE_VERSION: "BBB", GET_INTERACTION_MODE: "B",
    GET_PID: "Bhhh",
}

# class-1 message types and their SET_BCAST_POLICY bits (bit type-1)
POSITION, PID_VAL, STATUS, CURRENT, OVERFLOW, PRINT, VELOCITY = 1, 2, 3, 4, 5, 6, 7


def bcast_bit(msg_type: int) -> int:
    return 1 << (msg_type - 1)


# control-mode byte values
IDLE, POSITION_MODE, VELOCITY_MODE, DIRECT_MODE, FORCE_IDLE, HW_FAULT = 0x00, 0x01, 0x02, 0x08, 0x09, 0xA0
KNOWN_MODES = frozenset({0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x50, 0x60})
# STATUS fault bits (byte 0 / 2)
FAULT_UNDERVOLTAGE, FAULT_OVERLOAD, FAULT_EXTERNAL, FAULT_HIGH_CURRENT = 0x01, 0x02, 0x04, 0x08
STATUS_PERIOD_S = 5.0  # BOARDSTATUSTIME: a STATUS goes out on change or every 5 s


@dataclass(frozen=True, slots=True)
class Poll:
    """A class-0 frame: the board it is for, the joint parity, the command and its arguments."""

    sender: int
    board: int
    axis: int
    command: int
    args: tuple[int, ...]


def polling_id(sender: int, dest: int) -> int:
    return CLASS_POLLING | (sender << 4) | dest


def periodic_id(board: int, msg_type: int) -> int:
    return CLASS_PERIODIC | (board << 4) | msg_type


def parse_poll(arbitration_id: int, data: bytes) -> Poll | None:
    """A class-0 request, ``None`` for a frame of another class; ``ProtocolError`` if malformed."""
    if arbitration_id & 0x700 != CLASS_POLLING:
        return None
    if not data:
        raise ProtocolError(f"CAN id 0x{arbitration_id:03X}: polling frame without a command byte")
    cmd = data[0] & 0x7F
    fmt = REQUEST_ARGS.get(cmd)
    if fmt is None:
        raise ProtocolError(f"CAN id 0x{arbitration_id:03X}: command {cmd} not handled by the board")
    size = struct.calcsize("<" + fmt)
    if len(data) - 1 < size:
        raise ProtocolError(f"CAN id 0x{arbitration_id:03X}: command {cmd} needs {1 + size} bytes, got {len(data)}")
    args = struct.unpack_from("<" + fmt, data, 1)
    return Poll((arbitration_id >> 4) & 0xF, arbitration_id & 0xF, 1 if data[0] & ODD_JOINT else 0, cmd, args)


def reply_payload(first_byte: int, values: tuple[int, ...]) -> bytes:
    fmt = REPLY_ARGS[first_byte & 0x7F]
    return bytes((first_byte,)) + struct.pack("<" + fmt, *values)


def position_payload(ticks_a: int, ticks_b: int) -> bytes:
    return struct.pack("<ii", ticks_a, ticks_b)


def status_payload(faults: tuple[int, int], modes: tuple[int, int], can_status: int = 0, board_flags: int = 0,
                   tx_errors: int = 0, rx_errors: int = 0) -> bytes:
    return bytes((faults[0], modes[0], faults[1], modes[1], can_status, board_flags,
                  min(tx_errors, 255), min(rx_errors, 255)))


def velocity_payload(speed: tuple[int, int], accel: tuple[int, int]) -> bytes:
    clip = [max(-32768, min(32767, int(v))) for v in (*speed, *accel)]
    return struct.pack("<hhhh", *clip)
