"""A stereo camera: two free-running cameras whose frames are paired by timestamp within a maximum skew.

More in ``docs/modules.md`` (section ``drivers.camera.stereo``).
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass

import numpy as np

from drivers.base import Clock, Device, DeviceError, DeviceTimeout
from drivers.camera.base import DEFAULT_DEQUEUE_TIMEOUT_S, Camera
from drivers.camera.buffers import Frame

log = logging.getLogger(__name__)

SIDES = ("left", "right")


@dataclass(frozen=True, slots=True)
class StereoPair:
    """A left and a right frame taken within the maximum skew; ``skew_s`` = right - left timestamp."""

    left: Frame
    right: Frame

    @property
    def skew_s(self) -> float:
        return self.right.timestamp - self.left.timestamp

    @property
    def timestamp(self) -> float:
        """The pair's time: the mean of the two capture timestamps."""
        return 0.5 * (self.left.timestamp + self.right.timestamp)

    @property
    def sequences(self) -> tuple[int, int]:
        return self.left.sequence, self.right.sequence

    @property
    def images(self) -> tuple[np.ndarray, np.ndarray]:
        return self.left.image, self.right.image


@dataclass(slots=True)
class StereoStats:
    """Counts of everything the pairing did (``as_dict`` for reports).

    ``too_skewed_*``: frames that could not pair with any frame of the other side within the skew;
    ``stale_*`` / ``error_*``: frames skipped as repeats or flagged by the device; ``superseded``:
    pairs given up for a newer one (``latest``); ``overflow_*``: lone frames given back because
    newer ones of the same side were already waiting; ``discarded_old``: frames taken before
    ``not_before_s``.
    """

    pairs: int = 0
    too_skewed_left: int = 0
    too_skewed_right: int = 0
    stale_left: int = 0
    stale_right: int = 0
    error_left: int = 0
    error_right: int = 0
    superseded: int = 0
    overflow_left: int = 0
    overflow_right: int = 0
    discarded_old: int = 0
    timeouts: int = 0
    max_abs_skew_s: float = 0.0

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__slots__}

    @property
    def too_skewed(self) -> int:
        return self.too_skewed_left + self.too_skewed_right

    @property
    def stale(self) -> int:
        return self.stale_left + self.stale_right


class StereoCamera(Device):
    """Two ``Camera``s and a pairing rule. ``connect()`` connects both; ``start()`` streams both."""

    def __init__(
        self,
        left: Camera,
        right: Camera,
        max_skew_s: float,
        *,
        clock: Clock | None = None,
        max_pending: int = 2,
        name: str = "stereo",
    ) -> None:
        super().__init__()
        if not max_skew_s >= 0:
            raise ValueError(f"{name}: max_skew_s must be >= 0, got {max_skew_s}")
        if max_pending < 1:
            raise ValueError(f"{name}: max_pending must be >= 1, got {max_pending}")
        self.name = name
        self.left = left
        self.right = right
        self.max_skew_s = float(max_skew_s)
        self.clock = clock if clock is not None else left.clock
        self.max_pending = max_pending
        self.stats = StereoStats()
        self._pending: dict[str, deque[Frame]] = {"left": deque(), "right": deque()}
        self._last_ts: dict[str, float] = {"left": float("-inf"), "right": float("-inf")}

    @property
    def cameras(self) -> dict[str, Camera]:
        return {"left": self.left, "right": self.right}

    # ---- lifecycle ------------------------------------------------------------------------------
    def _open(self) -> None:
        self.left.connect()
        try:
            self.right.connect()
        except Exception:
            self.left.close()
            raise

    def _close(self) -> None:
        self._release_pending()
        try:
            self.left.close()
        finally:
            self.right.close()

    def start(self) -> None:
        """Queue every buffer of both cameras and start both streams."""
        self.require_connected()
        for cam in (self.left, self.right):
            if not cam.streaming:
                if not cam.buffer_count:
                    cam.request_buffers(4)
                cam.queue_all()
                cam.stream_on()
        self._last_ts = {"left": float("-inf"), "right": float("-inf")}

    def stop(self) -> None:
        self._release_pending()
        for cam in (self.left, self.right):
            cam.stream_off()

    # ---- pairing --------------------------------------------------------------------------------
    def _release_pending(self) -> None:
        for side in SIDES:
            cam = self.cameras[side]
            while self._pending[side]:
                f = self._pending[side].popleft()
                if cam.streaming:
                    cam.queue(f)

    def _accept(self, side: str, frame: Frame, not_before_s: float | None) -> None:
        """Sort one dequeued frame: skip errors, stale repeats and frames older than ``not_before_s``."""
        cam = self.cameras[side]
        if frame.error:
            setattr(self.stats, f"error_{side}", getattr(self.stats, f"error_{side}") + 1)
            cam.queue(frame)
            return
        if frame.stale or frame.timestamp <= self._last_ts[side]:
            setattr(self.stats, f"stale_{side}", getattr(self.stats, f"stale_{side}") + 1)
            cam.queue(frame)
            return
        self._last_ts[side] = frame.timestamp
        if not_before_s is not None and frame.timestamp < not_before_s:
            self.stats.discarded_old += 1
            cam.queue(frame)
            return
        self._pending[side].append(frame)

    def _reject(self, side: str, frame: Frame) -> None:
        setattr(self.stats, f"too_skewed_{side}", getattr(self.stats, f"too_skewed_{side}") + 1)
        self.cameras[side].queue(frame)

    def _drain(self, not_before_s: float | None) -> None:
        for side in SIDES:
            cam = self.cameras[side]
            while True:
                try:
                    frame = cam.dequeue(0)
                except DeviceTimeout:
                    break
                self._accept(side, frame, not_before_s)

    def _pair(self, latest: bool) -> StereoPair | None:
        """Pair pending frames oldest-first; returns the newest pair (or the oldest if not ``latest``)."""
        left, right = self._pending["left"], self._pending["right"]
        best: StereoPair | None = None
        while left and right:
            dt = right[0].timestamp - left[0].timestamp
            if abs(dt) <= self.max_skew_s:
                pair = StereoPair(left.popleft(), right.popleft())
                if best is not None:
                    self.stats.superseded += 1
                    self.left.queue(best.left)
                    self.right.queue(best.right)
                best = pair
                if not latest:
                    break
            elif dt > 0:
                # every later right frame is later still: this left frame can never pair
                self._reject("left", left.popleft())
            else:
                self._reject("right", right.popleft())
        # a lone frame can still pair only with a future frame of the other side, which will be later
        # than the other side's last timestamp
        for side, other in (("left", "right"), ("right", "left")):
            q = self._pending[side]
            while q and q[0].timestamp + self.max_skew_s < self._last_ts[other]:
                self._reject(side, q.popleft())
            # frames waiting for a partner hold buffers: keep only the newest few
            while len(q) > self.max_pending:
                setattr(self.stats, f"overflow_{side}", getattr(self.stats, f"overflow_{side}") + 1)
                self.cameras[side].queue(q.popleft())
        return best

    def grab_pair(
        self, timeout_s: float | None = None, not_before_s: float | None = None, latest: bool = True
    ) -> StereoPair:
        """The newest left/right pair within ``max_skew_s`` (the oldest one if ``latest`` is False).

        Frames taken before ``not_before_s`` are discarded. Waits on the clock up to ``timeout_s``
        (``DEFAULT_DEQUEUE_TIMEOUT_S`` when None) and raises ``DeviceTimeout`` with the counts of
        what was rejected. The frames still belong to the cameras' buffers: read the images, then
        ``release(pair)`` (or use ``read_pair``).
        """
        self.require_connected()
        if not (self.left.streaming and self.right.streaming):
            raise DeviceError(f"{self.name}: not streaming; call start() first")
        timeout = DEFAULT_DEQUEUE_TIMEOUT_S if timeout_s is None else max(0.0, float(timeout_s))
        deadline = self.clock.now() + timeout
        while True:
            self._drain(not_before_s)
            pair = self._pair(latest)
            if pair is not None:
                self.stats.pairs += 1
                self.stats.max_abs_skew_s = max(self.stats.max_abs_skew_s, abs(pair.skew_s))
                return pair
            remaining = deadline - self.clock.now()
            if remaining <= 0:
                self.stats.timeouts += 1
                s = self.stats
                raise DeviceTimeout(
                    f"{self.name}: no pair within {self.max_skew_s * 1e3:g} ms skew in {timeout:g} s "
                    f"(too skewed {s.too_skewed_left}/{s.too_skewed_right}, stale {s.stale_left}/{s.stale_right}, "
                    f"errors {s.error_left}/{s.error_right}, left/right)"
                )
            # wait on the side that lags (the other side's frames are waiting for a partner)
            side = "left" if self._last_ts["left"] <= self._last_ts["right"] else "right"
            try:
                frame = self.cameras[side].dequeue(remaining)
            except DeviceTimeout:
                continue
            self._accept(side, frame, not_before_s)

    def release(self, pair: StereoPair) -> None:
        """Queue the pair's buffers back to the cameras."""
        self.left.queue(pair.left)
        self.right.queue(pair.right)

    def read_pair(
        self, timeout_s: float | None = None, not_before_s: float | None = None, latest: bool = True
    ) -> StereoPair:
        """``grab_pair``, with both images read and the buffers already queued back."""
        pair = self.grab_pair(timeout_s, not_before_s, latest)
        try:
            return StereoPair(pair.left.detach(), pair.right.detach())
        finally:
            self.release(pair)

    def report(self) -> dict:
        """Pairing counts plus what each camera observed (sequence gaps = dropped frames)."""
        out = self.stats.as_dict()
        out["left"] = self.left.stats.as_dict()
        out["right"] = self.right.stats.as_dict()
        return out
