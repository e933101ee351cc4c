"""The XM430-W350's control table as the servo holds it: every field from address 0 to 661.

From the reference facts (robot-facts 4.3) and, for what they leave out (Backup Ready at 147, Startup
Configuration at 60, Indirect Address/Data 29-56 at 578-661 and the indirect defaults), the ROBOTIS
e-manual ``docs/en/dxl/x/xm430-w350.md``. Written independently of the driver's control table.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Entry:
    name: str
    addr: int
    size: int
    writable: bool
    eeprom: bool
    default: int | None  # None: computed by the servo
    lo: int = 0
    hi: int = 0
    signed: bool = False


MODEL_XM430_W350 = 1020
FIRMWARE = 46
SIZE = 662  # addresses 0..661

_E = Entry
ENTRIES: list[Entry] = [
    _E("model_number", 0, 2, False, True, MODEL_XM430_W350), _E("model_information", 2, 4, False, True, 0),
    _E("firmware_version", 6, 1, False, True, FIRMWARE), _E("id", 7, 1, True, True, 1, 0, 252),
    _E("baud_rate", 8, 1, True, True, 1, 0, 7), _E("return_delay_time", 9, 1, True, True, 250, 0, 254),
    _E("drive_mode", 10, 1, True, True, 0, 0, 13), _E("operating_mode", 11, 1, True, True, 3, 0, 16),
    _E("secondary_id", 12, 1, True, True, 255, 0, 255), _E("protocol_type", 13, 1, True, True, 2, 1, 2),
    _E("homing_offset", 20, 4, True, True, 0, -1044479, 1044479, True),
    _E("moving_threshold", 24, 4, True, True, 10, 0, 1023), _E("temperature_limit", 31, 1, True, True, 80, 0, 100),
    _E("max_voltage_limit", 32, 2, True, True, 160, 60, 160), _E("min_voltage_limit", 34, 2, True, True, 95, 60, 160),
    _E("pwm_limit", 36, 2, True, True, 885, 0, 885), _E("current_limit", 38, 2, True, True, 1193, 0, 1193),
    _E("acceleration_limit", 40, 4, True, True, 32767, 0, 32767),
    _E("velocity_limit", 44, 4, True, True, 350, 0, 1023),
    _E("max_position_limit", 48, 4, True, True, 4095, 0, 4095),
    _E("min_position_limit", 52, 4, True, True, 0, 0, 4095),
    _E("startup_configuration", 60, 1, True, True, 0, 0, 3), _E("shutdown", 63, 1, True, True, 52, 0, 255),
    _E("torque_enable", 64, 1, True, False, 0, 0, 1), _E("led", 65, 1, True, False, 0, 0, 1),
    _E("status_return_level", 68, 1, True, False, 2, 0, 2), _E("registered_instruction", 69, 1, False, False, 0),
    _E("hardware_error_status", 70, 1, False, False, 0),
    _E("velocity_i_gain", 76, 2, True, False, 1920, 0, 16383), _E("velocity_p_gain", 78, 2, True, False, 100, 0, 16383),
    _E("position_d_gain", 80, 2, True, False, 0, 0, 16383), _E("position_i_gain", 82, 2, True, False, 0, 0, 16383),
    _E("position_p_gain", 84, 2, True, False, 800, 0, 16383),
    _E("feedforward_2nd_gain", 88, 2, True, False, 0, 0, 16383),
    _E("feedforward_1st_gain", 90, 2, True, False, 0, 0, 16383), _E("bus_watchdog", 98, 1, True, False, 0, 0, 127),
    _E("goal_pwm", 100, 2, True, False, 0, -885, 885, True),
    _E("goal_current", 102, 2, True, False, 0, -1193, 1193, True),
    _E("goal_velocity", 104, 4, True, False, 0, -1023, 1023, True),
    _E("profile_acceleration", 108, 4, True, False, 0, 0, 32767),
    _E("profile_velocity", 112, 4, True, False, 0, 0, 32767),
    _E("goal_position", 116, 4, True, False, None, -1048575, 1048575, True),
    _E("realtime_tick", 120, 2, False, False, None), _E("moving", 122, 1, False, False, None),
    _E("moving_status", 123, 1, False, False, None), _E("present_pwm", 124, 2, False, False, None, signed=True),
    _E("present_current", 126, 2, False, False, None, signed=True),
    _E("present_velocity", 128, 4, False, False, None, signed=True),
    _E("present_position", 132, 4, False, False, None, signed=True),
    _E("velocity_trajectory", 136, 4, False, False, None, signed=True),
    _E("position_trajectory", 140, 4, False, False, None, signed=True),
    _E("present_input_voltage", 144, 2, False, False, None), _E("present_temperature", 146, 1, False, False, None),
    _E("backup_ready", 147, 1, False, False, 0),
]
# Indirect Address n (2 bytes, 64..661) points Indirect Data n (1 byte) at any address; by default
# they point at the data bytes themselves: 1-28 at 168/224, 29-56 at 578/634.
INDIRECT: list[tuple[int, int]] = [(168 + 2 * k, 224 + k) for k in range(28)] + [
    (578 + 2 * k, 634 + k) for k in range(28)]
for _n, (_a, _d) in enumerate(INDIRECT, start=1):
    ENTRIES.append(_E(f"indirect_address_{_n}", _a, 2, True, False, _d, 64, SIZE - 1))
    ENTRIES.append(_E(f"indirect_data_{_n}", _d, 1, True, False, 0, 0, 255))
BY_NAME = {e.name: e for e in ENTRIES}
BY_ADDR = {e.addr: e for e in ENTRIES}
INDIRECT_DATA = {d: a for a, d in INDIRECT}  # data address -> its address entry

OPERATING_MODES = frozenset({0, 1, 3, 4, 5, 16})
VELOCITY_MODE, POSITION_MODE = 1, 3
BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}
DEG_PER_PULSE = 360.0 / 4096
CENTRE_PULSE = 2048
DEG_S_PER_VELOCITY_UNIT = 0.229 * 6.0  # 0.229 rpm
RETURN_DELAY_UNIT_S = 2e-6
MA_PER_CURRENT_UNIT = 2.69
# Hardware Error Status bits
HW_INPUT_VOLTAGE, HW_OVERHEATING, HW_ENCODER, HW_ELECTRICAL_SHOCK, HW_OVERLOAD = 0x01, 0x04, 0x08, 0x10, 0x20


def fresh_table(model: int = MODEL_XM430_W350, firmware: int = FIRMWARE) -> bytearray:
    t = bytearray(SIZE)
    for e in ENTRIES:
        if e.default is not None:
            store(t, e, e.default)
    store(t, BY_NAME["model_number"], model)
    store(t, BY_NAME["firmware_version"], firmware)
    return t


def store(table: bytearray, e: Entry, value: int) -> None:
    table[e.addr : e.addr + e.size] = int(value).to_bytes(e.size, "little", signed=e.signed and value < 0)


def load(table: bytes | bytearray, e: Entry) -> int:
    return int.from_bytes(table[e.addr : e.addr + e.size], "little", signed=e.signed)
