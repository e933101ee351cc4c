"""V4L2-style cameras: format negotiation, a buffer queue, timestamped frames, and stereo pairing.

``Camera`` (``base.py``), ``OpenCVCamera`` (``opencv.py``), cameras by name (``virtual.py``), ``StereoCamera``.
"""

from drivers.camera.base import DEFAULT_DEQUEUE_TIMEOUT_S, Camera, StreamSettings, start_camera
from drivers.camera.buffers import BufferQueue, CameraStats, Frame
from drivers.camera.config import CameraConfig, StereoConfig, V4L2CameraConfig, VirtualCameraConfig
from drivers.camera.formats import (
    BYTES_PER_PIXEL,
    STREAM_FLAGS,
    BufferFlag,
    Capability,
    CapabilityFlag,
    Format,
    FormatDescription,
    fourcc,
    fourcc_str,
)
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
