"""The V4L2-style camera interface: capability, format negotiation, a buffer queue and timestamped frames.

More in ``docs/modules.md`` (section ``drivers.camera.base``).
"""

from __future__ import annotations

import abc
import logging
import threading
from dataclasses import dataclass

from drivers.base import Clock, Device, DeviceError, DeviceTimeout, MonotonicClock
from drivers.camera.buffers import BufferQueue, CameraStats, Frame
from drivers.camera.formats import Capability, Format

log = logging.getLogger(__name__)

#: ``DQBUF`` without a timeout waits this long, like OpenCV's ``select()`` in ``grab()``.
DEFAULT_DEQUEUE_TIMEOUT_S = 10.0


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
            for i in self._buffers.held_indices():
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
