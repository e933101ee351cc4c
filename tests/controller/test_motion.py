"""The guarded motion's parts on fake devices: placer routes, profiled speeds, streaming, checks, recovery."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from controller.motion import (
    DeviceRecovery,
    DeviceSet,
    GuardedMotion,
    MotionError,
    MotionSettings,
    MoveRefused,
    setpoint_sink,
    synchronised_speeds,
)
from controller.trajectory import MotionLimits, plan
from drivers.base import DeviceError, DeviceState, ManualClock

P = ("m1", "m2")
H = ("neck",)


def _limits(names, vmax=10.0) -> MotionLimits:
    n = len(names)
    return MotionLimits(names, [-90.0] * n, [90.0] * n, [vmax] * n, [50.0] * n, [500.0] * n)


class FakePlacer:
    def __init__(self, at: dict[str, float]) -> None:
        self.at = dict(at)
        self.sent: list[tuple[dict, dict]] = []
        self.waits = 0
        self.state = DeviceState.ACTIVE

    def read_positions_deg(self):
        return SimpleNamespace(value=dict(self.at))

    def move_to(self, targets, speeds=None):
        self.sent.append((dict(targets), dict(speeds or {})))
        self.at.update(targets)

    def wait_arrived(self, timeout_s: float):
        self.waits += 1
        return SimpleNamespace(value=dict(self.at))


class FakeJoints:
    joint_names = H

    def positions(self):
        return {"neck": SimpleNamespace(value=0.0, timestamp=0.0)}

    def move_to(self, targets, speeds=None):
        pass


class FakeGuard:
    """Refuses the placer legs ``refuse(start_m1, target_m1)`` names."""

    def __init__(self, refuse=lambda a, b: False) -> None:
        self.refuse = refuse

    def check_plan(self, humanoid, placer, *, humanoid_pose=None, placer_pose=None, dt_s=None, **kw):
        ok = not self.refuse(float(placer.start_deg[0]), float(placer.target_deg[0]))
        return SimpleNamespace(ok=ok, min_pair=None, min_distance_m=0.1)


def _motion(guard, placer_at=None) -> tuple[GuardedMotion, FakePlacer]:
    placer = FakePlacer(placer_at or {"m1": 0.0, "m2": 0.0})
    dev = DeviceSet(clock=ManualClock(), joints=FakeJoints(), buses={}, placer=placer)
    return GuardedMotion(dev, guard, _limits(H), _limits(P)), placer


def test_synchronised_speeds_make_every_motor_arrive_together():
    s = synchronised_speeds({"m1": 0.0, "m2": 0.0}, {"m1": 30.0, "m2": -6.0}, {"m1": 10.0, "m2": 10.0})
    assert s["m1"] == pytest.approx(10.0)
    assert 30.0 / s["m1"] == pytest.approx(6.0 / s["m2"])
    slow = synchronised_speeds({"m1": 0.0, "m2": 0.0}, {"m1": 30.0, "m2": 0.1}, {"m1": 10.0, "m2": 10.0})
    assert slow["m2"] == 1.0  # the slowest useful speed
    assert synchronised_speeds({"m1": 1.0}, {"m1": 1.0}, {"m1": 10.0}) == {"m1": 1.0}


def test_placer_route_goes_straight_else_through_a_via_pose_else_nowhere():
    target = {"m1": 20.0, "m2": 5.0}
    park = {"m1": -40.0, "m2": 0.0}
    motion, _ = _motion(FakeGuard())
    assert motion.placer_route(target, via_deg=(park,)) == [target]
    motion, _ = _motion(FakeGuard(lambda a, b: True))
    assert motion.placer_route(target, via_deg=(park,)) is None
    motion, _ = _motion(FakeGuard(lambda a, b: (a, b) == (0.0, 20.0)))  # only the straight way is blocked
    assert motion.placer_route(target, via_deg=(park,)) == [park, target]
    assert motion.counts.plans_checked == 3 and motion.counts.plans_rejected == 1


def test_profiled_placer_moves_wait_for_every_leg_but_an_unwaited_last_one():
    motion, placer = _motion(FakeGuard())
    park, target = {"m1": -40.0, "m2": 0.0}, {"m1": 20.0, "m2": 5.0}
    motion.move_placer_profiled([park, target], wait=False)
    assert [t for t, _ in placer.sent] == [park, target] and placer.waits == 1
    _, speeds = placer.sent[0]
    assert speeds["m1"] == pytest.approx(0.6 * 10.0)  # the longest move at the share of its limit
    motion.move_placer_profiled([{"m1": 0.0, "m2": 0.0}], speed_deg_s=4.0)
    assert placer.waits == 2 and placer.sent[-1][1]["m1"] == pytest.approx(4.0)


def test_a_plan_the_guard_refuses_is_counted_and_never_started():
    guard = SimpleNamespace(check_plan=lambda *a, **k: SimpleNamespace(ok=False))
    motion, placer = _motion(guard)
    pair = motion.plan_pair(None, {"m1": 10.0})
    with pytest.raises(MoveRefused) as err:
        motion.check(pair)
    assert err.value.reason == "guard_rejected"
    assert (motion.counts.plans_checked, motion.counts.plans_rejected) == (1, 1)
    assert placer.sent == []


def test_a_streamed_move_commands_only_the_joints_it_changes_and_ends_at_full_speed():
    lim = _limits(P)
    move = plan(lim, [0.0, 5.0], [10.0, 5.0], label="placer")
    sent: list[tuple[dict, dict, bool]] = []
    sink = setpoint_sink(move, lambda t, s, f: sent.append((t, s, f)), lim.max_velocity_deg_s, 0.05)
    t = 0.0
    while not sent or not sent[-1][2]:
        sink(move.setpoint(t))
        t += 0.05
    assert all(set(targets) == {"m1"} for targets, _, _ in sent)
    assert sent[-1][0]["m1"] == pytest.approx(10.0) and sent[-1][1]["m1"] == 10.0
    assert all(1.0 <= s["m1"] <= 10.0 for _, s, _ in sent)


def test_recovery_gives_up_with_a_motion_error_when_a_device_stays_faulted():
    class Stuck:
        name = "placer"
        state = DeviceState.FAULT

        def crashed(self):
            return False

        def recover(self):
            raise DeviceError("still off the bus")

    clock = ManualClock()
    dev = SimpleNamespace(joints=FakeJoints(), placer=Stuck(), devices=lambda: [dev.placer])
    rec = DeviceRecovery(dev, clock, MotionSettings(recover_timeout_s=0.5))
    with pytest.raises(MotionError, match="placer: did not recover"):
        rec.recover()
    assert clock.now() >= 0.5
    assert rec.counts_of().recoveries == 0


def test_a_watched_run_the_monitor_stops_brakes_to_rest_short_of_its_target():
    motion, _ = _motion(FakeGuard())
    lim = _limits(H, vmax=20.0)
    move = plan(lim, [0.0], [60.0], label="arm")
    sent: list = []

    def monitor(t_s, setpoints):
        return "stop: too near" if t_s >= 1.0 else None

    res = motion.run_braked([move], [sent.append], [lim], monitor)
    assert not res.completed and res.stopped_by == "stop: too near"
    stopped_at = float(res.last_setpoints[0].position_deg[0])
    last = sent[-1]
    assert abs(float(last.velocity_deg_s[0])) < 1e-6  # at rest after the brake
    assert stopped_at <= float(last.position_deg[0]) < 60.0 - 1.0  # braked past the stop, short of the goal
    done = motion.run_braked([plan(lim, [0.0], [5.0])], [sent.append], [lim], None)
    assert done.completed


def test_a_move_backing_out_of_a_margin_is_stopped_only_when_a_pair_closes_in():
    from controller.motion import BackingOutWatch

    class Guard:
        pairs = [("hand", "block"), ("forearm", "table")]
        margins_m = np.array([0.03, 0.01])

        def distances(self, humanoid, placer):
            return np.array([[humanoid["hand_block"], humanoid["forearm_table"]]])

    watch = BackingOutWatch(Guard(), {"hand_block": 0.01, "forearm_table": 0.5}, {})  # 2 cm inside
    assert watch.closing_pair({"hand_block": 0.02, "forearm_table": 0.5}, {}) is None  # backing out
    assert watch.closing_pair({"hand_block": 0.009, "forearm_table": 0.5}, {}) is None  # within the tolerance
    assert watch.closing_pair({"hand_block": 0.005, "forearm_table": 0.5}, {}) == ("hand", "block")
    assert watch.closing_pair({"hand_block": 0.02, "forearm_table": 0.005}, {}) == ("forearm", "table")
