"""The V4L2-style camera interface: capability, format negotiation, a buffer queue and timestamped frames.

More in ``docs/modules.md`` (section ``drivers.camera.base``).
"""

from __future__ import annotations

import abc
import collections
import enum
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.base import Clock, Device, DeviceError, DeviceTimeout, MonotonicClock

log = logging.getLogger(__name__)

#: ``DQBUF`` without a timeout waits this long, like OpenCV's ``select()`` in ``grab()``.
DEFAULT_DEQUEUE_TIMEOUT_S = 10.0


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


class Frame:
    """A filled buffer: ``image`` (BGR ``(h, w, 3)`` or grey ``(h, w)`` uint8), ``timestamp`` (Clock s,
    end of frame), ``sequence`` (counts every frame of the stream, dropped ones included) and ``flags``.

    A backend may hand over the image lazily (``loader``): it is produced on first access of
    ``image``. Once the buffer is queued back to the device, an image not read before is gone
    (its memory belongs to the device again) and reading it raises ``DeviceError``.
    """

    __slots__ = ("index", "sequence", "timestamp", "flags", "bytesused", "camera", "stale", "_image", "_loader",
                 "_released")

    def __init__(
        self,
        image: np.ndarray | None,
        timestamp: float,
        sequence: int,
        flags: int = STREAM_FLAGS,
        *,
        index: int = -1,
        bytesused: int = 0,
        camera: str = "",
        loader: Callable[[], np.ndarray] | None = None,
    ) -> None:
        if image is None and loader is None:
            raise ValueError("a frame needs an image or a loader")
        self.index = index
        self.sequence = int(sequence)
        self.timestamp = float(timestamp)
        self.flags = BufferFlag(flags)
        self.bytesused = bytesused
        self.camera = camera
        #: set by ``Camera.dequeue`` when the timestamp does not advance past the previous frame's
        self.stale = False
        self._image = image
        self._loader = loader
        self._released = False

    @property
    def image(self) -> np.ndarray:
        if self._image is None:
            if self._released or self._loader is None:
                raise DeviceError(
                    f"{self.camera or 'camera'}: frame {self.sequence} was queued back before its image was read"
                )
            self._image = self._loader()
            self._loader = None
        return self._image

    @property
    def loaded(self) -> bool:
        """Whether the image has been produced (a lazy frame that was never read costs nothing)."""
        return self._image is not None

    @property
    def error(self) -> bool:
        return bool(self.flags & BufferFlag.ERROR)

    def detach(self) -> Frame:
        """A copy that owns its image, independent of the device's buffer."""
        f = Frame(self.image, self.timestamp, self.sequence, self.flags, index=-1, bytesused=self.bytesused,
                  camera=self.camera)
        f.stale = self.stale
        return f

    def _release(self) -> None:
        self._released = True
        self._loader = None

    def __repr__(self) -> str:
        return (f"Frame(camera={self.camera!r}, sequence={self.sequence}, timestamp={self.timestamp:.6f}, "
                f"index={self.index}, flags={self.flags!r}, stale={self.stale})")


@dataclass(slots=True)
class CameraStats:
    """What the caller has observed on the stream (kept by ``Camera.dequeue``)."""

    frames: int = 0
    #: frames lost between successive dequeues, from gaps in ``sequence``
    sequence_gaps: int = 0
    #: frames whose timestamp did not advance past the previous frame's (a repeat of an old frame)
    stale_frames: int = 0
    #: frames flagged ``ERROR`` by the device
    error_frames: int = 0
    last_sequence: int = -1
    last_timestamp: float = float("-inf")

    def as_dict(self) -> dict:
        return {"frames": self.frames, "sequence_gaps": self.sequence_gaps, "stale_frames": self.stale_frames,
                "error_frames": self.error_frames}


class _BufState(enum.Enum):
    USER = "user"  # dequeued (or never queued): the caller owns it
    QUEUED = "queued"  # on the incoming queue, waiting to be filled
    DONE = "done"  # filled, on the outgoing queue


class BufferQueue:
    """The incoming (empty, queued) and outgoing (done) buffer queues of a streaming device."""

    def __init__(self, count: int = 0) -> None:
        self._state: list[_BufState] = [_BufState.USER] * count
        self.incoming: collections.deque[int] = collections.deque()
        self.outgoing: collections.deque[Frame] = collections.deque()

    def __len__(self) -> int:
        return len(self._state)

    def queue(self, index: int, camera: str) -> None:
        if not 0 <= index < len(self._state):
            raise DeviceError(f"{camera}: no buffer {index} (have {len(self._state)})")
        if self._state[index] is not _BufState.USER:
            raise DeviceError(f"{camera}: buffer {index} is already queued")
        self._state[index] = _BufState.QUEUED
        self.incoming.append(index)

    def take_empty(self) -> int | None:
        """The oldest queued empty buffer, or None when the caller holds them all."""
        return self.incoming.popleft() if self.incoming else None

    def complete(self, frame: Frame) -> None:
        self._state[frame.index] = _BufState.DONE
        self.outgoing.append(frame)

    def pop_done(self) -> Frame | None:
        if not self.outgoing:
            return None
        frame = self.outgoing.popleft()
        self._state[frame.index] = _BufState.USER
        return frame

    def reclaim(self) -> None:
        """STREAMOFF: every buffer goes back to the caller, filled or not."""
        for f in self.outgoing:
            f._release()
        self.incoming.clear()
        self.outgoing.clear()
        self._state = [_BufState.USER] * len(self._state)

    def queued_count(self) -> int:
        return len(self.incoming)

    def held_by_caller(self) -> int:
        return sum(1 for s in self._state if s is _BufState.USER)


class Camera(Device, abc.ABC):
    """A V4L2-style capture device.

    Sequence: ``connect()`` -> ``set_format`` (may adjust) -> ``set_fps`` -> ``request_buffers(n)``
    (may grant another count) -> ``queue_all()`` -> ``stream_on()`` -> loop { ``dequeue`` ... use
    ``frame.image`` ... ``queue(frame)`` } -> ``stream_off()`` -> ``close()``.

    ``dequeue(timeout_s)`` returns the oldest filled buffer; with ``timeout_s=0`` it fails at once
    (EAGAIN) when none is ready, otherwise it waits on the clock up to ``timeout_s`` and then
    raises ``DeviceTimeout``. ``latest()`` is the usual "freshest frame" helper on top.

    Timestamps: a frame's ``timestamp`` is when it was exposed (end of frame). A device that
    stamps frames on receipt instead (a driver timing the arrival, a network stream) states its
    delay in ``timestamp_delay_s`` (from a profile's camera table), which ``dequeue`` subtracts.

    Backends implement the ``_``-prefixed hooks; the buffer bookkeeping, the streaming state and
    the observed statistics live here so every backend behaves alike.
    """

    def __init__(self, name: str = "camera", clock: Clock | None = None) -> None:
        super().__init__()
        self.name = name
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self._lock = threading.RLock()
        self._buffers = BufferQueue(0)
        self._streaming = False
        self._format: Format | None = None
        self._fps: float | None = None
        self.stats = CameraStats()
        #: how long after the end of its exposure the device stamps a frame (s); subtracted on dequeue
        self.timestamp_delay_s = 0.0

    # ---- backend hooks -------------------------------------------------------------------------
    @abc.abstractmethod
    def _capability(self) -> Capability: ...

    @abc.abstractmethod
    def _negotiate_format(self, requested: Format) -> Format:
        """What the device grants for ``requested`` (TRY_FMT); must not change device state."""

    def _apply_format(self, granted: Format) -> Format:
        """Make ``granted`` current (S_FMT); may return yet another format if the device insists."""
        return granted

    @abc.abstractmethod
    def _default_format(self) -> Format: ...

    @abc.abstractmethod
    def _negotiate_fps(self, fps: float) -> float: ...

    def _grant_buffers(self, count: int) -> int:
        return max(1, min(int(count), 32)) if count > 0 else 0

    @abc.abstractmethod
    def _stream_on(self) -> None: ...

    @abc.abstractmethod
    def _stream_off(self) -> None: ...

    @abc.abstractmethod
    def _poll(self) -> None:
        """Move every frame whose time has come into the buffers (called with the lock held)."""

    @abc.abstractmethod
    def _wait(self, timeout_s: float) -> None:
        """Wait (on the clock) until a new frame may have arrived, at most ``timeout_s``; lock not held."""

    # ---- lifecycle ------------------------------------------------------------------------------
    def _close(self) -> None:
        if self._streaming:
            self.stream_off()
        self._buffers = BufferQueue(0)

    # ---- format ---------------------------------------------------------------------------------
    def capability(self) -> Capability:
        self.require_connected()
        return self._capability()

    def get_format(self) -> Format:
        self.require_connected()
        if self._format is None:
            self._format = self._default_format()
        return self._format

    def try_format(self, width_px: int, height_px: int, pixelformat: str = "BGR3") -> Format:
        """What ``set_format`` would grant, without changing anything."""
        self.require_connected()
        return self._negotiate_format(Format.make(width_px, height_px, pixelformat))

    def set_format(self, width_px: int, height_px: int, pixelformat: str = "BGR3") -> Format:
        """Ask for a format; returns the format actually granted (the device may adjust any field)."""
        self.require_connected()
        with self._lock:
            if self._streaming or len(self._buffers):
                raise DeviceError(f"{self.name}: cannot change the format while buffers are allocated (EBUSY)")
            requested = Format.make(width_px, height_px, pixelformat)
            granted = self._apply_format(self._negotiate_format(requested))
            if granted != requested:
                log.info("%s: asked for %s, granted %s", self.name, requested, granted)
            self._format = granted
            return granted

    @property
    def fps(self) -> float:
        self.require_connected()
        if self._fps is None:
            self._fps = self._negotiate_fps(30.0)
        return self._fps

    def set_fps(self, fps: float) -> float:
        """Ask for a frame rate (S_PARM timeperframe = 1/fps); returns the rate granted."""
        self.require_connected()
        if not fps > 0:
            raise ValueError(f"{self.name}: frame rate must be positive, got {fps}")
        with self._lock:
            if self._streaming:
                raise DeviceError(f"{self.name}: cannot change the frame rate while streaming (EBUSY)")
            self._fps = self._negotiate_fps(float(fps))
            return self._fps

    # ---- buffers --------------------------------------------------------------------------------
    @property
    def buffer_count(self) -> int:
        return len(self._buffers)

    def request_buffers(self, count: int) -> int:
        """REQBUFS: allocate ``count`` buffers (0 frees them); returns how many the device granted."""
        self.require_connected()
        if count < 0:
            raise ValueError(f"{self.name}: buffer count must be >= 0, got {count}")
        with self._lock:
            if self._streaming:
                raise DeviceError(f"{self.name}: cannot reallocate buffers while streaming (EBUSY)")
            granted = self._grant_buffers(count)
            self._buffers = BufferQueue(granted)
            return granted

    def queue(self, frame_or_index: Frame | int) -> None:
        """QBUF: hand an empty buffer (a dequeued ``Frame`` or its index) back to the device."""
        self.require_connected()
        with self._lock:
            if isinstance(frame_or_index, Frame):
                if frame_or_index.index < 0:
                    raise DeviceError(f"{self.name}: frame {frame_or_index.sequence} is detached from a buffer")
                frame_or_index._release()
                index = frame_or_index.index
            else:
                index = int(frame_or_index)
            if self._streaming:
                # frames that arrived before this buffer came back must not land in it
                self._poll()
            self._buffers.queue(index, self.name)

    def queue_all(self) -> None:
        """Queue every buffer the caller holds."""
        with self._lock:
            for i in range(len(self._buffers)):
                if self._buffers._state[i] is _BufState.USER:
                    self._buffers.queue(i, self.name)

    # ---- streaming ------------------------------------------------------------------------------
    @property
    def streaming(self) -> bool:
        return self._streaming

    def stream_on(self) -> None:
        self.require_connected()
        with self._lock:
            if self._streaming:
                return
            if not len(self._buffers):
                raise DeviceError(f"{self.name}: request buffers before starting the stream")
            self.get_format()
            _ = self.fps
            self.stats = CameraStats()
            self._stream_on()
            self._streaming = True

    def stream_off(self) -> None:
        with self._lock:
            if not self._streaming:
                return
            self._streaming = False
        # outside the lock: a backend may join a capture thread that needs it
        self._stream_off()
        with self._lock:
            self._buffers.reclaim()

    def dequeue(self, timeout_s: float | None = None) -> Frame:
        """DQBUF: the oldest filled buffer. ``timeout_s=0`` never waits (EAGAIN when none is ready);
        ``None`` waits up to ``DEFAULT_DEQUEUE_TIMEOUT_S``. Raises ``DeviceTimeout`` when nothing came."""
        self.require_connected()
        if not self._streaming:
            raise DeviceError(f"{self.name}: not streaming (EINVAL)")
        timeout = DEFAULT_DEQUEUE_TIMEOUT_S if timeout_s is None else max(0.0, float(timeout_s))
        deadline = self.clock.now() + timeout
        while True:
            with self._lock:
                if not self._streaming:
                    raise DeviceError(f"{self.name}: stream stopped while waiting for a frame")
                self._poll()
                frame = self._buffers.pop_done()
                if frame is not None:
                    if self.timestamp_delay_s:
                        frame.timestamp -= self.timestamp_delay_s
                    self._observe(frame)
                    return frame
                queued = self._buffers.queued_count()
            remaining = deadline - self.clock.now()
            if remaining <= 0:
                if timeout == 0:
                    raise DeviceTimeout(f"{self.name}: no frame ready (EAGAIN)")
                why = "" if queued else "; no empty buffer is queued, the caller holds them all"
                raise DeviceTimeout(f"{self.name}: no frame within {timeout:g} s{why}")
            self._wait(remaining)

    def _observe(self, frame: Frame) -> None:
        s = self.stats
        s.frames += 1
        if s.last_sequence >= 0 and frame.sequence > s.last_sequence + 1:
            s.sequence_gaps += frame.sequence - s.last_sequence - 1
        s.last_sequence = max(s.last_sequence, frame.sequence)
        if frame.error:
            s.error_frames += 1
        if frame.timestamp <= s.last_timestamp:
            frame.stale = True
            s.stale_frames += 1
        else:
            s.last_timestamp = frame.timestamp

    # ---- conveniences ---------------------------------------------------------------------------
    def drain(self) -> int:
        """Queue back every filled buffer without reading it; returns how many were discarded."""
        n = 0
        while True:
            try:
                f = self.dequeue(0)
            except DeviceTimeout:
                return n
            self.queue(f)
            n += 1

    def latest(self, timeout_s: float | None = None, not_before_s: float | None = None) -> Frame:
        """The newest good frame (not stale, not flagged ERROR) taken at or after ``not_before_s``.

        Older filled buffers are queued back unread (a lazily produced image is never made), so
        after a long wait this costs one image, not one per buffer. The caller queues the result.
        """
        timeout = DEFAULT_DEQUEUE_TIMEOUT_S if timeout_s is None else timeout_s
        deadline = self.clock.now() + timeout
        best: Frame | None = None
        while True:
            try:
                f = self.dequeue(0 if best is not None else max(0.0, deadline - self.clock.now()))
            except DeviceTimeout:
                if best is not None:
                    return best
                raise
            if f.stale or f.error or (not_before_s is not None and f.timestamp < not_before_s):
                self.queue(f)
                continue
            if best is not None:
                self.queue(best)
            best = f

    def read(self, timeout_s: float | None = None) -> Frame:
        """The next frame with its image, its buffer already queued back (``grab`` + ``retrieve``)."""
        f = self.dequeue(timeout_s)
        try:
            return f.detach()
        finally:
            self.queue(f)


@dataclass(slots=True)
class StreamSettings:
    """The format a user asks for when starting a camera (from a profile)."""

    width_px: int = 640
    height_px: int = 480
    pixelformat: str = "BGR3"
    fps: float = 30.0
    buffers: int = 4
    #: how long after the end of exposure the device stamps frames (s): 0 for exposure stamps, the
    #: transport latency for stamps taken on receipt; the driver subtracts it
    timestamp_delay_s: float = 0.0


def start_camera(camera: Camera, settings: StreamSettings) -> Format:
    """Negotiate the format, frame rate and buffers, queue every buffer and start streaming."""
    camera.connect()
    granted = camera.set_format(settings.width_px, settings.height_px, settings.pixelformat)
    camera.set_fps(settings.fps)
    camera.request_buffers(settings.buffers)
    camera.queue_all()
    camera.stream_on()
    return granted
