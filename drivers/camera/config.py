"""Camera settings as a device profile states them, and how each camera type is opened.

More in ``docs/modules.md`` (section ``drivers.camera.config``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from drivers.base import Clock
from drivers.camera.base import Camera, StreamSettings
from drivers.camera.formats import BYTES_PER_PIXEL
from drivers.profile import register_device_type


@dataclass
class CameraConfig(StreamSettings):
    """The format, frame rate and buffer count asked for; the device may grant something else."""

    def validate(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"width_px, height_px: expected positive sizes, got {self.width_px}x{self.height_px}")
        if len(self.pixelformat) != 4 or not self.pixelformat.isascii():
            raise ValueError(f"pixelformat: expected a 4-character FourCC such as 'YUYV', got {self.pixelformat!r}")
        if self.pixelformat not in BYTES_PER_PIXEL:
            raise ValueError(f"pixelformat: expected one of {', '.join(BYTES_PER_PIXEL)}, got {self.pixelformat!r}")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps: expected a finite number > 0, got {self.fps}")
        if not 1 <= self.buffers <= 32:
            raise ValueError(f"buffers: expected 1..32, got {self.buffers}")
        if not (math.isfinite(self.timestamp_delay_s) and 0.0 <= self.timestamp_delay_s < 1.0):
            raise ValueError(f"timestamp_delay_s: expected a delay in [0, 1) s, got {self.timestamp_delay_s}")


@dataclass
class V4L2CameraConfig(CameraConfig):
    """A V4L2 device: ``device`` is a path (``/dev/video0``) or an index."""

    device: str | int = "/dev/video0"
    timestamps: Literal["driver", "clock"] = "driver"


@dataclass
class VirtualCameraConfig(CameraConfig):
    """A camera published in this process under ``node``."""

    node: str = ""

    def validate(self) -> None:
        super().validate()
        if not self.node:
            raise ValueError("node: expected the name of a video node, got an empty string")


@dataclass
class NetworkCameraConfig(CameraConfig):
    """A network camera streaming MJPEG over HTTP (an IP camera, YARP's mjpeg carrier): ``url`` is the
    stream, opened with OpenCV's FFmpeg backend. Frames are stamped on arrival (the clock)."""

    url: str = ""

    def validate(self) -> None:
        super().validate()
        if not self.url.startswith(("http://", "https://", "rtsp://", "${")):  # "${sim.x}": filled in by the host
            raise ValueError(f"url: expected an http://, https:// or rtsp:// stream address, got {self.url!r}")


@dataclass
class StereoConfig:
    """Which cameras form the stereo pair and how far apart (s) their timestamps may be."""

    left: str = "left"
    right: str = "right"
    max_skew_s: float = 0.005
    max_pending: int = 2

    def validate(self) -> None:
        if self.left == self.right:
            raise ValueError(f"left, right: the two eyes must be different cameras, both are {self.left!r}")
        if not 0 <= self.max_skew_s < 1.0:
            raise ValueError(f"max_skew_s: expected a skew in [0, 1) s, got {self.max_skew_s}")
        if self.max_pending < 1:
            raise ValueError(f"max_pending: expected >= 1, got {self.max_pending}")


def open_v4l2_camera(config: V4L2CameraConfig, *, name: str, clock: Clock) -> Camera:
    from drivers.camera.opencv import OpenCVCamera

    return OpenCVCamera(config.device, name=name, clock=clock, timestamps=config.timestamps)


def open_network_camera(config: NetworkCameraConfig, *, name: str, clock: Clock) -> Camera:
    import cv2

    from drivers.camera.opencv import OpenCVCamera

    return OpenCVCamera(config.url, name=name, clock=clock, api=cv2.CAP_FFMPEG, timestamps="clock")


def open_virtual_camera(config: VirtualCameraConfig, *, name: str, clock: Clock) -> Camera:
    from drivers.camera.virtual import open_node

    return open_node(config.node)


register_device_type("v4l2", V4L2CameraConfig, kind="camera", build=open_v4l2_camera, replace=True)
register_device_type("virtual", VirtualCameraConfig, kind="camera", build=open_virtual_camera, replace=True)
register_device_type("network", NetworkCameraConfig, kind="camera", build=open_network_camera, replace=True)
