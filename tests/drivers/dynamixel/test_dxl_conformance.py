"""The joints conformance suite against the Dynamixel driver and the emulated XM430 chain on a pty."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from conformance_joints import JointsConformance, JointsHarness  # noqa: E402
from dxl_rig import DxlRig, make_rig  # noqa: E402

from drivers.dynamixel import control_table as ct  # noqa: E402


def _harness(rig: DxlRig) -> JointsHarness:
    def make_stale(names):
        for n in names:
            rig.chain.set_silent(rig.config.joints[n].id, True)
        return list(names)

    def restore():
        for s in rig.config.joints.values():
            rig.chain.set_silent(s.id, False)

    return JointsHarness(
        device=rig.bus,
        clock=rig.clock,
        true_position_deg=rig.bank.joint_position_deg,
        limits={n: (s.min_deg, s.max_deg, s.max_speed_deg_s) for n, s in rig.config.joints.items()},
        make_stale=make_stale,
        restore=restore,
        stale_after_s=rig.config.stale_after_s,
        tolerance_deg=ct.DEG_PER_PULSE,  # one encoder pulse
    )


class TestLockstepPty(JointsConformance):
    @pytest.fixture
    def joints_harness(self):
        rig = make_rig()
        yield _harness(rig)
        rig.close()


class TestRealtimePty(JointsConformance):
    @pytest.fixture
    def joints_harness(self):
        rig = make_rig(realtime=True)
        yield _harness(rig)
        rig.close()
