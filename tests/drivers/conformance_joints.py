"""Conformance suite for joint buses (CAN, Dynamixel, ...): the same checks against every backend.

A joints device offers ``joint_names``, ``positions(names=None) -> dict[str, Reading]`` (degrees),
``position(name)``, ``is_stale(name)``, ``move_to(targets_deg, speeds_deg_s=None)``, ``stop()``,
plus the ``drivers.base.Device`` lifecycle. Stale data raises a ``DeviceTimeout``; targets outside
the joint limits and speeds over the limit raise ``LimitError`` (the device must be configured to
refuse, not clamp); unknown joints raise ``KeyError``.

Use it by subclassing :class:`JointsConformance` in a test module and providing a fixture named
``joints_harness`` that yields a :class:`JointsHarness` around a connected, not yet active device::

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/drivers
    from conformance_joints import JointsConformance, JointsHarness

    class TestMyBus(JointsConformance):
        @pytest.fixture
        def joints_harness(self):
            ...
            yield JointsHarness(device=bus, clock=clock, true_position_deg=plant.joint_position_deg, ...)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import pytest

from drivers.base import DeviceError, DeviceTimeout, LimitError, NotConnectedError


@dataclass
class JointsHarness:
    """A connected joints device and the handles the suite needs to judge it."""

    device: Any
    clock: Any  # drivers.base.Clock the device runs on (sleep advances a lockstep world)
    true_position_deg: Callable[[str], float]
    limits: Mapping[str, tuple[float, float, float]]  # name -> (min_deg, max_deg, max_speed_deg_s)
    make_stale: Callable[[Sequence[str]], Sequence[str]]  # stop data for these joints; returns all affected
    restore: Callable[[], None]  # undo make_stale
    stale_after_s: float
    tolerance_deg: float = 0.05

    def advance(self, dt_s: float, step_s: float = 0.01) -> None:
        t_end = self.clock.now() + dt_s
        while self.clock.now() < t_end - 1e-12:
            self.clock.sleep(min(step_s, t_end - self.clock.now()))

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.01) -> bool:
        t_end = self.clock.now() + timeout_s
        while True:
            if predicate():
                return True
            if self.clock.now() >= t_end:
                return False
            self.clock.sleep(step_s)


def _targets(h: JointsHarness, fraction: float) -> dict[str, float]:
    out = {}
    for name, (lo, hi, _) in h.limits.items():
        out[name] = lo + fraction * (hi - lo)
    return out


class JointsConformance:
    """The checks; a subclass supplies the ``joints_harness`` fixture."""

    def test_joint_names(self, joints_harness: JointsHarness) -> None:
        assert set(joints_harness.device.joint_names) == set(joints_harness.limits)

    def test_reads_every_joint_fresh_and_true(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        h.advance(0.02)
        readings = h.device.positions()
        assert set(readings) == set(h.limits)
        now = h.clock.now()
        for name, r in readings.items():
            assert not h.device.is_stale(name)
            assert r.timestamp <= now + 1e-9
            assert now - r.timestamp <= h.stale_after_s
            assert math.isclose(r.value, h.true_position_deg(name), abs_tol=h.tolerance_deg), name
            assert h.device.position(name).value == pytest.approx(r.value, abs=h.tolerance_deg)

    def test_readings_advance(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        first = h.device.positions()

        def all_newer() -> bool:
            try:
                latest = h.device.positions()
            except DeviceTimeout:
                return False
            return all(latest[n].sequence > first[n].sequence for n in h.limits)

        assert h.wait_until(all_newer, timeout_s=2.0)
        second = h.device.positions()
        for name in h.limits:
            assert second[name].sequence > first[name].sequence
            assert second[name].timestamp > first[name].timestamp

    def test_move_and_arrive(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        h.device.activate()
        start = {n: r.value for n, r in h.device.positions().items()}
        targets = _targets(h, 0.3)
        speeds = {n: 0.5 * vmax for n, (_, _, vmax) in h.limits.items()}
        h.device.move_to(targets, speeds)
        duration = max(abs(targets[n] - start[n]) / speeds[n] for n in targets)

        def arrived() -> bool:
            try:
                pos = h.device.positions()
            except DeviceTimeout:  # a late frame under load is not what this test judges
                return False
            return all(abs(pos[n].value - targets[n]) <= h.tolerance_deg for n in targets)

        assert h.wait_until(arrived, timeout_s=2.0 * duration + 1.0)
        for n, t in targets.items():
            assert h.true_position_deg(n) == pytest.approx(t, abs=h.tolerance_deg)
        if hasattr(h.device, "motion_done"):
            assert h.wait_until(h.device.motion_done, timeout_s=5.0)

    def test_move_requires_active(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        with pytest.raises(DeviceError):
            h.device.move_to(_targets(h, 0.6))

    def test_out_of_limits_refused_and_nothing_moves(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        h.device.activate()
        names = list(h.limits)
        a, b = names[0], names[-1]
        before = {n: h.true_position_deg(n) for n in names}
        lo_a, hi_a, _ = h.limits[a]
        lo_b, hi_b, _ = h.limits[b]
        valid_b = lo_b + 0.7 * (hi_b - lo_b)
        for bad in (hi_a + 1.0, lo_a - 1.0, float("nan"), float("inf")):
            with pytest.raises(LimitError):
                h.device.move_to({b: valid_b, a: bad})
        h.advance(0.3)
        for n in names:
            assert h.true_position_deg(n) == pytest.approx(before[n], abs=1e-6), n

    def test_overspeed_refused(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        h.device.activate()
        name = next(iter(h.limits))
        lo, hi, vmax = h.limits[name]
        before = h.true_position_deg(name)
        for bad in (1.5 * vmax, -1.0, 0.0, float("nan")):
            with pytest.raises(LimitError):
                h.device.move_to({name: lo + 0.8 * (hi - lo)}, {name: bad})
        h.advance(0.2)
        assert h.true_position_deg(name) == pytest.approx(before, abs=1e-6)

    def test_unknown_joint(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        with pytest.raises(KeyError):
            h.device.position("no_such_joint")
        h.device.activate()
        with pytest.raises(KeyError):
            h.device.move_to({"no_such_joint": 0.0})

    def test_stale_detected_and_recovered(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        name = next(iter(h.limits))
        affected = set(h.make_stale([name]))
        assert name in affected
        try:
            h.advance(3 * h.stale_after_s)
            assert h.device.is_stale(name)
            with pytest.raises(DeviceTimeout):
                h.device.position(name)
            with pytest.raises(DeviceTimeout):
                h.device.positions()
            for other in set(h.limits) - affected:
                assert h.wait_until(lambda o=other: not h.device.is_stale(o), timeout_s=5.0)
                h.device.position(other)
            h.device.activate()
            lo, hi, _ = h.limits[name]
            with pytest.raises(DeviceTimeout):
                h.device.move_to({name: lo + 0.5 * (hi - lo)})
        finally:
            h.restore()
        assert h.wait_until(lambda: not h.device.is_stale(name), timeout_s=5.0)
        assert h.device.position(name).value == pytest.approx(h.true_position_deg(name), abs=h.tolerance_deg)

    def test_stop_halts_a_move(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        h.device.activate()
        name = next(iter(h.limits))
        lo, hi, vmax = h.limits[name]
        start = h.device.position(name).value
        target = hi - 0.05 * (hi - lo) if start < (lo + hi) / 2 else lo + 0.05 * (hi - lo)
        speed = 0.25 * vmax
        h.device.move_to({name: target}, {name: speed})
        h.advance(0.3 * abs(target - start) / speed)
        h.device.stop()
        h.advance(0.5)
        p1 = h.true_position_deg(name)
        h.advance(0.3)
        p2 = h.true_position_deg(name)
        assert p2 == pytest.approx(p1, abs=1e-6)
        assert abs(p1 - target) > 0.2 * abs(target - start)
        assert abs(p1 - start) > 0.05 * abs(target - start)

    def test_closed_device_refuses(self, joints_harness: JointsHarness) -> None:
        h = joints_harness
        h.device.close()
        with pytest.raises(NotConnectedError):
            h.device.positions()
        with pytest.raises(DeviceError):
            h.device.move_to(_targets(h, 0.5))
