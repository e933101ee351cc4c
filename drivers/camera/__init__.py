"""V4L2-style cameras: format negotiation, a buffer queue, timestamped frames, and stereo pairing.

``Camera`` is the interface (``base.py``); ``OpenCVCamera`` the real backend on ``/dev/video*``
(``opencv.py``); ``virtual`` publishes in-process cameras by name; ``StereoCamera`` pairs two
cameras' frames by timestamp (``stereo.py``).
"""

from drivers.camera.base import (
    BYTES_PER_PIXEL,
    DEFAULT_DEQUEUE_TIMEOUT_S,
    STREAM_FLAGS,
    BufferFlag,
    BufferQueue,
    Camera,
    CameraStats,
    Capability,
    CapabilityFlag,
    Format,
    FormatDescription,
    Frame,
    StreamSettings,
    fourcc,
    fourcc_str,
    start_camera,
)
from drivers.camera.config import CameraConfig, StereoConfig, V4L2CameraConfig, VirtualCameraConfig
from drivers.camera.stereo import StereoCamera, StereoPair, StereoStats

__all__ = [
    "BYTES_PER_PIXEL",
    "DEFAULT_DEQUEUE_TIMEOUT_S",
    "STREAM_FLAGS",
    "BufferFlag",
    "BufferQueue",
    "Camera",
    "CameraConfig",
    "CameraStats",
    "Capability",
    "CapabilityFlag",
    "Format",
    "FormatDescription",
    "Frame",
    "StereoCamera",
    "StereoConfig",
    "StereoPair",
    "StereoStats",
    "StreamSettings",
    "V4L2CameraConfig",
    "VirtualCameraConfig",
    "fourcc",
    "fourcc_str",
    "start_camera",
]
