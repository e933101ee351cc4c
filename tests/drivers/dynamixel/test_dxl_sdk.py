"""dynamixel-sdk's own PortHandler / PacketHandler / GroupSyncRead / GroupSyncWrite against the emulated chain."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import pytest
import serial
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dxl_rig import head_bank  # noqa: E402

from drivers.base import ManualClock  # noqa: E402
from drivers.dynamixel import control_table as ct  # noqa: E402
from drivers.dynamixel import protocol as p2  # noqa: E402
from sim_devices.dxl_servo import DxlServoSpec  # noqa: E402
from sim_devices.dxl_servos import DxlFaults, DxlServoChain  # noqa: E402


@pytest.fixture(autouse=True)
def _patient_sdk(monkeypatch):
    """The SDK's packet timeout is ~34 ms (2 x its 16 ms USB latency timer): a loaded CI machine can
    pause the emulator's thread longer than that. These tests check behaviour, not latency, so the
    SDK waits longer here; timeouts that must happen still happen, just later."""
    import dynamixel_sdk.port_handler as port_handler

    monkeypatch.setattr(port_handler, "LATENCY_TIMER", 50)


NAMES = ("neck_pitch", "neck_roll", "neck_yaw", "eyes_tilt", "eyes_version", "eyes_vergence")


@pytest.fixture
def chain():
    clock = ManualClock()
    bank = head_bank(start_deg=10.0)
    specs = [DxlServoSpec(i + 1, n, return_delay_time=0) for i, n in enumerate(NAMES)]
    specs[0] = DxlServoSpec(1, NAMES[0], model_number=1030, firmware_version=0x26, return_delay_time=0)
    c = DxlServoChain(bank, clock, specs, step_plant=True).start()
    c.clock, c.bank = clock, bank
    yield c
    c.close()


@pytest.fixture
def sdk(chain):
    port = PortHandler(chain.port)
    assert port.openPort() and port.setBaudRate(1_000_000)
    yield port, PacketHandler(2.0)
    port.closePort()


def test_byte_exact_ping_on_the_wire(chain) -> None:
    with serial.Serial(chain.port, 1_000_000, timeout=0.2) as s:
        s.write(bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E"))
        assert s.read(14) == bytes.fromhex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
        s.write(bytes.fromhex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"))
        status = p2.decode_status(s.read(15))
        assert status.error == 0 and struct.unpack("<i", status.params)[0] == round(2048 + 10 / ct.DEG_PER_PULSE)
        s.write(bytes.fromhex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 16"))  # bad CRC
        assert p2.decode_status(s.read(11)) == p2.StatusPacket(1, p2.ERR_CRC)
        s.write(bytes.fromhex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"))  # WRITE 512 to Goal Position
        assert s.read(11) == bytes.fromhex("FF FF FD 00 01 04 00 55 00 A1 0C")  # the empty OK status


def test_ping_read_write_with_the_sdk(chain, sdk) -> None:
    port, ph = sdk
    model, result, error = ph.ping(port, 1)
    assert (model, result, error) == (1030, COMM_SUCCESS, 0)
    assert ph.ping(port, 2)[0] == ct.XM430_W350_MODEL
    assert ph.ping(port, 42)[1] == COMM_RX_TIMEOUT
    found, result = ph.broadcastPing(port)
    assert result == COMM_SUCCESS and sorted(found) == [1, 2, 3, 4, 5, 6]
    assert ph.write1ByteTxRx(port, 3, ct.ADDR_TORQUE_ENABLE, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 3, ct.ADDR_RETURN_DELAY_TIME, 5) == (COMM_SUCCESS, p2.ERR_ACCESS)
    assert ph.write4ByteTxRx(port, 3, ct.ADDR_GOAL_POSITION, 9999) == (COMM_SUCCESS, p2.ERR_DATA_LIMIT)
    assert ph.write4ByteTxRx(port, 3, ct.ADDR_GOAL_POSITION, 2048 + 512) == (COMM_SUCCESS, 0)
    for _ in range(100):
        chain.clock.advance(0.01)
    value, result, error = ph.read4ByteTxRx(port, 3, ct.ADDR_PRESENT_POSITION)
    assert (value, result, error) == (2560, COMM_SUCCESS, 0)
    assert chain.bank.joint_position_deg("neck_yaw") == pytest.approx(45.0)
    assert ph.reboot(port, 3) == (COMM_SUCCESS, 0)
    assert ph.ping(port, 3)[1] == COMM_RX_TIMEOUT  # booting: deaf for hundreds of ms, as a real servo
    for _ in range(60):
        if ph.ping(port, 3)[1] == COMM_SUCCESS:
            break
    assert ph.read1ByteTxRx(port, 3, ct.ADDR_TORQUE_ENABLE) == (0, COMM_SUCCESS, 0)  # RAM back to defaults


def test_group_sync_write_and_read(chain, sdk) -> None:
    port, ph = sdk
    torque = GroupSyncWrite(port, ph, ct.ADDR_TORQUE_ENABLE, 1)
    goals = GroupSyncWrite(port, ph, ct.ADDR_GOAL_POSITION, 4)
    reader = GroupSyncRead(port, ph, ct.ADDR_PRESENT_POSITION, 4)
    for i in range(1, 7):
        assert torque.addParam(i, [1])
        assert goals.addParam(i, list(struct.pack("<i", 2048 + 100 * i)))
        assert reader.addParam(i)
    assert torque.txPacket() == COMM_SUCCESS
    assert goals.txPacket() == COMM_SUCCESS
    for _ in range(100):
        chain.clock.advance(0.01)
    assert reader.txRxPacket() == COMM_SUCCESS
    for i in range(1, 7):
        assert reader.isAvailable(i, ct.ADDR_PRESENT_POSITION, 4)
        assert reader.getData(i, ct.ADDR_PRESENT_POSITION, 4) == 2048 + 100 * i
    # a servo that is not on the chain makes the group read fail (the SDK waits for it)
    reader.addParam(9)
    assert reader.txRxPacket() == COMM_RX_TIMEOUT
    bulk = GroupBulkRead(port, ph)
    assert bulk.addParam(2, ct.ADDR_PRESENT_POSITION, 4) and bulk.addParam(5, ct.ADDR_MOVING, 1)
    assert bulk.txRxPacket() == COMM_SUCCESS
    assert bulk.getData(2, ct.ADDR_PRESENT_POSITION, 4) == 2248 and bulk.getData(5, ct.ADDR_MOVING, 1) == 0


def test_faults_reach_the_sdk_as_errors_never_as_values() -> None:
    clock = ManualClock()
    bank = head_bank(start_deg=0.0)
    chain = DxlServoChain(bank, clock, [DxlServoSpec(1, "neck_pitch", return_delay_time=0)],
                          faults=DxlFaults(seed=5, corrupt_byte_rate=0.03, drop_status_rate=0.1), step_plant=True)
    chain.start()
    port = PortHandler(chain.port)
    port.openPort()
    ph = PacketHandler(2.0)
    try:
        outcomes = {"ok": 0, "timeout": 0, "corrupt": 0, "other": 0}
        for _ in range(90):
            # readTxRx: the SDK's read4ByteTxRx indexes the (empty) data of an error status and crashes
            data, result, error = ph.readTxRx(port, 1, ct.ADDR_PRESENT_POSITION, 4)
            if result == COMM_SUCCESS:
                outcomes["ok"] += 1
                if error == 0:
                    assert bytes(data) == struct.pack("<i", 2048)
                else:
                    # the request reached the servo corrupted: the SDK hands back the status CRC as "data",
                    # only the error byte tells
                    assert error == p2.ERR_CRC
            elif result == COMM_RX_TIMEOUT:
                outcomes["timeout"] += 1
            elif result == COMM_RX_CORRUPT:
                outcomes["corrupt"] += 1
            else:
                outcomes["other"] += 1
        assert outcomes["ok"] > 30 and outcomes["timeout"] > 0 and outcomes["corrupt"] > 0
        assert chain.counters["dropped_status"] > 0 and chain.counters["corrupted_bytes"] > 0
    finally:
        port.closePort()
        chain.close()
