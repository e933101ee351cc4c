"""The camera conformance suite against every real ``/dev/video*`` device (skipped where there is none)."""

from __future__ import annotations

import pytest
from conformance_camera import CameraBackend, CameraConformance

from drivers.base import MonotonicClock
from drivers.camera.opencv import OpenCVCamera, list_video_devices

DEVICES = list_video_devices()

pytestmark = [
    pytest.mark.hardware,
    pytest.mark.skipif(not DEVICES, reason="no /dev/video* device on this machine"),
]


class TestV4L2Camera(CameraConformance):
    @pytest.fixture(params=DEVICES or ["/dev/video0"])
    def backend(self, request):
        clock = MonotonicClock()
        cam = OpenCVCamera(request.param, clock=clock)
        try:
            cam.connect()
        except Exception as exc:  # present but unusable (busy, metadata node, no permission)
            pytest.skip(f"{request.param}: {exc}")
        cam.close()
        return CameraBackend(cam, clock, 640, 480, "YUYV", 30.0)
