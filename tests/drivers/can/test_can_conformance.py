"""The joints conformance suite against the CAN driver: lockstep virtual bus, realtime, and SLCAN."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from can_rig import Rig, make_rig  # noqa: E402
from conformance_joints import JointsConformance, JointsHarness  # noqa: E402


def _harness(rig: Rig) -> JointsHarness:
    return JointsHarness(
        device=rig.bus,
        clock=rig.clock,
        true_position_deg=rig.bank.joint_position_deg,
        limits={n: (s.min_deg, s.max_deg, s.max_speed_deg_s) for n, s in rig.config.joints.items()},
        make_stale=rig.silence,
        restore=rig.unsilence,
        stale_after_s=rig.config.stale_after_s,
        tolerance_deg=0.05,
    )


class TestLockstepVirtual(JointsConformance):
    @pytest.fixture
    def joints_harness(self):
        rig = make_rig()
        assert rig.bus.receive_mode == "poll"
        yield _harness(rig)
        rig.close()


class TestRealtimeVirtual(JointsConformance):
    @pytest.fixture
    def joints_harness(self):
        rig = make_rig(realtime=True, stale_after_s=0.25)
        assert rig.bus.receive_mode == "thread"
        yield _harness(rig)
        rig.close()


class TestSlcanInProcess(JointsConformance):
    """python-can's own ``slcan`` interface against the emulated adapter on a pty."""

    @pytest.fixture
    def joints_harness(self):
        rig = make_rig(slcan=True, stale_after_s=0.25, reply_timeout_s=0.05)
        yield _harness(rig)
        rig.close()
