"""Test rig for the CAN joints: a ServoBank plant, emulated boards and a JointBus on a fresh channel."""

from __future__ import annotations

import dataclasses
import uuid
from dataclasses import dataclass, field

from drivers.base import Clock, ManualClock, MonotonicClock
from drivers.can_joints import CanJointsConfig, JointBus, JointSpec
from sim_devices.can_boards import CanBoardsEmulator
from sim_devices.can_faults import CanFaultConfig
from sim_devices.plant import ServoBank
from sim_devices.slcan_adapter import SlcanAdapter

# Three joints on two addresses, with a zero offset, a flipped encoder and a coarse (12-bit) encoder.
TEST_JOINTS = {
    "neck_pitch": JointSpec(1, 0, -30.0, 22.0, 100.0, encoder_ticks_per_deg=182.044, zero_deg=2.0),
    "neck_roll": JointSpec(1, 1, -20.0, 20.0, 100.0, encoder_ticks_per_deg=-182.044, zero_deg=0.0),
    "neck_yaw": JointSpec(2, 0, -45.0, 45.0, 100.0, encoder_ticks_per_deg=11.375, zero_deg=-1.5),
}
START_DEG = {"neck_pitch": 5.0, "neck_roll": -3.0, "neck_yaw": 10.0}


def new_channel() -> str:
    return f"test-can-{uuid.uuid4().hex}"


def make_bank(start: dict[str, float] | None = None) -> ServoBank:
    bank = ServoBank()
    for name, deg in (start or START_DEG).items():
        bank.add_joint(name, position_deg=deg, max_speed_deg_s=150.0, max_accel_deg_s2=1500.0,
                       lower_deg=-90.0, upper_deg=90.0)
    return bank


@dataclass
class Rig:
    clock: Clock
    bank: ServoBank
    config: CanJointsConfig
    emu: CanBoardsEmulator
    bus: JointBus
    adapter: SlcanAdapter | None = None
    extra: list = field(default_factory=list)

    def close(self) -> None:
        self.bus.close()
        if self.adapter is not None:
            self.adapter.close()
        self.emu.close()

    def joints_on_board_of(self, names) -> list[str]:
        addrs = {self.config.joints[n].address for n in names}
        return [n for n, s in self.config.joints.items() if s.address in addrs]

    def silence(self, names) -> list[str]:
        for addr in {self.config.joints[n].address for n in names}:
            self.emu.set_silent(addr, True)
        return self.joints_on_board_of(names)

    def unsilence(self) -> None:
        for addr in self.emu.addresses:
            self.emu.set_silent(addr, False)


def make_rig(
    *,
    realtime: bool = False,
    slcan: bool = False,
    faults: CanFaultConfig | None = None,
    connect: bool = True,
    joints: dict[str, JointSpec] | None = None,
    start: dict[str, float] | None = None,
    **cfg_kwargs,
) -> Rig:
    clock: Clock = MonotonicClock() if realtime or slcan else ManualClock()
    bank = make_bank(start)
    channel = new_channel()
    cfg = CanJointsConfig(joints=dict(joints or TEST_JOINTS), channel=channel, **cfg_kwargs)
    emu = CanBoardsEmulator(bank, cfg, clock, faults=faults, step_plant=True).start()
    adapter = None
    driver_cfg = cfg
    if slcan:
        adapter = SlcanAdapter(channel).start()
        driver_cfg = dataclasses.replace(
            cfg, interface="slcan", channel=adapter.port, bus_kwargs={"sleep_after_open": 0}
        )
    bus = JointBus(driver_cfg, clock)
    rig = Rig(clock, bank, driver_cfg, emu, bus, adapter)
    if connect:
        try:
            bus.connect()
        except BaseException:
            rig.close()
            raise
    return rig
