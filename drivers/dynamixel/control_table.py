"""The XM430-W350 control table (Protocol 2.0): addresses, sizes, access, ranges and defaults.

Shared by the driver (addresses, unit conversions) and the emulated servo (the whole table). EEPROM
fields can be written only while Torque Enable is 0. Ranges are those of the e-manual; ``None`` as a
default means "computed by the device" (read-only state such as Present Position).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Field:
    name: str
    addr: int
    size: int
    writable: bool
    eeprom: bool
    default: int | None
    lo: int = 0
    hi: int = 0
    signed: bool = False


def _f(name, addr, size, writable, eeprom, default, lo=0, hi=0, signed=False) -> Field:
    return Field(name, addr, size, writable, eeprom, default, lo, hi, signed)


XM430_W350_MODEL = 1020
TABLE_SIZE = 256

XM430_FIELDS: tuple[Field, ...] = (
    # EEPROM
    _f("model_number", 0, 2, False, True, XM430_W350_MODEL),
    _f("model_information", 2, 4, False, True, 0),
    _f("firmware_version", 6, 1, False, True, 46),
    _f("id", 7, 1, True, True, 1, 0, 252),
    _f("baud_rate", 8, 1, True, True, 1, 0, 7),
    _f("return_delay_time", 9, 1, True, True, 250, 0, 254),
    _f("drive_mode", 10, 1, True, True, 0, 0, 13),
    _f("operating_mode", 11, 1, True, True, 3, 0, 16),
    _f("secondary_id", 12, 1, True, True, 255, 0, 255),
    _f("protocol_type", 13, 1, True, True, 2, 1, 2),
    _f("homing_offset", 20, 4, True, True, 0, -1044479, 1044479, True),
    _f("moving_threshold", 24, 4, True, True, 10, 0, 1023),
    _f("temperature_limit", 31, 1, True, True, 80, 0, 100),
    _f("max_voltage_limit", 32, 2, True, True, 160, 60, 160),
    _f("min_voltage_limit", 34, 2, True, True, 95, 60, 160),
    _f("pwm_limit", 36, 2, True, True, 885, 0, 885),
    _f("current_limit", 38, 2, True, True, 1193, 0, 1193),
    _f("acceleration_limit", 40, 4, True, True, 32767, 0, 32767),
    _f("velocity_limit", 44, 4, True, True, 350, 0, 1023),
    _f("max_position_limit", 48, 4, True, True, 4095, 0, 4095),
    _f("min_position_limit", 52, 4, True, True, 0, 0, 4095),
    _f("shutdown", 63, 1, True, True, 52, 0, 255),
    # RAM
    _f("torque_enable", 64, 1, True, False, 0, 0, 1),
    _f("led", 65, 1, True, False, 0, 0, 1),
    _f("status_return_level", 68, 1, True, False, 2, 0, 2),
    _f("registered_instruction", 69, 1, False, False, 0),
    _f("hardware_error_status", 70, 1, False, False, 0),
    _f("velocity_i_gain", 76, 2, True, False, 1920, 0, 16383),
    _f("velocity_p_gain", 78, 2, True, False, 100, 0, 16383),
    _f("position_d_gain", 80, 2, True, False, 0, 0, 16383),
    _f("position_i_gain", 82, 2, True, False, 0, 0, 16383),
    _f("position_p_gain", 84, 2, True, False, 800, 0, 16383),
    _f("feedforward_2nd_gain", 88, 2, True, False, 0, 0, 16383),
    _f("feedforward_1st_gain", 90, 2, True, False, 0, 0, 16383),
    _f("bus_watchdog", 98, 1, True, False, 0, 0, 127),
    _f("goal_pwm", 100, 2, True, False, 0, -885, 885, True),
    _f("goal_current", 102, 2, True, False, 0, -1193, 1193, True),
    _f("goal_velocity", 104, 4, True, False, 0, -1023, 1023, True),
    _f("profile_acceleration", 108, 4, True, False, 0, 0, 32767),
    _f("profile_velocity", 112, 4, True, False, 0, 0, 32767),
    _f("goal_position", 116, 4, True, False, None, -1048575, 1048575, True),
    _f("realtime_tick", 120, 2, False, False, None),
    _f("moving", 122, 1, False, False, None),
    _f("moving_status", 123, 1, False, False, None),
    _f("present_pwm", 124, 2, False, False, None, signed=True),
    _f("present_current", 126, 2, False, False, None, signed=True),
    _f("present_velocity", 128, 4, False, False, None, signed=True),
    _f("present_position", 132, 4, False, False, None, signed=True),
    _f("velocity_trajectory", 136, 4, False, False, None, signed=True),
    _f("position_trajectory", 140, 4, False, False, None, signed=True),
    _f("present_input_voltage", 144, 2, False, False, None),
    _f("present_temperature", 146, 1, False, False, None),
)
FIELDS_BY_NAME = {f.name: f for f in XM430_FIELDS}
FIELDS_BY_ADDR = {f.addr: f for f in XM430_FIELDS}

ADDR_ID = 7
ADDR_BAUD_RATE = 8
ADDR_RETURN_DELAY_TIME = 9
ADDR_OPERATING_MODE = 11
ADDR_MAX_POSITION_LIMIT = 48
ADDR_MIN_POSITION_LIMIT = 52
ADDR_TORQUE_ENABLE = 64
ADDR_STATUS_RETURN_LEVEL = 68
ADDR_HARDWARE_ERROR_STATUS = 70
ADDR_PROFILE_VELOCITY = 112
ADDR_GOAL_POSITION = 116
ADDR_MOVING = 122
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
ADDR_PRESENT_CURRENT = 126
ADDR_PRESENT_INPUT_VOLTAGE = 144
ADDR_PRESENT_TEMPERATURE = 146
HEALTH_BLOCK = (ADDR_PRESENT_CURRENT, ADDR_PRESENT_TEMPERATURE + 1 - ADDR_PRESENT_CURRENT)  # 126..146 in one read

OPERATING_MODES = frozenset({0, 1, 3, 4, 5, 16})
POSITION_MODE = 3
BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}

# units
PULSES_PER_REV = 4096
DEG_PER_PULSE = 360.0 / PULSES_PER_REV  # 0.088 deg
CENTRE_PULSE = 2048
RPM_PER_VELOCITY_UNIT = 0.229
DEG_S_PER_VELOCITY_UNIT = RPM_PER_VELOCITY_UNIT * 6.0  # 1.374 deg/s
RETURN_DELAY_UNIT_S = 2e-6
CURRENT_UNIT_A = 2.69e-3
VOLTAGE_UNIT_V = 0.1

# Hardware Error Status bits
HW_INPUT_VOLTAGE = 0x01
HW_OVERHEATING = 0x04
HW_ENCODER = 0x08
HW_ELECTRICAL_SHOCK = 0x10
HW_OVERLOAD = 0x20
HW_ERROR_NAMES = {HW_INPUT_VOLTAGE: "input voltage", HW_OVERHEATING: "overheating", HW_ENCODER: "motor encoder",
                  HW_ELECTRICAL_SHOCK: "electrical shock", HW_OVERLOAD: "overload"}


def describe_hardware_error(bits: int) -> str:
    if bits < 0:
        return "alert (code not read yet)"
    names = [n for b, n in HW_ERROR_NAMES.items() if bits & b]
    return ", ".join(names) or "none"


def field_at(addr: int) -> Field | None:
    return FIELDS_BY_ADDR.get(addr)


def default_table(model_number: int = XM430_W350_MODEL, firmware_version: int = 46) -> bytearray:
    """A fresh control table (all bytes of undefined addresses are 0)."""
    t = bytearray(TABLE_SIZE)
    for f in XM430_FIELDS:
        if f.default is not None:
            put(t, f, f.default)
    put(t, FIELDS_BY_NAME["model_number"], model_number)
    put(t, FIELDS_BY_NAME["firmware_version"], firmware_version)
    return t


def put(table: bytearray, f: Field, value: int) -> None:
    table[f.addr : f.addr + f.size] = int(value).to_bytes(f.size, "little", signed=f.signed and value < 0)


def get(table: bytes | bytearray, f: Field) -> int:
    return int.from_bytes(table[f.addr : f.addr + f.size], "little", signed=f.signed)


def velocity_units_to_deg_s(units: int) -> float:
    return units * DEG_S_PER_VELOCITY_UNIT


def deg_s_to_velocity_units(deg_s: float) -> int:
    return round(abs(deg_s) / DEG_S_PER_VELOCITY_UNIT)
