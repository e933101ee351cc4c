"""The emulated XM430 chain, instruction by instruction (packets in, status packets out; no serial line)."""

from __future__ import annotations

import struct
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dxl_rig import head_bank  # noqa: E402

from drivers.base import ManualClock  # noqa: E402
from drivers.dynamixel import control_table as ct  # noqa: E402
from drivers.dynamixel import protocol as p2  # noqa: E402
from sim_devices import dxl_wire as dw  # noqa: E402
from sim_devices.dxl_servo import DxlServoSpec  # noqa: E402
from sim_devices.dxl_servos import DxlFaults, DxlServoChain  # noqa: E402

NAMES = ("neck_pitch", "neck_roll", "neck_yaw")


def _chain():
    clock = ManualClock()
    bank = head_bank(start_deg=0.0)
    chain = DxlServoChain(bank, clock, [DxlServoSpec(i + 1, n) for i, n in enumerate(NAMES)], step_plant=True)
    return chain, clock, bank


def _process(chain, dxl_id, inst, params=b""):
    """The chain's answers as the driver's protocol module reads them back from the wire."""
    return [(s, p2.decode_status(st.wire())) for s, st in chain.process(dw.Instruction(dxl_id, inst, params))]


def _one(chain, dxl_id, inst, params=b""):
    out = _process(chain, dxl_id, inst, params)
    assert len(out) <= 1
    return out[0][1] if out else None


def _wait_booted(chain, dxl_id, limit_s: float = 3.0) -> None:
    deadline = time.monotonic() + limit_s
    while _one(chain, dxl_id, p2.INST_PING) is None:
        assert time.monotonic() < deadline, f"servo {dxl_id} did not come back from its reboot"
        time.sleep(0.02)


def _write(chain, dxl_id, addr, data: bytes):
    return _one(chain, dxl_id, p2.INST_WRITE, struct.pack("<H", addr) + data)


def _read(chain, dxl_id, addr, size):
    return _one(chain, dxl_id, p2.INST_READ, struct.pack("<HH", addr, size))


def test_ping_and_control_table_defaults() -> None:
    chain, _, _ = _chain()
    st = _one(chain, 2, p2.INST_PING)
    assert st == p2.StatusPacket(2, 0, struct.pack("<HB", ct.XM430_W350_MODEL, 46))
    assert _one(chain, 9, p2.INST_PING) is None  # no such servo
    broadcast = _process(chain, p2.BROADCAST_ID, p2.INST_PING)
    assert [s.id for _, s in broadcast] == [1, 2, 3]
    assert _read(chain, 1, ct.ADDR_RETURN_DELAY_TIME, 1).params == bytes((250,))
    assert _read(chain, 1, ct.ADDR_OPERATING_MODE, 1).params == bytes((3,))
    assert _read(chain, 1, ct.ADDR_PRESENT_POSITION, 4).params == struct.pack("<i", 2048)
    assert _read(chain, 1, 44, 4).params == struct.pack("<I", 350)  # velocity limit


def test_status_error_numbers() -> None:
    chain, _, _ = _chain()
    assert _write(chain, 1, ct.ADDR_TORQUE_ENABLE, b"\x01").error == 0
    # EEPROM while torque is on
    assert _write(chain, 1, ct.ADDR_RETURN_DELAY_TIME, b"\x00").error == p2.ERR_ACCESS
    # read-only field
    assert _write(chain, 1, ct.ADDR_PRESENT_POSITION, struct.pack("<i", 0)).error == p2.ERR_ACCESS
    # undefined address
    assert _write(chain, 1, 14, b"\x00").error == p2.ERR_ACCESS
    # half a field
    assert _write(chain, 1, ct.ADDR_GOAL_POSITION, b"\x00\x08").error == p2.ERR_DATA_LENGTH
    # out of the field's range
    assert _write(chain, 1, ct.ADDR_TORQUE_ENABLE, b"\x02").error == p2.ERR_DATA_RANGE
    # Goal Position beyond the Max Position Limit
    assert _write(chain, 1, ct.ADDR_TORQUE_ENABLE, b"\x00").error == 0
    assert _write(chain, 1, ct.ADDR_MAX_POSITION_LIMIT, struct.pack("<I", 3000)).error == 0
    assert _write(chain, 1, ct.ADDR_OPERATING_MODE, b"\x02").error == p2.ERR_DATA_RANGE
    assert _write(chain, 1, ct.ADDR_GOAL_POSITION, struct.pack("<i", 3500)).error == p2.ERR_DATA_LIMIT
    assert _one(chain, 1, 0x77).error == p2.ERR_INSTRUCTION
    assert _read(chain, 1, 660, 10).error == p2.ERR_ACCESS


def test_torque_on_holds_and_goal_moves_at_the_profile_velocity() -> None:
    chain, clock, bank = _chain()
    _write(chain, 1, ct.ADDR_GOAL_POSITION, struct.pack("<i", 3000))
    clock.advance(0.5)
    assert bank.joint_position_deg("neck_pitch") == 0.0  # torque off: no motion
    _write(chain, 1, ct.ADDR_TORQUE_ENABLE, b"\x01")
    assert _read(chain, 1, ct.ADDR_GOAL_POSITION, 4).params == struct.pack("<i", 2048)  # goal = present
    # profile velocity 50 units = 68.7 deg/s, then a goal 90 deg away
    _one(chain, 1, p2.INST_WRITE, struct.pack("<HIi", ct.ADDR_PROFILE_VELOCITY, 50, 2048 + 1024))
    assert _read(chain, 1, ct.ADDR_MOVING, 1).params == b"\x01"
    for _ in range(50):
        clock.advance(0.01)
    deg = bank.joint_position_deg("neck_pitch")
    assert 0.5 * 50 * 1.374 * 0.7 < deg < 0.5 * 50 * 1.374 + 1e-6
    for _ in range(100):
        clock.advance(0.05)
    assert _read(chain, 1, ct.ADDR_PRESENT_POSITION, 4).params == struct.pack("<i", 3072)
    assert _read(chain, 1, ct.ADDR_MOVING, 1).params == b"\x00"


def test_sync_read_answers_in_the_listed_order_and_sync_write_applies() -> None:
    chain, clock, bank = _chain()
    out = _process(chain, *(p2.BROADCAST_ID, p2.INST_SYNC_WRITE,
                                             struct.pack("<HH", ct.ADDR_TORQUE_ENABLE, 1) + bytes((1, 1, 3, 1, 2, 1))))
    assert out == []
    assert all(chain.read_table(i, ct.ADDR_TORQUE_ENABLE, 1) == 1 for i in (1, 2, 3))
    out = _process(chain, *(p2.BROADCAST_ID, p2.INST_SYNC_READ,
                                             struct.pack("<HH", ct.ADDR_PRESENT_POSITION, 4) + bytes((3, 9, 1))))
    assert [s.id for _, s in out] == [3, 1]  # listed order; the missing id 9 does not answer
    bulk = struct.pack("<BHH", 2, ct.ADDR_PRESENT_POSITION, 4) + struct.pack("<BHH", 1, ct.ADDR_MOVING, 1)
    out = _process(chain, p2.BROADCAST_ID, p2.INST_BULK_READ, bulk)
    assert [(s.id, len(s.params)) for _, s in out] == [(2, 4), (1, 1)]
    # a broadcast write or read gets no status
    assert _process(chain, p2.BROADCAST_ID, p2.INST_WRITE, struct.pack("<HB", 65, 1)) == []
    assert chain.read_table(2, 65, 1) == 1


def test_status_return_level_and_reg_write_action() -> None:
    chain, _, _ = _chain()
    assert _write(chain, 2, ct.ADDR_STATUS_RETURN_LEVEL, b"\x01").error == 0
    assert _write(chain, 2, 65, b"\x01") is None  # level 1: writes are silent
    assert _read(chain, 2, 65, 1).params == b"\x01"  # reads still answer
    assert _write(chain, 2, ct.ADDR_STATUS_RETURN_LEVEL, b"\x00") is None
    assert _read(chain, 2, 65, 1) is None  # level 0: ping only
    assert _one(chain, 2, p2.INST_PING) is not None
    assert _one(chain, 1, p2.INST_REG_WRITE, struct.pack("<HB", 65, 1)).error == 0
    assert chain.read_table(1, 69, 1) == 1 and chain.read_table(1, 65, 1) == 0
    assert _one(chain, 1, p2.INST_ACTION).error == 0
    assert chain.read_table(1, 65, 1) == 1
    assert _one(chain, 1, p2.INST_CLEAR, bytes((0x01, 0x44, 0x58, 0x4C, 0x22))).error == 0


def test_hardware_error_sets_the_alert_bit_until_reboot() -> None:
    chain, _, _ = _chain()
    _write(chain, 3, ct.ADDR_TORQUE_ENABLE, b"\x01")
    chain.inject_hardware_error(3)
    st = _read(chain, 3, ct.ADDR_HARDWARE_ERROR_STATUS, 1)
    assert st.error == p2.ERRBIT_ALERT and st.params == bytes((ct.HW_OVERLOAD,))
    assert chain.read_table(3, ct.ADDR_TORQUE_ENABLE, 1) == 0  # shut down
    assert _write(chain, 3, ct.ADDR_TORQUE_ENABLE, b"\x01").error == p2.ERRBIT_ALERT | p2.ERR_RESULT_FAIL
    assert _one(chain, 3, p2.INST_REBOOT).error == p2.ERRBIT_ALERT  # the answer still carries the alert
    assert _one(chain, 3, p2.INST_PING) is None  # booting: a real servo is deaf for hundreds of ms
    _wait_booted(chain, 3)
    assert _read(chain, 3, ct.ADDR_HARDWARE_ERROR_STATUS, 1) == p2.StatusPacket(3, 0, b"\x00")


def test_factory_reset_and_id_change() -> None:
    chain, _, _ = _chain()
    assert _write(chain, 2, ct.ADDR_RETURN_DELAY_TIME, b"\x00").error == 0
    assert _write(chain, 2, ct.ADDR_ID, b"\x07").error == 0
    assert chain.servo_ids() == (1, 7, 3)
    assert _one(chain, 7, p2.INST_FACTORY_RESET, b"\x02").error == 0
    assert chain.read_table(7, ct.ADDR_RETURN_DELAY_TIME, 1) == 250  # EEPROM back to defaults, id kept


def test_scheduled_hardware_error_and_fault_validation() -> None:
    clock = ManualClock()
    chain = DxlServoChain(head_bank(), clock, [DxlServoSpec(1, "neck_pitch")],
                          faults=DxlFaults(hardware_error_at_s=((0.2, 1),)), step_plant=True)
    clock.advance(0.1)
    assert chain.read_table(1, ct.ADDR_HARDWARE_ERROR_STATUS, 1) == 0
    clock.advance(0.2)
    assert chain.read_table(1, ct.ADDR_HARDWARE_ERROR_STATUS, 1) == ct.HW_OVERLOAD
    with pytest.raises(ValueError):
        DxlFaults(drop_status_rate=2.0)
    with pytest.raises(ValueError, match="does not have"):
        DxlServoChain(head_bank(), clock, [DxlServoSpec(1, "l_elbow")])
    with pytest.raises(ValueError, match="duplicate"):
        DxlServoChain(head_bank(), clock, [DxlServoSpec(1, "neck_pitch"), DxlServoSpec(1, "neck_roll")])
