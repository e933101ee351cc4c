"""What real iCub host software relies on, against the emulated boards: STATUS and VELOCITY broadcasts,
the GET_* replies, a faulted or silent board noticed by the driver, and SLCAN line noise survived
(flush first, reopen only when that fails). Frames are built by hand from robot-facts 2.2/2.3."""

from __future__ import annotations

import struct

import can
import pytest
from can_rig import TEST_JOINTS, make_bank, make_rig, new_channel

from drivers.base import DeviceFault, DeviceState, ManualClock, MonotonicClock
from drivers.can_joints import CanJointsConfig
from sim_devices.can_boards import CanBoardsEmulator


def _frames(peer: can.BusABC, clock: ManualClock, seconds: float, step: float = 0.005) -> list[can.Message]:
    out = []
    t_end = clock.now() + seconds
    while clock.now() < t_end:
        clock.advance(step)
        while (m := peer.recv(0)) is not None:
            out.append(m)
    return out


@pytest.fixture
def boards():
    clock = ManualClock()
    channel = new_channel()
    emu = CanBoardsEmulator(make_bank(), CanJointsConfig(joints=TEST_JOINTS, channel=channel), clock,
                            step_plant=True).start()
    peer = can.Bus(interface="virtual", channel=channel)  # python-can as the host
    yield emu, peer, clock
    peer.shutdown()
    emu.close()


def _send(peer, can_id: int, data: bytes) -> None:
    peer.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def test_status_and_velocity_broadcasts_with_mask_0x45(boards):
    emu, peer, clock = boards
    _send(peer, 0x001, bytes((73,)) + struct.pack("<i", 0x45))
    got = _frames(peer, clock, 0.05)
    ids = [m.arbitration_id for m in got]
    assert 0x111 in ids and 0x117 in ids  # position and velocity every 5 ms
    status = [m for m in got if m.arbitration_id == 0x113]
    assert len(status) == 1  # on change only ...
    assert bytes(status[0].data[:4]) == bytes((0, 0, 0, 0))  # both axes: no fault, idle
    assert ids.count(0x117) >= 9
    assert len([m for m in _frames(peer, clock, 5.1, 0.05) if m.arbitration_id == 0x113]) == 1  # ... or every 5 s
    emu.inject_fault("neck_roll")  # axis B of board 1: overload
    status = [m for m in _frames(peer, clock, 0.02) if m.arbitration_id == 0x113]
    assert len(status) == 1 and bytes(status[0].data[:4]) == bytes((0, 0, 0x02, 0xA0))
    # velocity of a moving joint (ticks/ms << 4)
    _send(peer, 0x001, bytes((9, 1)))
    _send(peer, 0x001, bytes((27,)) + struct.pack("<ih", 4000, 1820))  # 100 deg/s
    vel = [m for m in _frames(peer, clock, 0.3) if m.arbitration_id == 0x117]
    speeds = [struct.unpack_from("<h", m.data, 0)[0] for m in vel]
    assert max(speeds) == pytest.approx(100 * 182.044 / 1000 * 16, rel=0.05)


GET_REPLIES = [  # command, request arguments, reply layout
    (2, b"\x05", "<Bh"), (24, b"", "<h"), (51, b"", "<B"), (55, b"", "<h"), (56, b"", "<B"), (60, b"", "<h"),
    (61, b"", "<hh"), (117, b"", "<B"), (126, b"\x01", "<Bhhh"),
]


@pytest.mark.parametrize(("cmd", "args", "layout"), GET_REPLIES)
def test_get_commands_are_answered(boards, cmd, args, layout):
    emu, peer, clock = boards
    _send(peer, 0x002, bytes((cmd | 0x80,)) + args)  # board 2 ... axis 1 is absent: no reply
    _send(peer, 0x002, bytes((cmd,)) + args)
    replies = [m for m in _frames(peer, clock, 0.01) if m.arbitration_id == 0x020]
    assert len(replies) == (2 if cmd == 51 else 1)  # the board id is the board's, whichever parity asks
    r = replies[-1]
    assert r.data[0] == cmd and len(r.data) == 1 + struct.calcsize(layout)
    values = struct.unpack(layout, bytes(r.data[1:]))
    if cmd == 51:
        assert values == (2,)
    if cmd == 56:
        assert values == (1,)


def test_set_then_get_round_trips(boards):
    emu, peer, clock = boards
    _send(peer, 0x001, bytes((116, 1)))  # SET_INTERACTION_MODE compliant
    _send(peer, 0x001, bytes((23,)) + struct.pack("<h", 77))  # SET_DESIRED_VELOCITY
    _send(peer, 0x001, bytes((125, 1)) + struct.pack("<hhh", 10, 20, 30))  # SET_PID
    for cmd, args in ((117, b""), (24, b""), (126, b"\x01")):
        _send(peer, 0x001, bytes((cmd,)) + args)
    replies = [bytes(m.data) for m in _frames(peer, clock, 0.01) if m.arbitration_id == 0x010]
    assert replies == [bytes((117, 1)), bytes((24,)) + struct.pack("<h", 77),
                       bytes((126, 1)) + struct.pack("<hhh", 10, 20, 30)]


# ------------------------------------------------------------------ through the production driver
def test_driver_reports_a_faulted_board_and_refuses_to_move_it():
    rig = make_rig()
    try:
        rig.emu.inject_fault("neck_yaw")
        rig.clock.sleep(0.02)
        health = rig.bus.board_health()
        assert health[2].faults == {"neck_yaw": 0x02} and not health[2].silent
        assert health[1].faults == {}
        assert rig.bus.state is DeviceState.FAULT
        with pytest.raises(DeviceFault, match="neck_yaw"):
            rig.bus.move_to({"neck_yaw": 5.0})
        with pytest.raises(DeviceFault, match="board fault persists"):
            rig.bus.recover()
        rig.emu.inject_fault("neck_yaw", 0)
        rig.clock.sleep(0.02)
        rig.bus.recover()
        rig.bus.activate()
        assert rig.bus.board_health()[2].faults == {}
        rig.bus.set_control_mode(1, ["neck_yaw"])
        rig.bus.move_to({"neck_yaw": 5.0})
    finally:
        rig.close()


def test_driver_flags_a_board_whose_status_is_older_than_6_s():
    rig = make_rig(stale_after_s=10.0)  # positions may age; the STATUS timeout is what is tested
    try:
        assert not any(h.silent for h in rig.bus.board_health().values())
        rig.emu.set_silent(2, True)
        rig.clock.sleep(5.0)
        assert not rig.bus.board_health()[2].silent  # board 1 re-sends its STATUS at 5 s; 2 is not late yet
        rig.clock.sleep(1.5)
        health = rig.bus.board_health()
        assert health[2].silent and not health[1].silent
        assert health[2].status_age_s > 6.0 and health[1].status_age_s < 5.0
        assert rig.bus.stats["status_timeouts"] == 1
    finally:
        rig.close()


# ------------------------------------------------------------------ SLCAN line noise
def _wait(cond, timeout_s: float = 3.0) -> bool:
    clock = MonotonicClock()
    t_end = clock.now() + timeout_s
    while clock.now() < t_end:
        if cond():
            return True
        clock.sleep(0.01)
    return cond()


@pytest.mark.parametrize("kind", ["non_ascii", "truncated"])
def test_slcan_noise_is_flushed_without_losing_the_bus(kind):
    rig = make_rig(slcan=True)
    try:
        rig.adapter.inject_noise(kind)
        assert _wait(lambda: rig.adapter.counts[f"noise_{kind}"] == 1)
        assert _wait(lambda: rig.bus.stats["flushes"] >= 1)
        seq = rig.bus.latest("neck_pitch").sequence
        assert _wait(lambda: rig.bus.latest("neck_pitch").sequence > seq + 5)  # receiving again
        assert rig.bus.state is not DeviceState.FAULT and rig.bus.stats["reopened"] == 0
        assert rig.bus.position("neck_pitch").value == pytest.approx(5.0, abs=0.01)
    finally:
        rig.close()


def test_slcan_bus_is_reopened_only_when_the_flush_fails():
    rig = make_rig(slcan=True)
    try:
        def broken_flush():
            raise can.CanOperationError("Could not flush")

        rig.bus._bus.flush = broken_flush  # the interface is wedged for good
        rig.adapter.inject_noise("non_ascii")
        assert _wait(lambda: rig.bus.state is DeviceState.FAULT)
        rig.bus.recover()
        assert rig.bus.stats["reopened"] == 1 and rig.bus.state is DeviceState.CONNECTED
        assert rig.bus.position("neck_pitch").value == pytest.approx(5.0, abs=0.01)
    finally:
        rig.close()
