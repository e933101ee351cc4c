"""Conformance suite for the placer-arm interface (``drivers.katana.PlacerArm``), against every backend.

A placer arm identifies itself, calibrates, reads its motor angles (degrees, timestamped readings),
moves and reports arrival, refuses targets outside its limits and speeds over them (``LimitError``,
nothing moves), reports a crash (``DeviceFault``, ``crashed()``) and clears it (``clear_crash()``).

Use it by subclassing :class:`PlacerConformance` and providing a fixture ``placer_harness`` that
yields a :class:`PlacerHarness` around a connected, not yet active arm::

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/drivers
    from conformance_placer import PlacerConformance, PlacerHarness

On real hardware, leave ``true_motors_deg`` and ``trigger_crash`` as ``None`` (the checks that need
them are skipped) and give ``poses`` that are safe in the lab.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import pytest

from drivers.base import DeviceError, DeviceFault, DeviceState, LimitError, NotConnectedError


@dataclass
class PlacerHarness:
    arm: Any  # a connected PlacerArm, not active
    clock: Any  # the Clock the arm waits on
    poses: Sequence[Mapping[str, float]]  # at least two safe target poses (motor -> deg), distinct
    calibrated: bool = False  # the arm is already calibrated (moves need no calibrate() first)
    check_calibration: bool = True  # run the (slow) calibration check
    true_motors_deg: Callable[[], Mapping[str, float]] | None = None  # simulation truth, if any
    trigger_crash: Callable[[], None] | None = None  # make the arm collide now (simulation)
    tolerance_deg: float = 0.05
    move_timeout_s: float = 30.0
    extra: dict = field(default_factory=dict)

    def ready(self) -> None:
        """Calibrated and active."""
        if not self.arm.calibrated:
            self.arm.calibrate()
        self.arm.activate()

    def at_first_pose(self) -> tuple[Mapping[str, float], Mapping[str, float]]:
        """Ready, and arrived at the first pose; returns the first two poses."""
        self.ready()
        a, b = self.poses[0], self.poses[1]
        self.arm.move_to(a)
        self.arm.wait_arrived(timeout_s=self.move_timeout_s)
        return a, b

    def advance(self, dt_s: float, step_s: float = 0.02) -> None:
        t_end = self.clock.now() + dt_s
        while self.clock.now() < t_end - 1e-12:
            self.clock.sleep(min(step_s, t_end - self.clock.now()))

    def truth(self) -> Mapping[str, float] | None:
        return None if self.true_motors_deg is None else dict(self.true_motors_deg())


def _assert_close(a: Mapping[str, float], b: Mapping[str, float], tol: float) -> None:
    for name, v in b.items():
        assert a[name] == pytest.approx(v, abs=tol), name


class PlacerConformance:
    """The checks; a subclass supplies the ``placer_harness`` fixture."""

    def test_identify(self, placer_harness: PlacerHarness) -> None:
        ident = placer_harness.arm.identify()
        assert ident.model
        assert isinstance(ident.firmware_version, int)
        assert ident.identification
        assert len(ident.motor_versions) == len(placer_harness.arm.motor_names)

    def test_limits_cover_the_poses(self, placer_harness: PlacerHarness) -> None:
        limits = placer_harness.arm.motor_limits_deg()
        assert set(placer_harness.arm.motor_names) <= set(limits)
        for pose in placer_harness.poses:
            for name, deg in pose.items():
                lo, hi = limits[name]
                assert lo < deg < hi, name

    def test_refuses_to_move_before_calibration(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        if h.calibrated:
            pytest.skip("this arm was calibrated before the test")
        assert not h.arm.calibrated
        before = h.truth()
        with pytest.raises(DeviceError):
            h.arm.activate()
            h.arm.move_to(h.poses[0])
        h.advance(0.5)
        if before is not None:
            _assert_close(h.truth(), before, 1e-6)

    def test_calibrate_then_read_true_angles(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        if not h.check_calibration:
            pytest.skip("calibration is checked on another backend")
        h.arm.calibrate()
        assert h.arm.calibrated
        r = h.arm.read_positions_deg()
        assert set(h.arm.motor_names) <= set(r.value)
        assert r.timestamp == pytest.approx(h.clock.now(), abs=0.5)
        if h.true_motors_deg is not None:
            _assert_close(r.value, h.truth(), h.tolerance_deg)

    def test_readings_are_timestamped_and_sequenced(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        h.ready()
        r1 = h.arm.read_positions_deg()
        h.advance(0.1)
        r2 = h.arm.read_positions_deg()
        assert r2.sequence > r1.sequence
        assert r2.timestamp > r1.timestamp
        assert r2.timestamp <= h.clock.now() + 1e-9

    def test_move_and_arrive(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        h.ready()
        for pose in h.poses[:2]:
            current = h.arm.read_positions_deg().value
            h.arm.move_to(pose)
            if any(abs(current[n] - v) > 1.0 for n, v in pose.items()):
                assert h.arm.is_moving()
            r = h.arm.wait_arrived(timeout_s=h.move_timeout_s)
            _assert_close(r.value, pose, h.tolerance_deg)
            assert not h.arm.is_moving()
            if h.true_motors_deg is not None:
                _assert_close(h.truth(), pose, h.tolerance_deg)

    def test_slow_move_takes_longer(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        a, b = h.at_first_pose()
        t0 = h.clock.now()
        h.arm.move_to(b)
        h.arm.wait_arrived(timeout_s=h.move_timeout_s)
        fast = h.clock.now() - t0
        slow_speed = {n: 0.1 * h.arm.max_speed_deg_s(n) for n in b}
        t0 = h.clock.now()
        h.arm.move_to(a, slow_speed)
        h.arm.wait_arrived(timeout_s=4 * h.move_timeout_s)
        assert h.clock.now() - t0 > 1.5 * fast

    def test_limits_refused_and_nothing_moves(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        h.ready()
        limits = h.arm.motor_limits_deg()
        before = h.arm.read_positions_deg().value
        truth = h.truth()
        name = next(iter(h.poses[0]))
        lo, hi = limits[name]
        good = dict(h.poses[0])
        for bad in (hi + 1.0, lo - 1.0, math.nan, math.inf):
            with pytest.raises(LimitError):
                h.arm.move_to({**good, name: bad})
        for bad_speed in (1.5 * h.arm.max_speed_deg_s(name), 0.0, -5.0, math.nan):
            with pytest.raises(LimitError):
                h.arm.move_to(good, {name: bad_speed})
        with pytest.raises(LimitError):
            h.arm.move_to({"no_such_motor": 0.0})
        h.advance(0.5)
        _assert_close(h.arm.read_positions_deg().value, before, h.tolerance_deg)
        if truth is not None:
            _assert_close(h.truth(), truth, 1e-6)

    def test_tighter_limits_are_enforced(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        h.ready()
        name, deg = next(iter(h.poses[0].items()))
        h.arm.set_limits(name, deg - 1.0, deg + 1.0)
        with pytest.raises(LimitError):
            h.arm.move_to({name: deg + 2.0})
        lo, hi = h.arm.motor_limits_deg()[name]
        assert (lo, hi) == (pytest.approx(deg - 1.0), pytest.approx(deg + 1.0))
        with pytest.raises(LimitError):
            h.arm.set_limits(name, -1e4, 1e4)  # wider than the hardware

    def test_stop_halts_a_move(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        a, b = h.at_first_pose()
        slow = {n: 0.3 * h.arm.max_speed_deg_s(n) for n in b}
        h.arm.move_to(b, slow)
        h.advance(0.6)
        h.arm.stop()
        h.advance(1.0)
        p1 = h.arm.read_positions_deg().value
        h.advance(0.3)
        p2 = h.arm.read_positions_deg().value
        _assert_close(p2, p1, h.tolerance_deg)
        assert not h.arm.is_moving()
        assert any(abs(p1[n] - b[n]) > 1.0 for n in b), "stop() did not stop the move"

    def test_crash_reported_and_cleared(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        if h.trigger_crash is None:
            pytest.skip("no way to make this arm collide")
        a, b = h.at_first_pose()
        h.arm.move_to(b, {n: 0.3 * h.arm.max_speed_deg_s(n) for n in b})
        h.advance(0.4)
        h.trigger_crash()
        with pytest.raises(DeviceFault):
            h.arm.wait_arrived(timeout_s=h.move_timeout_s)
        assert h.arm.crashed()
        assert h.arm.state is DeviceState.FAULT
        with pytest.raises(DeviceFault):
            h.arm.move_to(a)
        h.advance(1.0)
        held = h.arm.read_positions_deg().value
        assert any(abs(held[n] - b[n]) > 1.0 for n in b), "the crashed arm kept moving to its target"
        h.arm.clear_crash()
        assert not h.arm.crashed()
        assert h.arm.state is DeviceState.CONNECTED
        h.arm.activate()
        h.arm.move_to(a)
        r = h.arm.wait_arrived(timeout_s=h.move_timeout_s)
        _assert_close(r.value, a, h.tolerance_deg)

    def test_closed_arm_refuses(self, placer_harness: PlacerHarness) -> None:
        h = placer_harness
        h.arm.close()
        with pytest.raises(NotConnectedError):
            h.arm.identify()
        with pytest.raises(DeviceError):
            h.arm.move_to(h.poses[0])
