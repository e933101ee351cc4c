"""The real camera backend: a ``/dev/video*`` device through OpenCV's ``VideoCapture`` with ``CAP_V4L2``.

More in ``docs/modules.md`` (section ``drivers.camera.opencv``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Literal

import cv2
import numpy as np

from drivers.base import Clock, DeviceError, MonotonicClock
from drivers.camera.base import Camera
from drivers.camera.buffers import Frame
from drivers.camera.formats import STREAM_FLAGS, BufferFlag, Capability, CapabilityFlag, Format, fourcc, fourcc_str

log = logging.getLogger(__name__)

#: OpenCV's own limits for ``CAP_PROP_BUFFERSIZE`` with V4L2
MAX_BUFFERS = 10


class OpenCVCamera(Camera):
    """A V4L2 device (``"/dev/video0"`` or an index) behind ``cv2.VideoCapture``."""

    def __init__(
        self,
        device: str | int,
        *,
        name: str | None = None,
        clock: Clock | None = None,
        api: int = cv2.CAP_V4L2,
        timestamps: Literal["driver", "clock"] = "driver",
        capture_factory: Callable[[str | int, int], cv2.VideoCapture] | None = None,
    ) -> None:
        super().__init__(name=name or str(device), clock=clock or MonotonicClock())
        if timestamps not in ("driver", "clock"):
            raise ValueError(f"{self.name}: timestamps must be 'driver' or 'clock', got {timestamps!r}")
        self.device = device
        self.api = api
        self.timestamps = timestamps
        self._factory = capture_factory or (lambda dev, api_: cv2.VideoCapture(dev, api_))
        self._cap: cv2.VideoCapture | None = None
        self._thread: threading.Thread | None = None
        self._cond = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._sequence = 0
        self._last_driver_ts: float | None = None
        self._thread_error: str | None = None

    # ---- device ---------------------------------------------------------------------------------
    def _open(self) -> None:
        cap = self._factory(self.device, self.api)
        if cap is None or not cap.isOpened():
            raise DeviceError(f"camera {self.device}: cannot open (no such device, busy, or no permission)")
        self._cap = cap

    def _close(self) -> None:
        super()._close()
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _require_cap(self) -> cv2.VideoCapture:
        if self._cap is None:
            raise DeviceError(f"{self.name}: not open")
        return self._cap

    def _capability(self) -> Capability:
        cap = self._require_cap()
        caps = int(CapabilityFlag.VIDEO_CAPTURE | CapabilityFlag.STREAMING)
        try:
            backend = cap.getBackendName()
        except cv2.error:
            backend = "opencv"
        return Capability(driver=backend, card=str(self.device), bus_info=f"opencv:{self.device}", version=0,
                          capabilities=caps | int(CapabilityFlag.DEVICE_CAPS), device_caps=caps)

    def _current_format(self) -> Format:
        cap = self._require_cap()
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        code = int(cap.get(cv2.CAP_PROP_FOURCC))
        return Format.make(w, h, fourcc_str(code) if code else "BGR3")

    def _default_format(self) -> Format:
        return self._current_format()

    def _negotiate_format(self, requested: Format) -> Format:
        # OpenCV has no TRY_FMT: the only way to learn what the driver grants is to set it
        return requested

    def _apply_format(self, granted: Format) -> Format:
        cap = self._require_cap()
        if granted.pixelformat not in ("BGR3", "RGB3"):
            cap.set(cv2.CAP_PROP_FOURCC, fourcc(granted.pixelformat))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, granted.width_px)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, granted.height_px)
        return self._current_format()

    def _negotiate_fps(self, fps: float) -> float:
        cap = self._require_cap()
        cap.set(cv2.CAP_PROP_FPS, fps)
        got = float(cap.get(cv2.CAP_PROP_FPS))
        return got if got > 0 else fps

    def _grant_buffers(self, count: int) -> int:
        if count == 0:
            return 0
        cap = self._require_cap()
        want = max(1, min(int(count), MAX_BUFFERS))
        cap.set(cv2.CAP_PROP_BUFFERSIZE, want)
        got = int(cap.get(cv2.CAP_PROP_BUFFERSIZE))
        # the caller-side queue mirrors the driver's count; a backend without the property keeps ours
        return got if got > 0 else want

    # ---- streaming ------------------------------------------------------------------------------
    def _stream_on(self) -> None:
        self._stop.clear()
        self._sequence = 0
        self._last_driver_ts = None
        self._thread_error = None
        self._thread = threading.Thread(target=self._capture_loop, name=f"camera-{self.name}", daemon=True)
        self._thread.start()

    def _stream_off(self) -> None:
        self._stop.set()
        thread = self._thread
        self._thread = None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)

    def _stamp(self, cap: cv2.VideoCapture) -> float:
        if self.timestamps == "clock":
            return self.clock.now()
        pos_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
        # POS_MSEC is CLOCK_MONOTONIC; move it onto the driver's clock
        return pos_ms / 1000.0 + (self.clock.now() - time.monotonic())

    def _frames_elapsed(self, t_s: float) -> int:
        """Frame periods since the previous frame (1 normally; k when k - 1 were lost before us)."""
        if self._last_driver_ts is None or self._fps is None:
            return 1
        k = round((t_s - self._last_driver_ts) * self._fps)
        return max(1, k)

    def _capture_loop(self) -> None:
        cap = self._cap
        failures = 0
        while not self._stop.is_set() and cap is not None:
            if not cap.grab():
                failures += 1
                if failures >= 3:
                    with self._cond:
                        self._thread_error = "grab() failed 3 times (device unplugged or stream ended)"
                        self._cond.notify_all()
                    log.warning("%s: %s", self.name, self._thread_error)
                    return
                continue
            failures = 0
            t_s = self._stamp(cap)
            with self._cond:
                step = self._frames_elapsed(t_s)
                self._sequence += step
                seq = self._sequence - 1
                self._last_driver_ts = t_s
                index = self._buffers.take_empty()
                if index is None:
                    # the caller holds every buffer: the frame is lost (not retrieved) but counted
                    self._cond.notify_all()
                    continue
            ok, image = cap.retrieve()
            with self._cond:
                flags = STREAM_FLAGS if ok and image is not None else STREAM_FLAGS | BufferFlag.ERROR
                if image is None:
                    fmt = self._format or Format.make(1, 1)
                    image = np.zeros((max(fmt.height_px, 1), max(fmt.width_px, 1), 3), np.uint8)
                frame = Frame(image, t_s, seq, flags, index=index, bytesused=int(image.nbytes), camera=self.name)
                self._buffers.complete(frame)
                self._cond.notify_all()

    def _poll(self) -> None:
        pass  # the capture thread fills the buffers as frames come

    def _wait(self, timeout_s: float) -> None:
        with self._cond:
            if not self._buffers.outgoing and self._thread_error is None:
                self._cond.wait(timeout=timeout_s)
            if self._thread_error is not None and not self._buffers.outgoing:
                raise DeviceError(f"{self.name}: {self._thread_error}")


def list_video_devices() -> list[str]:
    """The ``/dev/video*`` nodes present on this machine (sorted)."""
    from pathlib import Path

    return sorted(str(p) for p in Path("/dev").glob("video*"))
