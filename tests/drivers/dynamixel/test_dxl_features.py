"""What Dynamixel Wizard-class clients use, against the emulated XM430s through dynamixel-sdk itself and
the production driver: indirect address/data, FAST_SYNC_READ, velocity mode, the table up to 661, live
current / voltage / temperature with overheating under sustained load, and a realistic REBOOT."""

from __future__ import annotations

import struct
import sys
import time
from pathlib import Path

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dxl_rig import head_bank, make_rig  # noqa: E402

from drivers.base import DeviceFault, DeviceState, ManualClock  # noqa: E402
from sim_devices.dxl_servo import REBOOT_TIME_S, DxlServoSpec  # noqa: E402
from sim_devices.dxl_servos import DxlServoChain  # noqa: E402

NAMES = ("neck_pitch", "neck_roll", "neck_yaw")
# addresses from the XM430-W350 e-manual (written out here, not taken from either implementation)
TORQUE_ENABLE, HW_ERROR, GOAL_VELOCITY, GOAL_POSITION = 64, 70, 104, 116
PRESENT_CURRENT, PRESENT_POSITION, PRESENT_VOLTAGE, PRESENT_TEMPERATURE = 126, 132, 144, 146
OPERATING_MODE, INDIRECT_ADDRESS_1, INDIRECT_DATA_1 = 11, 168, 224
INDIRECT_ADDRESS_29, INDIRECT_DATA_56 = 578, 661


@pytest.fixture(autouse=True)
def _patient_sdk(monkeypatch):
    import dynamixel_sdk.port_handler as port_handler

    monkeypatch.setattr(port_handler, "LATENCY_TIMER", 50)


@pytest.fixture
def sdk():
    clock = ManualClock()
    bank = head_bank(start_deg=10.0)
    chain = DxlServoChain(bank, clock, [DxlServoSpec(i + 1, n, return_delay_time=0) for i, n in enumerate(NAMES)],
                          step_plant=True).start()
    port = PortHandler(chain.port)
    assert port.openPort() and port.setBaudRate(1_000_000)
    yield chain, clock, bank, port, PacketHandler(2.0)
    port.closePort()
    chain.close()


def _run(clock, seconds: float, step: float = 0.01) -> None:
    for _ in range(round(seconds / step)):
        clock.advance(step)


def test_indirect_address_and_data(sdk) -> None:
    chain, clock, bank, port, ph = sdk
    # Indirect Address 1..4 -> Present Position (4 bytes), 5 -> Torque Enable
    for k in range(4):
        assert ph.write2ByteTxRx(port, 2, INDIRECT_ADDRESS_1 + 2 * k, PRESENT_POSITION + k) == (COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 2, INDIRECT_ADDRESS_1 + 8, TORQUE_ENABLE) == (COMM_SUCCESS, 0)
    position, result, error = ph.read4ByteTxRx(port, 2, INDIRECT_DATA_1)
    assert (result, error) == (COMM_SUCCESS, 0)
    assert position == ph.read4ByteTxRx(port, 2, PRESENT_POSITION)[0] == round(2048 + 10 / (360 / 4096))
    assert ph.write1ByteTxRx(port, 2, INDIRECT_DATA_1 + 4, 1) == (COMM_SUCCESS, 0)  # torque on through it
    assert ph.read1ByteTxRx(port, 2, TORQUE_ENABLE)[0] == 1
    assert ph.write1ByteTxRx(port, 2, INDIRECT_DATA_1, 0) == (COMM_SUCCESS, 7)  # Present Position is read-only
    assert ph.write2ByteTxRx(port, 2, INDIRECT_ADDRESS_1, 700) == (COMM_SUCCESS, 4)  # beyond the table
    # the second bank (29..56) at 578..661: the table goes to 661
    assert ph.read2ByteTxRx(port, 2, INDIRECT_ADDRESS_29) == (634, COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 2, INDIRECT_DATA_56)[1:] == (COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 2, 662)[2] == 7  # past the end


def test_fast_sync_read(sdk) -> None:
    chain, clock, bank, port, ph = sdk
    bank.set_joint_position_deg("neck_roll", -20.0)
    group = GroupSyncRead(port, ph, PRESENT_POSITION, 4)
    for i in (3, 1, 2):
        assert group.addParam(i)
    assert group.fastSyncRead() == COMM_SUCCESS
    got = {i: group.getData(i, PRESENT_POSITION, 4) for i in (1, 2, 3)}
    assert got == {1: 2162, 2: 1820, 3: 2162}


def test_velocity_mode_turns_the_joint(sdk) -> None:
    chain, clock, bank, port, ph = sdk
    assert ph.write1ByteTxRx(port, 1, OPERATING_MODE, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, TORQUE_ENABLE, 1) == (COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, GOAL_VELOCITY, 20) == (COMM_SUCCESS, 0)  # 20 x 0.229 rpm = 27.5 deg/s
    _run(clock, 1.0)
    assert bank.joint_position_deg("neck_pitch") == pytest.approx(10.0 + 27.48, abs=1.0)
    velocity = struct.unpack("<i", struct.pack("<I", ph.read4ByteTxRx(port, 1, 128)[0]))[0]
    assert velocity == 20
    assert ph.write4ByteTxRx(port, 1, GOAL_VELOCITY, 0xFFFFFFF6) == (COMM_SUCCESS, 0)  # -10: turns back
    _run(clock, 1.0)
    assert bank.joint_position_deg("neck_pitch") < 37.0
    assert ph.write4ByteTxRx(port, 1, GOAL_VELOCITY, 400)[1] == 6  # above the Velocity Limit (350)


def test_live_current_voltage_and_overheating_under_sustained_load(sdk) -> None:
    chain, clock, bank, port, ph = sdk
    idle = ph.read2ByteTxRx(port, 3, PRESENT_CURRENT)[0]
    assert idle == 0  # no torque: no current
    assert ph.write1ByteTxRx(port, 3, TORQUE_ENABLE, 1) == (COMM_SUCCESS, 0)
    _run(clock, 0.1)
    holding = ph.read2ByteTxRx(port, 3, PRESENT_CURRENT)[0]
    assert 0 < holding < 60  # a few tens of mA while holding
    assert ph.read1ByteTxRx(port, 3, PRESENT_TEMPERATURE)[0] == 30
    chain.apply_load(3, 0.9)  # a hand pushes the head: 90 % of stall torque
    _run(clock, 1.0, 0.05)
    loaded = ph.read2ByteTxRx(port, 3, PRESENT_CURRENT)[0]
    assert loaded * 2.69e-3 == pytest.approx(0.05 + 0.9 * 2.3, rel=0.05)
    assert ph.read2ByteTxRx(port, 3, PRESENT_VOLTAGE)[0] < ph.read2ByteTxRx(port, 2, PRESENT_VOLTAGE)[0]
    temps = []
    for _ in range(12):
        _run(clock, 10.0, 0.5)
        temps.append(ph.read1ByteTxRx(port, 3, PRESENT_TEMPERATURE)[0])
    assert temps[:4] == sorted(temps[:4]) and temps[0] > 30 and max(temps) >= 75  # heats towards the 80 C limit
    value, result, error = ph.read1ByteTxRx(port, 3, HW_ERROR)
    assert result == COMM_SUCCESS and value & 0x04 and error & 0x80  # overheating, alert bit
    assert ph.read1ByteTxRx(port, 3, TORQUE_ENABLE)[0] == 0  # shut down
    assert ph.read1ByteTxRx(port, 2, HW_ERROR)[0] == 0  # the unloaded servo is fine


def test_reboot_takes_hundreds_of_ms(sdk) -> None:
    chain, clock, bank, port, ph = sdk
    assert ph.reboot(port, 1) == (COMM_SUCCESS, 0)
    t0 = time.monotonic()
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    while ph.ping(port, 1)[1] != COMM_SUCCESS:
        assert time.monotonic() - t0 < 3.0
    assert time.monotonic() - t0 >= REBOOT_TIME_S * 0.8


# ------------------------------------------------------------------ through the production driver
def test_driver_reads_servo_health_and_refuses_an_overheated_servo() -> None:
    rig = make_rig(pace=False)
    try:
        rig.bus.activate()
        health = rig.bus.read_health()
        assert set(health) == set(rig.config.joints)
        h = health["neck_yaw"]
        assert h.temperature_c == 30.0 and h.hardware_error == 0
        assert 11.5 < h.input_voltage_v <= 12.0 and 0.0 <= h.current_a < 0.2
        rig.chain.apply_load(3, 1.0)  # neck_yaw is servo 3: stalled against an obstacle
        for _ in range(100):
            rig.clock.advance(1.0)
            if rig.chain.temperature_c(3) >= 80:
                break
        rig.clock.advance(0.01)
        health = rig.bus.read_health()
        assert health["neck_yaw"].hardware_error & 0x04
        assert health["neck_yaw"].temperature_c >= 80
        assert rig.bus.state is DeviceState.FAULT
        with pytest.raises(DeviceFault, match="hardware-error state.*neck_yaw.*overheating"):
            rig.bus.move_to({"neck_yaw": 5.0})
        # cooled and unloaded, a reboot (which waits for the servo to boot) clears it
        rig.chain.apply_load(3, 0.0)
        for _ in range(600):
            rig.clock.advance(1.0)
        rig.bus.recover()
        rig.bus.activate()
        assert rig.bus.read_health()["neck_yaw"].hardware_error == 0
        rig.bus.move_to({"neck_yaw": 5.0})
    finally:
        rig.close()
