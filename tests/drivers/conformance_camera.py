"""Camera conformance suite: the V4L2-style contract every ``Camera`` backend must keep.

Subclass ``CameraConformance`` and provide a ``backend`` fixture returning a ``CameraBackend``
(a fresh, not yet connected camera, the clock it runs on, and a format it supports); every test
then runs against that backend. The simulated camera runs it always, a real ``/dev/video*`` when
one exists. The tests wait only through the backend's clock, so the same checks hold in lockstep
simulation and on hardware.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from drivers.base import Clock, DeviceError, DeviceTimeout
from drivers.camera import Camera, Format, Frame


@dataclass
class CameraBackend:
    camera: Camera
    clock: Clock
    width_px: int = 640
    height_px: int = 480
    pixelformat: str = "BGR3"
    fps: float = 30.0


def _start(b: CameraBackend, buffers: int = 4) -> Format:
    cam = b.camera
    cam.connect()
    fmt = cam.set_format(b.width_px, b.height_px, b.pixelformat)
    cam.set_fps(b.fps)
    assert cam.request_buffers(buffers) >= 1
    cam.queue_all()
    cam.stream_on()
    return fmt


def _period(cam: Camera) -> float:
    return 1.0 / cam.fps


class CameraConformance:
    """The shared checks; a subclass supplies the ``backend`` fixture."""

    @pytest.fixture
    def started(self, backend: CameraBackend):
        fmt = _start(backend)
        yield backend, fmt
        backend.camera.close()

    # ---- capability and format ----------------------------------------------------------------
    def test_capability_says_streaming_capture(self, backend: CameraBackend):
        with backend.camera as cam:
            cap = cam.capability()
            assert cap.can_stream
            assert cap.driver and cap.card

    def test_granted_format_is_what_the_device_reports(self, backend: CameraBackend):
        with backend.camera as cam:
            granted = cam.set_format(backend.width_px, backend.height_px, backend.pixelformat)
            assert granted.width_px > 0 and granted.height_px > 0 and len(granted.pixelformat) == 4
            assert cam.get_format() == granted

    def test_odd_request_is_adjusted_not_refused(self, backend: CameraBackend):
        with backend.camera as cam:
            granted = cam.set_format(backend.width_px + 3, backend.height_px - 5, backend.pixelformat)
            assert granted.width_px > 0 and granted.height_px > 0
            assert cam.get_format() == granted

    def test_format_cannot_change_while_buffers_are_allocated(self, backend: CameraBackend):
        with backend.camera as cam:
            cam.set_format(backend.width_px, backend.height_px, backend.pixelformat)
            cam.request_buffers(2)
            with pytest.raises(DeviceError):
                cam.set_format(backend.width_px, backend.height_px, backend.pixelformat)
            cam.request_buffers(0)
            cam.set_format(backend.width_px, backend.height_px, backend.pixelformat)

    def test_stream_needs_buffers(self, backend: CameraBackend):
        with backend.camera as cam:
            with pytest.raises(DeviceError):
                cam.stream_on()

    def test_dequeue_needs_a_stream(self, backend: CameraBackend):
        with backend.camera as cam:
            cam.request_buffers(2)
            with pytest.raises(DeviceError):
                cam.dequeue(0)

    # ---- streaming ------------------------------------------------------------------------------
    def test_frames_match_the_format_and_count_up(self, started):
        b, fmt = started
        cam = b.camera
        last: Frame | None = None
        for _ in range(4):
            f = cam.dequeue(timeout_s=2.0)
            img = f.image
            assert img.dtype == np.uint8
            assert img.shape[:2] == (fmt.height_px, fmt.width_px)
            assert f.timestamp <= b.clock.now() + 1e-9
            if last is not None:
                assert f.sequence > last.sequence
                assert f.timestamp > last.timestamp
            last = f
            cam.queue(f)

    def test_frames_are_timestamped_on_the_clock(self, started):
        b, _ = started
        cam = b.camera
        cam.drain()
        t0 = b.clock.now()
        f = cam.dequeue(timeout_s=2.0)
        # the first frame after draining ends after t0 minus at most the queue depth
        assert f.timestamp >= t0 - cam.buffer_count * _period(cam) - 0.05
        assert f.timestamp <= b.clock.now() + 1e-9
        cam.queue(f)

    def test_dequeue_times_out_when_the_caller_holds_every_buffer(self, started):
        b, _ = started
        cam = b.camera
        held = [cam.dequeue(timeout_s=2.0) for _ in range(cam.buffer_count)]
        with pytest.raises(DeviceTimeout):
            cam.dequeue(0)  # EAGAIN
        t0 = b.clock.now()
        with pytest.raises(DeviceTimeout):
            cam.dequeue(timeout_s=3 * _period(cam))
        assert b.clock.now() - t0 >= 3 * _period(cam) - 1e-6
        for f in held:
            cam.queue(f)
        cam.dequeue(timeout_s=2.0)

    def test_frames_dropped_while_no_buffer_is_queued_show_as_sequence_gaps(self, started):
        b, _ = started
        cam = b.camera
        held = [cam.dequeue(timeout_s=2.0) for _ in range(cam.buffer_count)]
        last_seq = max(f.sequence for f in held)
        b.clock.sleep(6 * _period(cam))  # frames arrive, find no empty buffer, and are lost
        cam.queue(held[0])
        f = cam.dequeue(timeout_s=2.0)
        assert f.sequence - last_seq - 1 >= 3
        assert cam.stats.sequence_gaps >= 3
        cam.queue(f)

    def test_a_buffer_cannot_be_queued_twice(self, started):
        b, _ = started
        cam = b.camera
        f = cam.dequeue(timeout_s=2.0)
        cam.queue(f)
        with pytest.raises(DeviceError):
            cam.queue(f.index)

    def test_latest_returns_a_frame_taken_after_the_given_time(self, started):
        b, _ = started
        cam = b.camera
        b.clock.sleep(5 * _period(cam))
        t = b.clock.now()
        f = cam.latest(timeout_s=2.0, not_before_s=t)
        assert f.timestamp >= t
        cam.queue(f)

    def test_read_gives_a_detached_frame(self, started):
        b, fmt = started
        f = b.camera.read(timeout_s=2.0)
        assert f.image.shape[:2] == (fmt.height_px, fmt.width_px)
        assert f.index == -1

    def test_stream_restarts_with_fresh_sequence_numbers(self, started):
        b, _ = started
        cam = b.camera
        for _ in range(3):
            cam.queue(cam.dequeue(timeout_s=2.0))
        cam.stream_off()
        assert not cam.streaming
        cam.queue_all()
        cam.stream_on()
        f = cam.dequeue(timeout_s=2.0)
        assert f.sequence < 3
        cam.queue(f)
