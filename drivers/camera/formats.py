"""The V4L2 vocabulary a camera speaks: buffer and capability flags, fourcc codes, pixel formats and
what a device says it can do."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class BufferFlag(enum.IntFlag):
    """``v4l2_buffer.flags`` bits (kernel values)."""

    MAPPED = 0x1
    QUEUED = 0x2
    DONE = 0x4
    ERROR = 0x40
    TIMESTAMP_MONOTONIC = 0x2000
    TIMESTAMP_COPY = 0x4000
    TSTAMP_SRC_SOE = 0x10000  # start of exposure; absent = end of frame (TSTAMP_SRC_EOF = 0)


#: The flags every frame of a monotonic, end-of-frame stamped stream carries.
STREAM_FLAGS = BufferFlag.MAPPED | BufferFlag.DONE | BufferFlag.TIMESTAMP_MONOTONIC


class CapabilityFlag(enum.IntFlag):
    """``v4l2_capability.capabilities`` bits used here."""

    VIDEO_CAPTURE = 0x1
    READWRITE = 0x01000000
    STREAMING = 0x04000000
    DEVICE_CAPS = 0x80000000


def fourcc(code: str) -> int:
    """The 32-bit FourCC of a 4-character pixel format code (``"YUYV"`` -> 0x56595559)."""
    if len(code) != 4 or not code.isascii():
        raise ValueError(f"pixel format must be 4 ASCII characters, got {code!r}")
    b = code.encode("ascii")
    return b[0] | b[1] << 8 | b[2] << 16 | b[3] << 24


def fourcc_str(value: int) -> str:
    """The 4-character code of a FourCC integer (0x56595559 -> ``"YUYV"``)."""
    value = int(value) & 0xFFFFFFFF
    return "".join(chr((value >> (8 * i)) & 0xFF) for i in range(4))


#: Bytes per pixel of the uncompressed formats this toolkit handles (0 = compressed).
BYTES_PER_PIXEL = {"BGR3": 3, "RGB3": 3, "YUYV": 2, "UYVY": 2, "GREY": 1, "MJPG": 0, "JPEG": 0}


@dataclass(frozen=True, slots=True)
class Format:
    """A negotiated image format (``v4l2_pix_format``); ``sizeimage`` is 0 when compressed and unknown."""

    width_px: int
    height_px: int
    pixelformat: str = "BGR3"
    bytesperline: int = 0
    sizeimage: int = 0

    @staticmethod
    def make(width_px: int, height_px: int, pixelformat: str = "BGR3") -> Format:
        w, h = int(width_px), int(height_px)
        bpp = BYTES_PER_PIXEL.get(pixelformat, 0)
        return Format(w, h, pixelformat, bpp * w, bpp * w * h)

    def __str__(self) -> str:
        return f"{self.width_px}x{self.height_px} {self.pixelformat}"


@dataclass(frozen=True, slots=True)
class FormatDescription:
    """One entry of ``VIDIOC_ENUM_FMT`` with its discrete frame sizes (``ENUM_FRAMESIZES``)."""

    pixelformat: str
    description: str
    sizes: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True, slots=True)
class Capability:
    """``VIDIOC_QUERYCAP``: who the device is and what it can do."""

    driver: str
    card: str
    bus_info: str
    version: int
    capabilities: int
    device_caps: int
    formats: tuple[FormatDescription, ...] = ()

    @property
    def can_stream(self) -> bool:
        return bool(self.device_caps & CapabilityFlag.STREAMING) and bool(
            self.device_caps & CapabilityFlag.VIDEO_CAPTURE
        )
