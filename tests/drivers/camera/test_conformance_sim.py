"""The camera conformance suite against the simulated camera (lockstep clock), lazy and eager."""

from __future__ import annotations

import pytest
from conformance_camera import CameraBackend, CameraConformance

from drivers.base import ManualClock
from sim_devices.cameras import SimCamera, checkerboard_source


class TestSimCameraLazy(CameraConformance):
    @pytest.fixture
    def backend(self):
        clock = ManualClock(100.0)
        return CameraBackend(SimCamera("sim-left", checkerboard_source(), clock, phase_s=0.004), clock)


class TestSimCameraEager(CameraConformance):
    @pytest.fixture
    def backend(self):
        clock = ManualClock()
        cam = SimCamera("sim-right", checkerboard_source(), clock, render="eager", sizes=((320, 240),))
        return CameraBackend(cam, clock, 320, 240, "BGR3", 15.0)
