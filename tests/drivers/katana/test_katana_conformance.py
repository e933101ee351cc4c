"""The placer-arm conformance suite against the Katana driver and its emulated controller on a pty."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from conformance_placer import PlacerConformance, PlacerHarness  # noqa: E402
from katana_rig import PARK_DEG, make_rig  # noqa: E402

from drivers.base import MonotonicClock  # noqa: E402
from drivers.katana import KatanaArm, KatanaConfig  # noqa: E402


def _poses(spread_deg: float) -> list[dict[str, float]]:
    a = {n: PARK_DEG[n] + spread_deg for n in ("katana_m1", "katana_m3", "katana_m4", "katana_m5")}
    a["katana_m2"] = PARK_DEG["katana_m2"] - spread_deg
    b = {n: v + (spread_deg if n != "katana_m2" else -spread_deg) for n, v in a.items()}
    return [a, b]


class TestLockstepEmulated(PlacerConformance):
    """ManualClock: the arm's waits advance the emulated world; bytes paced at 57600 baud."""

    @pytest.fixture
    def placer_harness(self):
        rig = make_rig()
        yield PlacerHarness(arm=rig.arm, clock=rig.clock, poses=_poses(40.0), calibrated=False,
                            true_motors_deg=rig.truth, trigger_crash=rig.collide, tolerance_deg=0.05)
        rig.close()


class TestRealtimeEmulated(PlacerConformance):
    """MonotonicClock: the same driver in real time, the controller calibrated beforehand."""

    @pytest.fixture
    def placer_harness(self):
        rig = make_rig(realtime=True, calibrated=True, poll_period_s=0.02)
        yield PlacerHarness(arm=rig.arm, clock=rig.clock, poses=_poses(12.0), calibrated=True, check_calibration=False,
                            true_motors_deg=rig.truth, trigger_crash=rig.collide, tolerance_deg=0.05,
                            move_timeout_s=10.0)
        rig.close()


@pytest.mark.hardware
@pytest.mark.skipif("KATANA_PORT" not in os.environ, reason="set KATANA_PORT to run against a real Katana")
class TestHardware(PlacerConformance):
    """A real arm: KATANA_PORT=/dev/ttyUSB0; the poses are small moves around the parking pose."""

    @pytest.fixture
    def placer_harness(self):
        arm = KatanaArm(KatanaConfig(port=os.environ["KATANA_PORT"]), MonotonicClock())
        arm.connect()
        yield PlacerHarness(arm=arm, clock=arm.clock, poses=_poses(5.0), calibrated=False, move_timeout_s=30.0)
        arm.close()
