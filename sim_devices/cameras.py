"""Simulated V4L2 capture devices: frames rendered from the world on the clock's frame grid.

More in ``docs/modules.md`` (section ``sim_devices.cameras``).
"""

from __future__ import annotations

import logging
import math
import zlib
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Literal, Protocol

import cv2
import numpy as np

from drivers.base import Clock, DeviceError
from drivers.camera.base import Camera
from drivers.camera.buffers import Frame
from drivers.camera.formats import STREAM_FLAGS, BufferFlag, Capability, CapabilityFlag, Format, FormatDescription

log = logging.getLogger(__name__)

_MASK64 = (1 << 64) - 1
# a scheduling tolerance: a frame due at t is taken when the clock reads t minus float rounding
_EPS_S = 1e-9


class FrameSource(Protocol):
    """Produces the image a camera sees at ``timestamp_s``: BGR uint8 of shape ``(height, width, 3)``."""

    def __call__(self, timestamp_s: float, width_px: int, height_px: int) -> np.ndarray: ...


class SceneStates(Protocol):
    """The world's recent states: ``state_at(t)`` and ``showing(state)`` (a context that makes the
    frame source draw that state); ``sim_devices.render.SceneHistory`` is one."""

    def state_at(self, t_s: float) -> object: ...

    def showing(self, state: object) -> AbstractContextManager: ...


@dataclass
class CameraFaults:
    """Seeded fault injection for one simulated camera (rates are probabilities per frame)."""

    drop_rate: float = 0.0
    stale_rate: float = 0.0
    skew_rate: float = 0.0
    skew_s: float = 0.0
    error_rate: float = 0.0
    seed: int = 0

    def validate(self, period_s: float | None = None) -> None:
        for name in ("drop_rate", "stale_rate", "skew_rate", "error_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {v}")
        if self.skew_s < 0:
            raise ValueError(f"skew_s: expected >= 0, got {self.skew_s}")
        if period_s is not None and self.skew_s >= period_s:
            raise ValueError(f"skew_s: must be shorter than the frame period ({period_s:.4f} s), got {self.skew_s}")

    @property
    def any(self) -> bool:
        return bool(self.drop_rate or self.stale_rate or (self.skew_rate and self.skew_s) or self.error_rate)


@dataclass
class SimCameraCounters:
    """What the device did (ground truth for fault tests; the driver only sees ``Camera.stats``)."""

    produced: int = 0
    delivered: int = 0
    dropped_no_buffer: int = 0
    dropped_fault: int = 0
    stale_injected: int = 0
    skew_injected: int = 0
    error_injected: int = 0
    renders: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK64
    return x ^ (x >> 31)


def _uniform(seed: int, key: int, index: int, channel: int) -> float:
    """A uniform [0, 1) number that depends only on (seed, camera, frame index, fault kind)."""
    x = _splitmix64((seed & _MASK64) ^ _splitmix64(key ^ _splitmix64(index * 8 + channel)))
    return (x >> 11) * (1.0 / (1 << 53))


class SimCamera(Camera):
    """A simulated capture device with V4L2 streaming semantics (see the module docstring)."""

    def __init__(
        self,
        name: str,
        source: FrameSource,
        clock: Clock,
        *,
        sizes: tuple[tuple[int, int], ...] = ((320, 240), (640, 480)),
        pixelformats: tuple[str, ...] = ("BGR3", "GREY"),
        fps_choices: tuple[float, ...] = (15.0, 30.0, 60.0),
        phase_s: float = 0.0,
        faults: CameraFaults | None = None,
        render: Literal["lazy", "eager"] = "lazy",
        max_buffers: int = 32,
        latency_s: float = 0.0,
        timestamp: Literal["exposure", "receipt"] = "exposure",
        scene: SceneStates | None = None,
    ) -> None:
        super().__init__(name=name, clock=clock)
        if not sizes or not pixelformats or not fps_choices:
            raise ValueError(f"{name}: a camera needs at least one size, pixel format and frame rate")
        if render not in ("lazy", "eager"):
            raise ValueError(f"{name}: render must be 'lazy' or 'eager', got {render!r}")
        self._source = source
        self._sizes = tuple((int(w), int(h)) for w, h in sizes)
        self._pixelformats = tuple(pixelformats)
        self._fps_choices = tuple(float(f) for f in fps_choices)
        self.phase_s = float(phase_s)
        self.faults = faults or CameraFaults()
        self.faults.validate()
        self.render_mode = render
        if not (math.isfinite(latency_s) and 0.0 <= latency_s < 1.0):
            raise ValueError(f"{name}: latency_s must lie in [0, 1) s, got {latency_s}")
        if timestamp not in ("exposure", "receipt"):
            raise ValueError(f"{name}: timestamp must be 'exposure' or 'receipt', got {timestamp!r}")
        self.latency_s = float(latency_s)
        self.timestamp_source = timestamp
        self._scene = scene
        self._max_buffers = int(max_buffers)
        self._key = zlib.crc32(name.encode())
        self.counters = SimCameraCounters()
        self._next_index = 0  # absolute frame-grid index of the next frame
        self._sequence = 0
        self._period_s = 1.0 / self._fps_choices[0]
        self._last_rendered: tuple[np.ndarray, float] | None = None
        self._listening = False

    # ---- device side ----------------------------------------------------------------------------
    def _open(self) -> None:
        # frames shown at their exposure are made as they arrive, while the scene's history still
        # holds their exposure (the polling pattern gives the same frames either way)
        timed = self._scene is not None
        if (self.render_mode == "eager" or timed) and not self._listening and hasattr(self.clock, "add_listener"):
            self.clock.add_listener(self._on_tick)
            self._listening = True

    def _capability(self) -> Capability:
        caps = int(CapabilityFlag.VIDEO_CAPTURE | CapabilityFlag.STREAMING)
        return Capability(
            driver="virtual",
            card=self.name,
            bus_info=f"virtual:{self.name}",
            version=(6 << 16) | (1 << 8),
            capabilities=caps | int(CapabilityFlag.DEVICE_CAPS),
            device_caps=caps,
            formats=tuple(FormatDescription(pf, pf, self._sizes) for pf in self._pixelformats),
        )

    def _default_format(self) -> Format:
        w, h = self._sizes[-1]
        return Format.make(w, h, self._pixelformats[0])

    def _negotiate_format(self, requested: Format) -> Format:
        # like most drivers: the nearest supported size, and the first format when asked for another
        w, h = min(self._sizes, key=lambda s: (abs(s[0] - requested.width_px) + abs(s[1] - requested.height_px),
                                               -s[0]))
        pf = requested.pixelformat if requested.pixelformat in self._pixelformats else self._pixelformats[0]
        return Format.make(w, h, pf)

    def _negotiate_fps(self, fps: float) -> float:
        granted = min(self._fps_choices, key=lambda f: abs(f - fps))
        self.faults.validate(1.0 / granted)
        return granted

    def _grant_buffers(self, count: int) -> int:
        return 0 if count == 0 else max(1, min(int(count), self._max_buffers))

    def _stream_on(self) -> None:
        self._period_s = 1.0 / self.fps
        t_on = self.clock.now()
        # the first frame whose exposure ends after STREAMON
        self._next_index = math.floor((t_on - self.phase_s) / self._period_s + _EPS_S) + 1
        self._sequence = 0

    def _stream_off(self) -> None:
        pass

    def _close(self) -> None:
        super()._close()
        self._last_rendered = None

    def _on_tick(self, _t: float) -> None:
        if self._streaming:
            with self._lock:
                self._poll()

    # ---- frame production -----------------------------------------------------------------------
    def _grid_time(self, index: int) -> float:
        return self.phase_s + index * self._period_s

    def _skewed(self, index: int) -> bool:
        f = self.faults
        return bool(f.skew_rate and f.skew_s) and _uniform(f.seed, self._key, index, 2) < f.skew_rate

    def _exposure(self, index: int) -> float:
        t = self._grid_time(index)
        return t + self.faults.skew_s if self._skewed(index) else t

    def _arrival(self, index: int) -> float:
        return self._exposure(index) + self.latency_s

    def _poll(self) -> None:
        if not self._streaming:
            return
        now = self.clock.now() + _EPS_S
        f = self.faults
        buffers = self._buffers
        while True:
            g = self._next_index
            t_arrive = self._arrival(g)
            if t_arrive > now:
                return
            if not buffers.incoming:
                # no empty buffer: every frame up to now is lost, each consuming a sequence number
                n = math.floor((now - self._grid_time(g)) / self._period_s) + 1
                if n > 1 and self._arrival(g + n - 1) > now:
                    n -= 1
                n = max(n, 1)
                self._next_index += n
                self._sequence += n
                self.counters.produced += n
                self.counters.dropped_no_buffer += n
                continue
            self._next_index += 1
            seq = self._sequence
            self._sequence += 1
            self.counters.produced += 1
            if f.drop_rate and _uniform(f.seed, self._key, g, 0) < f.drop_rate:
                self.counters.dropped_fault += 1
                continue
            index = buffers.take_empty()
            frame = self._make_frame(g, seq, t_arrive, index)
            buffers.complete(frame)
            self.counters.delivered += 1

    def _make_frame(self, g: int, seq: int, t_arrive: float, index: int) -> Frame:
        f = self.faults
        fmt = self.get_format()
        t_exposed = self._exposure(g)
        if t_exposed != self._grid_time(g):
            self.counters.skew_injected += 1
        stamp = t_exposed if self.timestamp_source == "exposure" else t_arrive
        if f.error_rate and _uniform(f.seed, self._key, g, 3) < f.error_rate:
            self.counters.error_injected += 1
            garbage = self._garbage(fmt, g)
            return Frame(garbage, stamp, seq, STREAM_FLAGS | BufferFlag.ERROR, index=index,
                         bytesused=fmt.sizeimage, camera=self.name)
        if f.stale_rate and self._last_rendered is not None and _uniform(f.seed, self._key, g, 1) < f.stale_rate:
            self.counters.stale_injected += 1
            image, t_old = self._last_rendered
            return Frame(image, t_old, seq, STREAM_FLAGS, index=index, bytesused=fmt.sizeimage, camera=self.name)
        if self._scene is None:
            frame = Frame(None, stamp, seq, STREAM_FLAGS, index=index, bytesused=fmt.sizeimage, camera=self.name,
                          loader=lambda: self._render(stamp, fmt))
        else:
            state = self._scene.state_at(t_exposed)
            frame = Frame(None, stamp, seq, STREAM_FLAGS, index=index, bytesused=fmt.sizeimage, camera=self.name,
                          loader=lambda: self._render_state(state, stamp, fmt))
        if self.render_mode == "eager":
            _ = frame.image
        return frame

    def _garbage(self, fmt: Format, g: int) -> np.ndarray:
        rng = np.random.default_rng((self.faults.seed, self._key, g))
        shape = (fmt.height_px, fmt.width_px) if fmt.pixelformat == "GREY" else (fmt.height_px, fmt.width_px, 3)
        return rng.integers(0, 256, size=shape, dtype=np.uint8)

    def _render_state(self, state: object, timestamp_s: float, fmt: Format) -> np.ndarray:
        assert self._scene is not None
        with self._scene.showing(state):
            return self._render(timestamp_s, fmt)

    def _render(self, timestamp_s: float, fmt: Format) -> np.ndarray:
        image = self._source(timestamp_s, fmt.width_px, fmt.height_px)
        if not (isinstance(image, np.ndarray) and image.dtype == np.uint8
                and image.shape == (fmt.height_px, fmt.width_px, 3)):
            got = getattr(image, "shape", type(image).__name__)
            raise DeviceError(f"{self.name}: frame source gave {got}, expected uint8 "
                              f"({fmt.height_px}, {fmt.width_px}, 3)")
        if fmt.pixelformat == "GREY":
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        self.counters.renders += 1
        if self._last_rendered is None or timestamp_s >= self._last_rendered[1]:
            self._last_rendered = (image, timestamp_s)
        return image

    def _wait(self, timeout_s: float) -> None:
        with self._lock:
            now = self.clock.now()
            due = self._arrival(self._next_index) if self._streaming else now + timeout_s
        self.clock.sleep(max(0.0, min(timeout_s, due - now)))

    # ---- introspection for tests and benchmarks -------------------------------------------------
    @property
    def period_s(self) -> float:
        return self._period_s

    def next_frame_time(self) -> float:
        """When the next frame will be taken (Clock s)."""
        return self._arrival(self._next_index)


def checkerboard_source(squares_px: int = 20) -> FrameSource:
    """A synthetic source: a checkerboard whose grey level encodes the time (for tests and benchmarks)."""

    def source(timestamp_s: float, width_px: int, height_px: int) -> np.ndarray:
        yy, xx = np.mgrid[0:height_px, 0:width_px]
        board = (((xx // squares_px) + (yy // squares_px)) % 2).astype(np.uint8)
        level = int(timestamp_s * 1000.0) % 200 + 40
        img = np.empty((height_px, width_px, 3), np.uint8)
        img[...] = (board * level)[..., None]
        return img

    return source
