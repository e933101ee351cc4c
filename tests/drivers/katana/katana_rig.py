"""A Katana driver wired to the emulated controller on a pty, for the Katana tests."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.base import ManualClock, MonotonicClock
from drivers.katana import KatanaArm, KatanaConfig
from drivers.katana.units import KATANA_450_MOTORS
from sim_devices.katana_config import KatanaFirmwareConfig, SerialFaults, katana_servo_bank
from sim_devices.katana_fw import KatanaFirmware
from sim_devices.plant import ServoBank

PARK_DEG = {m.name: m.enc_to_deg(m.enc_after_calibration) for m in KATANA_450_MOTORS}


@dataclass
class KatanaRig:
    clock: ManualClock | MonotonicClock
    bank: ServoBank
    fw: KatanaFirmware
    config: KatanaConfig
    arm: KatanaArm
    contact: dict = field(default_factory=lambda: {"on": False})

    def truth(self) -> dict[str, float]:
        return {n: self.bank.joint_position_deg(n) for n in self.bank.joint_names()}

    def collide(self) -> None:
        self.contact["on"] = True

    def close(self) -> None:
        self.arm.close()
        self.fw.close()


def make_rig(
    *,
    realtime: bool = False,
    calibrated: bool = False,
    faults: SerialFaults | None = None,
    pace: bool = True,
    connect: bool = True,
    with_collision: bool = True,
    fw_config: dict | None = None,
    clear_collided: Callable[[], None] | None = None,
    **config,
) -> KatanaRig:
    clock = MonotonicClock() if realtime else ManualClock()
    bank = katana_servo_bank()
    contact = {"on": False}
    fw = KatanaFirmware(
        bank,
        clock,
        config=KatanaFirmwareConfig(pace=pace, calibrated=calibrated, **(fw_config or {})),
        collided=(lambda: contact["on"]) if with_collision else None,
        clear_collided=clear_collided if clear_collided is not None else (lambda: contact.update(on=False)),
        faults=faults,
        step_plant=True,
    ).start()
    defaults = {"calibration_poll_s": 0.25} if realtime else {}
    defaults.update(config)
    cfg = KatanaConfig(port=fw.port, assume_calibrated=calibrated, **defaults)
    arm = KatanaArm(cfg, clock)
    if connect:
        arm.connect()
    return KatanaRig(clock, bank, fw, cfg, arm, contact)
