"""A camera's buffers: timestamped frames (images handed over lazily), the incoming and outgoing buffer
queues of a streaming device, and the counts a caller observes on the stream."""

from __future__ import annotations

import collections
import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.base import DeviceError
from drivers.camera.formats import STREAM_FLAGS, BufferFlag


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

    def held_indices(self) -> list[int]:
        """The buffers the caller holds (dequeued or never queued), in index order."""
        return [i for i, s in enumerate(self._state) if s is _BufState.USER]
