"""Safety limits enforced by the drivers themselves, whatever the caller does.

Every joint driver (the CAN ``JointBus``, the Dynamixel chain, the Katana arm) is built from a
built-in profile, so its limits are the profile's ``[limits.*]``, and driven against its emulator
over the real transport in lockstep. For each driver:

* a target outside the joint limits (above, below, NaN, infinite, not a number) is refused with
  ``LimitError``, for the whole command: nothing reaches the wire and nothing moves;
* a speed over the profile's limit (or zero, negative, NaN) is refused the same way, and so is a
  position-direct step that would be faster than the limit;
* with ``limit_policy = "clamp"`` a target beyond a limit stops at the limit, never past it;
* a move while the guard is tripped (``inhibit_motion``) is refused, the running move stops, and
  motion resumes only after ``release_motion``;
* a move while the device is in ``FAULT`` is refused.
"""

from __future__ import annotations

import dataclasses
import math
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from drivers.base import DeviceFault, LimitError, ManualClock
from drivers.can_joints import ControlMode
from drivers.profile import load_profile


@dataclass
class Rig:
    kind: str
    device: Any
    clock: ManualClock
    truth: Callable[[str], float]
    limits: dict  # name -> drivers.profile.JointLimits, from the profile
    names: list[str]
    wire: Callable[[], int]  # requests the emulator has received so far
    close: Callable[[], None]

    def advance(self, dt_s: float, step_s: float = 0.01) -> None:
        end = self.clock.now() + dt_s
        while self.clock.now() < end - 1e-12:
            self.clock.sleep(min(step_s, end - self.clock.now()))

    def targets(self, fraction: float, names=None) -> dict[str, float]:
        out = {}
        for n in names or self.names:
            lim = self.limits[n]
            out[n] = lim.min_deg + fraction * (lim.max_deg - lim.min_deg)
        return out

    def positions(self) -> dict[str, float]:
        return {n: self.truth(n) for n in self.names}


def _started(kind: str, bus, close_device, clock, bank, limits, count) -> Rig:
    """A rig around ``bus`` connected and active; closing it closes the bus and then the emulated device."""
    bus.connect()
    bus.activate()

    def close():
        bus.close()
        close_device()

    return Rig(kind, bus, clock, bank.joint_position_deg, limits, list(bus.config.joints), count, close)


def _can_rig(policy: str = "refuse") -> Rig:
    from drivers.can_joints import JointBus
    from sim_devices.can_boards import CanBoardsEmulator
    from sim_devices.plant import ServoBank

    profile = load_profile("sim")
    channel = f"safety-{uuid.uuid4().hex}"
    cfg = profile.device_config("joints.head", endpoints={"can_head": channel})
    cfg = dataclasses.replace(cfg, limit_policy=policy)
    clock = ManualClock()
    bank = ServoBank()
    for n in cfg.joints:
        lim = profile.limits[n]
        bank.add_joint(n, 0.5 * (lim.min_deg + lim.max_deg), lim.max_speed_deg_s, lim.max_accel_deg_s2, -90.0, 90.0)
    emu = CanBoardsEmulator(bank, cfg, clock, step_plant=True).start()
    return _started("can", JointBus(cfg, clock), emu.close, clock, bank, profile.limits, lambda: emu.counts["requests"])


def _dxl_rig(policy: str = "refuse") -> Rig:
    from drivers.dynamixel import DynamixelJoints
    from sim_devices.dxl_servo import servo_specs_from_config
    from sim_devices.dxl_servos import DxlServoChain
    from sim_devices.plant import ServoBank

    profile = load_profile("sim-dxl")
    probe = profile.device_config("joints.head", endpoints={"dxl_port": "pending"})
    clock = ManualClock()
    bank = ServoBank()
    for n in probe.joints:
        lim = profile.limits[n]
        bank.add_joint(n, 0.5 * (lim.min_deg + lim.max_deg), 276.0, 3000.0, -180.0, 180.0)
    chain = DxlServoChain(bank, clock, servo_specs_from_config(probe), pace=False, step_plant=True).start()
    cfg = profile.device_config("joints.head", endpoints={"dxl_port": chain.port})
    cfg.limit_policy = policy
    return _started("dxl", DynamixelJoints(cfg, clock), chain.close, clock, bank, profile.limits,
                    lambda: chain.counters["packets"])


def _katana_rig() -> Rig:
    from drivers.katana import ARM_MOTOR_NAMES, KatanaArm
    from sim_devices.katana_config import KatanaFirmwareConfig, katana_servo_bank
    from sim_devices.katana_fw import KatanaFirmware

    profile = load_profile("sim")
    clock = ManualClock()
    bank = katana_servo_bank()
    fw = KatanaFirmware(bank, clock, config=KatanaFirmwareConfig(pace=False, calibrated=True), step_plant=True).start()
    cfg = profile.device_config("placer", endpoints={"katana_port": fw.port})
    cfg = dataclasses.replace(cfg, assume_calibrated=True)
    arm = KatanaArm(cfg, clock)
    arm.connect()
    arm.activate()

    def close():
        arm.close()
        fw.close()

    # the five arm motors (the gripper changes no geometry; its limits come from its encoder range)
    return Rig("katana", arm, clock, bank.joint_position_deg, profile.limits, list(ARM_MOTOR_NAMES),
               lambda: fw.counters["requests"], close)


BUILDERS = {"can": _can_rig, "dxl": _dxl_rig, "katana": _katana_rig}
KINDS = list(BUILDERS)


@pytest.fixture(params=KINDS)
def rig(request):
    r = BUILDERS[request.param]()
    yield r
    r.close()


def _move(rig: Rig, targets, speeds=None) -> None:
    rig.device.move_to(targets, speeds)


def _driver_limits(rig: Rig, name: str) -> tuple[float, float]:
    if rig.kind == "katana":
        return rig.device.motor_limits_deg()[name]
    return rig.device.limits_deg(name)


# ------------------------------------------------------------------ the limits are the profile's


def test_driver_limits_are_the_profiles(rig):
    for n in rig.names:
        lim = rig.limits[n]
        assert _driver_limits(rig, n) == pytest.approx((lim.min_deg, lim.max_deg))
        assert rig.device.max_speed_deg_s(n) == pytest.approx(lim.max_speed_deg_s, abs=0.01)


# ------------------------------------------------------------------ positions


BAD_TARGETS = {
    "above max": lambda lim: lim.max_deg + 0.01,
    "below min": lambda lim: lim.min_deg - 0.01,
    "far above": lambda lim: lim.max_deg + 1e6,
    "nan": lambda lim: math.nan,
    "+inf": lambda lim: math.inf,
    "-inf": lambda lim: -math.inf,
}


@pytest.mark.parametrize("bad", list(BAD_TARGETS))
def test_target_outside_limits_is_refused_and_nothing_moves(rig, bad):
    last = rig.names[-1]
    before = rig.positions()
    sent = rig.wire()
    targets = rig.targets(0.7)  # every other joint valid: the whole command must be refused
    targets[last] = BAD_TARGETS[bad](rig.limits[last])
    with pytest.raises(LimitError):
        _move(rig, targets)
    assert rig.wire() == sent, "a refused command reached the wire"
    rig.advance(0.3)
    for n, v in before.items():
        assert rig.truth(n) == pytest.approx(v, abs=1e-9), n


@pytest.mark.parametrize("bad", ["abc", None, [1.0]])
def test_target_that_is_not_a_number_is_refused(rig, bad):
    before = rig.positions()
    sent = rig.wire()
    with pytest.raises(LimitError):
        _move(rig, {rig.names[0]: bad})
    assert rig.wire() == sent
    rig.advance(0.2)
    assert rig.positions() == pytest.approx(before, abs=1e-9)


def test_unknown_joint_is_refused_and_nothing_moves(rig):
    sent = rig.wire()
    targets = rig.targets(0.6)
    targets["no_such_joint"] = 0.0
    with pytest.raises((KeyError, LimitError)):
        _move(rig, targets)
    assert rig.wire() == sent


# ------------------------------------------------------------------ speeds


BAD_SPEEDS = {
    "1 % over": lambda v: 1.01 * v,
    "double": lambda v: 2.0 * v,
    "zero": lambda v: 0.0,
    "negative": lambda v: -0.5 * v,
    "nan": lambda v: math.nan,
    "inf": lambda v: math.inf,
}


@pytest.mark.parametrize("bad", list(BAD_SPEEDS))
def test_speed_over_the_profile_limit_is_refused(rig, bad):
    name = rig.names[0]
    vmax = rig.limits[name].max_speed_deg_s
    before = rig.positions()
    sent = rig.wire()
    targets = rig.targets(0.8)
    speeds = {n: 0.5 * rig.limits[n].max_speed_deg_s for n in targets}
    speeds[name] = BAD_SPEEDS[bad](vmax)
    with pytest.raises(LimitError):
        _move(rig, targets, speeds)
    with pytest.raises(LimitError):  # one number for every joint
        _move(rig, {name: targets[name]}, BAD_SPEEDS[bad](vmax))
    assert rig.wire() == sent
    rig.advance(0.3)
    assert rig.positions() == pytest.approx(before, abs=1e-9)


def test_a_move_at_the_limit_speed_never_exceeds_it(rig):
    name = rig.names[0]
    lim = rig.limits[name]
    _move(rig, {name: rig.targets(0.9, [name])[name]}, {name: lim.max_speed_deg_s})
    prev = rig.truth(name)
    fastest = 0.0
    for _ in range(60):
        rig.advance(0.02)
        now = rig.truth(name)
        fastest = max(fastest, abs(now - prev) / 0.02)
        prev = now
    assert fastest > 0.3 * lim.max_speed_deg_s  # it did move
    assert fastest <= lim.max_speed_deg_s * 1.02 + 0.5  # encoder quantisation


@pytest.mark.parametrize("kind", ["can", "dxl"])
def test_position_direct_step_faster_than_the_limit_is_refused(kind):
    r = BUILDERS[kind]()
    try:
        name = r.names[0]
        r.device.set_control_mode(ControlMode.DIRECT, [name])
        start = r.device.position(name).value
        vmax = r.limits[name].max_speed_deg_s
        sent = r.wire()
        with pytest.raises(LimitError):
            r.device.move_direct({name: start + 0.2 * vmax})  # 0.2 s of travel in one 10 ms step
        assert r.wire() == sent
        r.device.move_direct({name: start + 0.5 * vmax * 0.01})  # half the limit: fine
    finally:
        r.close()


# ------------------------------------------------------------------ clamping


@pytest.mark.parametrize("kind", ["can", "dxl"])
def test_clamp_policy_stops_at_the_limit_never_beyond(kind):
    r = BUILDERS[kind]("clamp")
    try:
        name = r.names[0]
        lim = r.limits[name]
        r.device.move_to({name: lim.max_deg + 20.0}, {name: 2.0 * lim.max_speed_deg_s})
        peak = -math.inf
        for _ in range(150):
            r.advance(0.02)
            peak = max(peak, r.truth(name))
        tol = 0.09 if kind == "dxl" else 0.01  # one servo pulse / one encoder tick
        assert peak <= lim.max_deg + tol
        assert peak == pytest.approx(lim.max_deg, abs=tol)
    finally:
        r.close()


# ------------------------------------------------------------------ the guard's interlock


def test_move_while_the_guard_is_tripped_is_refused(rig):
    before = rig.positions()
    rig.device.inhibit_motion("guard tripped: 0.01 m < margin 0.03 m")
    assert rig.device.motion_inhibited
    sent = rig.wire()
    with pytest.raises(LimitError):
        _move(rig, rig.targets(0.3))
    assert rig.wire() == sent
    rig.advance(0.3)
    # the interlock's stop holds each joint where it is (a servo holds on its nearest encoder pulse)
    assert rig.positions() == pytest.approx(before, abs=0.09 if rig.kind == "dxl" else 1e-9)
    rig.device.release_motion()
    assert not rig.device.motion_inhibited
    _move(rig, rig.targets(0.3))
    rig.advance(0.5)
    assert any(abs(rig.truth(n) - before[n]) > 0.5 for n in rig.names)


def test_tripping_the_guard_stops_a_running_move(rig):
    name = rig.names[0]
    lim = rig.limits[name]
    start = rig.truth(name)
    target = lim.max_deg - 0.05 * (lim.max_deg - lim.min_deg)
    _move(rig, {name: target}, {name: 0.3 * lim.max_speed_deg_s})
    rig.advance(0.2)
    rig.device.inhibit_motion("guard tripped")
    rig.advance(1.0)
    p1 = rig.truth(name)
    rig.advance(0.5)
    assert rig.truth(name) == pytest.approx(p1, abs=1e-6)
    assert abs(p1 - target) > 0.2 * abs(target - start)


def test_direct_streaming_while_the_guard_is_tripped_is_refused():
    for kind in ("can", "dxl"):
        r = BUILDERS[kind]()
        try:
            name = r.names[0]
            r.device.set_control_mode(ControlMode.DIRECT, [name])
            start = r.device.position(name).value
            r.device.inhibit_motion("guard tripped")
            with pytest.raises(LimitError):
                r.device.move_direct({name: start + 0.1})
        finally:
            r.close()


def test_katana_calibration_while_the_guard_is_tripped_is_refused():
    """Calibration drives every motor to its mechanical stop: a motion like any other."""
    r = _katana_rig()
    try:
        r.device.inhibit_motion("guard tripped")
        sent = r.wire()
        with pytest.raises(LimitError, match="inhibited"):
            r.device.calibrate()
        assert r.wire() == sent
        assert r.device.calibrated
    finally:
        r.close()


def test_move_in_fault_is_refused(rig):
    sent = rig.wire()
    before = rig.positions()
    rig.device.fault("test: a fault reported by the device")
    with pytest.raises(DeviceFault):
        _move(rig, rig.targets(0.4))
    assert rig.wire() == sent
    rig.advance(0.3)
    assert rig.positions() == pytest.approx(before, abs=1e-9)


# ------------------------------------------------------------------ the collection loop trips the interlock


def test_a_guard_stop_inhibits_every_motion_driver_until_the_retreat_is_done(tmp_path):
    """The placer is driven at the head while the humanoid turns: the guard stops the move. From then
    on, until the retreat is over, every motion driver refuses a stray command; afterwards all of
    them move again."""
    import numpy as np

    from controller.collect import CollectConfig, CollectionDevices, Collector
    from drivers import description as kin
    from drivers.workcell import open_workcell
    from tools.collect_rp import measured_placer_base

    wc = open_workcell("sim", sim_options={"seed": 11, "renderer": "auto", "katana_calibrated": True})
    try:
        wc.activate()
        wc.root_T_placer_base = measured_placer_base(wc)[0]
        c = Collector(CollectionDevices.from_workcell(wc), CollectConfig(samples=1), tmp_path / "unused")

        def ik(p_root):
            b = kin.invert_transform(wc.root_T_placer_base)
            return kin.katana_ik(kin.NOMINAL_KATANA, b[:3, :3] @ np.asarray(p_root) + b[:3, 3])

        rp = np.array([-0.36, -0.06, 0.05])
        look = c.gaze.look_at(dict(c.arm_pose), rp)
        c.move({n: look[n] for n in c.h_names}, ik(rp))
        look = c.gaze.look_at({**c.arm_pose, "torso_yaw": -20.0}, rp)
        pose = {n: look[n] for n in c.h_names}
        head = c.gaze.head_frame({**c.fixed_deg, **pose})[:3, 3]
        devices = c.dev.devices()
        seen = []
        plan = c.guard.retreat_plan

        def retreat_plan(*args, **kwargs):
            seen.append([d.motion_inhibited for d in devices])
            for d in devices:  # a stray command to any robot, with the guard tripped
                name = d.joint_names[0] if hasattr(d, "joint_names") else "katana_m1"
                with pytest.raises(LimitError, match="inhibited"):
                    d.move_to({name: 0.0})
            return plan(*args, **kwargs)

        c.guard.retreat_plan = retreat_plan
        wc.placer.move_to(ik(head + np.array([-0.08, 0.0, -0.02])))  # something else drives it at the face
        wc.clock.sleep(0.4)
        c.move(pose, None)
        assert c.counts.collisions_avoided == 1 and c.counts.retreats == 1
        assert seen and all(seen[0]), seen  # every driver was inhibited when the retreat was planned
        assert all(d.motion_inhibited is None for d in devices)  # released after the retreat
        assert wc.host.ground_truth.contact_events == []
    finally:
        wc.close()
