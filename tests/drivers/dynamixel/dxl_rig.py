"""A Dynamixel chain driver wired to emulated XM430 servos on a pty, for the Dynamixel tests."""

from __future__ import annotations

from dataclasses import dataclass

from drivers.base import ManualClock, MonotonicClock
from drivers.dynamixel import DxlJointSpec, DynamixelConfig, DynamixelJoints
from sim_devices.dxl_servo import servo_specs_from_config
from sim_devices.dxl_servos import DxlFaults, DxlServoChain
from sim_devices.plant import ServoBank

# the humanoid's head: (min_deg, max_deg, max_speed_deg_s), the profile's limits
HEAD_LIMITS = {
    "neck_pitch": (-30.0, 22.0, 100.0),
    "neck_roll": (-20.0, 20.0, 100.0),
    "neck_yaw": (-45.0, 45.0, 100.0),
    "eyes_tilt": (-30.0, 30.0, 150.0),
    "eyes_version": (-30.0, 30.0, 150.0),
    "eyes_vergence": (0.0, 45.0, 150.0),
}
DIRECTIONS = {"neck_roll": -1, "eyes_tilt": -1}  # two servos mounted the other way round
ZEROS = {"neck_yaw": 1024}  # and one horn a quarter turn off centre


def head_config(port: str, **overrides) -> DynamixelConfig:
    joints = {
        name: DxlJointSpec(i + 1, lo, hi, vmax, ZEROS.get(name, 2048), DIRECTIONS.get(name, 1))
        for i, (name, (lo, hi, vmax)) in enumerate(HEAD_LIMITS.items())
    }
    return DynamixelConfig(port=port, joints=joints, **overrides)


def head_bank(start_deg: float = 5.0) -> ServoBank:
    bank = ServoBank()
    for name in HEAD_LIMITS:
        # XM430 no-load speed 46 rpm = 276 deg/s
        bank.add_joint(name, start_deg, 276.0, 3000.0, -180.0, 180.0)
    return bank


@dataclass
class DxlRig:
    clock: ManualClock | MonotonicClock
    bank: ServoBank
    chain: DxlServoChain
    config: DynamixelConfig
    bus: DynamixelJoints

    def truth(self) -> dict[str, float]:
        return {n: self.bank.joint_position_deg(n) for n in self.bank.joint_names()}

    def close(self) -> None:
        self.bus.close()
        self.chain.close()

    def __enter__(self) -> DxlRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_rig(*, realtime: bool = False, faults: DxlFaults | None = None, pace: bool = True, connect: bool = True,
             **overrides) -> DxlRig:
    clock = MonotonicClock() if realtime else ManualClock()
    bank = head_bank()
    cfg_probe = head_config("probe", **overrides)
    chain = DxlServoChain(bank, clock, servo_specs_from_config(cfg_probe), baudrate=cfg_probe.baudrate,
                          pace=pace, faults=faults, step_plant=True).start()
    cfg = head_config(chain.port, **overrides)
    bus = DynamixelJoints(cfg, clock)
    if connect:
        bus.connect()
    return DxlRig(clock, bank, chain, cfg, bus)
