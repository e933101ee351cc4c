"""The camera conformance suite against real V4L2 devices (skipped where there is none).

The devices are the ``v4l2`` cameras of the profile given with ``--profile`` (when the test run
defines that option), otherwise every ``/dev/video*`` node of the machine.
"""

from __future__ import annotations

import pytest
from conformance_camera import CameraBackend, CameraConformance

from drivers.base import MonotonicClock
from drivers.camera.opencv import OpenCVCamera, list_video_devices


def _devices(config) -> list[tuple[str | int, int, int, str, float]]:
    profile = config.getoption("--profile", default=None)
    if profile:
        from drivers.profile import load_profile

        p = load_profile(profile)
        out = []
        for s in p.cameras.values():
            if s.type == "v4l2":
                c = s.config()
                out.append((c.device, c.width_px, c.height_px, c.pixelformat, c.fps))
        return out
    return [(d, 640, 480, "YUYV", 30.0) for d in list_video_devices()]


def pytest_generate_tests(metafunc):
    if "v4l2_device" in metafunc.fixturenames:
        devices = _devices(metafunc.config)
        metafunc.parametrize("v4l2_device", devices or [None], ids=[str(d[0]) for d in devices] or ["none"])


pytestmark = pytest.mark.hardware


class TestV4L2Camera(CameraConformance):
    @pytest.fixture
    def backend(self, v4l2_device):
        if v4l2_device is None:
            pytest.skip("no V4L2 device (no /dev/video* and no --profile with v4l2 cameras)")
        device, w, h, pf, fps = v4l2_device
        clock = MonotonicClock()
        cam = OpenCVCamera(device, clock=clock)
        try:
            cam.connect()
        except Exception as exc:  # present but unusable (busy, a metadata node, no permission)
            pytest.skip(f"{device}: {exc}")
        cam.close()
        return CameraBackend(cam, clock, w, h, pf, fps)
