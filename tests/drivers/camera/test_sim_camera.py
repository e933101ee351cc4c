"""The simulated camera's own behaviour: exact frame timing, format adjustment, lazy rendering, faults."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.base import DeviceError, DeviceTimeout, ManualClock
from drivers.camera import BufferFlag, StreamSettings, start_camera
from drivers.camera.virtual import open_node, register_node, unregister_node
from sim_devices.cameras import CameraFaults, SimCamera, checkerboard_source


class CountingSource:
    """A frame source that records when it was asked to render."""

    def __init__(self) -> None:
        self.calls: list[float] = []

    def __call__(self, timestamp_s: float, width_px: int, height_px: int) -> np.ndarray:
        self.calls.append(timestamp_s)
        img = np.zeros((height_px, width_px, 3), np.uint8)
        img[..., 2] = len(self.calls) % 256
        return img


def make(clock=None, **kw):
    clock = clock or ManualClock()
    source = kw.pop("source", None) or CountingSource()
    cam = SimCamera("cam", source, clock, **kw)
    return cam, clock, source


def started(buffers=4, fps=30.0, **kw):
    cam, clock, source = make(**kw)
    start_camera(cam, StreamSettings(640, 480, "BGR3", fps, buffers))
    return cam, clock, source


def test_format_adjusts_to_the_nearest_supported_size_and_format():
    cam, _, _ = make()
    with cam:
        assert (cam.set_format(600, 400, "YUYV").width_px, cam.get_format().height_px) == (640, 480)
        assert cam.get_format().pixelformat == "BGR3"
        f = cam.set_format(330, 250, "GREY")
        assert (f.width_px, f.height_px, f.pixelformat, f.bytesperline, f.sizeimage) == (320, 240, "GREY", 320, 76800)
        assert cam.try_format(10000, 10000).width_px == 640
        assert cam.get_format() == f  # try_format changes nothing
        assert cam.set_fps(31.0) == 30.0
        assert cam.set_fps(100.0) == 60.0
        assert cam.request_buffers(100) == 32
        assert cam.request_buffers(0) == 0


def test_grey_format_delivers_single_channel_images():
    cam, clock, _ = make()
    cam.connect()
    cam.set_format(320, 240, "GREY")
    cam.request_buffers(2)
    cam.queue_all()
    cam.stream_on()
    f = cam.dequeue(1.0)
    assert f.image.shape == (240, 320)


def test_timestamps_are_the_end_of_each_frame_on_the_grid():
    cam, clock, _ = started(phase_s=0.01)
    f0 = cam.dequeue(1.0)
    assert f0.sequence == 0
    assert f0.timestamp == pytest.approx(0.01)  # the first frame whose exposure ends after STREAMON
    assert clock.now() == pytest.approx(0.01)  # dequeue waited on the clock exactly until then
    cam.queue(f0)
    f1 = cam.dequeue(1.0)
    assert (f1.sequence, f1.timestamp) == (1, pytest.approx(0.01 + 1 / 30))
    assert f1.flags & BufferFlag.TIMESTAMP_MONOTONIC and f1.flags & BufferFlag.DONE
    assert not f1.flags & BufferFlag.TSTAMP_SRC_SOE  # end-of-frame stamps


def test_a_timeout_waits_exactly_the_timeout_on_the_clock():
    cam, clock, _ = started(buffers=1)
    f = cam.dequeue(1.0)
    t0 = clock.now()
    with pytest.raises(DeviceTimeout, match="no empty buffer"):
        cam.dequeue(0.25)
    assert clock.now() == pytest.approx(t0 + 0.25)
    cam.queue(f)


def test_drops_are_exact_sequence_gaps():
    cam, clock, _ = started(buffers=2)
    a, b = cam.dequeue(1.0), cam.dequeue(1.0)
    assert (a.sequence, b.sequence) == (0, 1)
    clock.advance(10 / 30 + 1e-6)  # ten frames arrive with no empty buffer
    cam.queue(a)
    cam.queue(b)
    c = cam.dequeue(1.0)
    assert c.sequence == 12
    assert cam.stats.sequence_gaps == 10
    assert cam.counters.dropped_no_buffer == 10


def test_the_oldest_filled_buffer_comes_first():
    cam, clock, _ = started(buffers=4)
    clock.advance(1.0)
    seqs = []
    for _ in range(4):
        f = cam.dequeue(0)
        seqs.append(f.sequence)
        cam.queue(f)
    # the four buffers were filled by the four frames right after STREAMON, later ones dropped
    assert seqs == [0, 1, 2, 3]


def test_lazy_frames_drained_unread_are_never_rendered():
    cam, clock, source = started(buffers=4)
    clock.advance(60.0)  # a long move: nothing is rendered meanwhile
    assert source.calls == []
    t = clock.now()
    f = cam.latest(timeout_s=1.0, not_before_s=t)
    assert source.calls == []
    img = f.image
    assert len(source.calls) == 1 and source.calls[0] == f.timestamp >= t
    assert img.shape == (480, 640, 3)
    cam.queue(f)
    assert cam.counters.renders == 1


def test_an_unread_image_is_gone_once_the_buffer_is_queued_back():
    cam, _, _ = started()
    f = cam.dequeue(1.0)
    cam.queue(f)
    with pytest.raises(DeviceError, match="queued back"):
        _ = f.image
    g = cam.dequeue(1.0)
    kept = g.image
    cam.queue(g)
    assert g.image is kept  # an image already read stays valid


def test_eager_rendering_happens_when_the_frame_is_taken():
    cam, clock, source = started(render="eager")
    clock.advance(0.5)  # the clock's listeners poll the camera as time passes
    assert len(source.calls) == 4  # one per filled buffer, none for the dropped frames
    assert source.calls == pytest.approx([k / 30 for k in range(1, 5)])


def test_bad_frame_source_is_reported():
    cam, _, _ = started(source=lambda t, w, h: np.zeros((h, w), np.uint8))
    f = cam.dequeue(1.0)
    with pytest.raises(DeviceError, match="frame source gave"):
        _ = f.image


def test_fault_validation_names_the_field():
    with pytest.raises(ValueError, match="drop_rate"):
        make(faults=CameraFaults(drop_rate=1.5))
    cam, _, _ = make(faults=CameraFaults(skew_rate=0.5, skew_s=0.05))
    with cam, pytest.raises(ValueError, match="skew_s"):
        cam.set_fps(30.0)  # a 50 ms skew does not fit in a 33 ms frame period


def _run(cam, clock, n):
    frames = []
    for _ in range(n):
        f = cam.dequeue(1.0)
        frames.append((f.sequence, f.timestamp, f.stale, f.error))
        _ = f.image
        cam.queue(f)
    return frames


def test_dropped_frames_are_seen_by_the_driver_as_gaps():
    cam, clock, _ = started(faults=CameraFaults(drop_rate=0.2, seed=3))
    _run(cam, clock, 300)
    assert cam.counters.dropped_fault > 30
    assert cam.stats.sequence_gaps == cam.counters.dropped_fault
    assert cam.counters.dropped_no_buffer == 0


def test_stale_frames_are_noticed_and_error_frames_flagged():
    cam, clock, _ = started(faults=CameraFaults(stale_rate=0.1, error_rate=0.05, seed=5))
    frames = _run(cam, clock, 300)
    assert cam.counters.stale_injected > 10 and cam.counters.error_injected > 5
    assert cam.stats.stale_frames == cam.counters.stale_injected
    assert cam.stats.error_frames == cam.counters.error_injected
    fresh = [t for _, t, stale, err in frames if not stale and not err]
    assert all(b > a for a, b in zip(fresh, fresh[1:], strict=False))


def test_faults_depend_on_the_seed_not_on_how_often_the_driver_looks():
    def run(step_s, seed):
        cam, clock, _ = started(faults=CameraFaults(drop_rate=0.3, seed=seed), buffers=32)
        seqs = []
        while clock.now() < 3.0:
            clock.advance(step_s)
            while True:
                try:
                    f = cam.dequeue(0)
                except DeviceTimeout:
                    break
                seqs.append(f.sequence)
                cam.queue(f)
        return [s for s in seqs if s < 80]

    fine, coarse = run(0.01, 11), run(0.5, 11)
    assert len(fine) > 40
    assert fine == coarse
    assert run(0.01, 12) != fine


def test_virtual_nodes_open_the_registered_camera():
    cam, _, _ = make()
    register_node("test-node-a", cam)
    try:
        assert open_node("test-node-a") is cam
        with pytest.raises(DeviceError, match="already registered"):
            register_node("test-node-a", make()[0])
    finally:
        unregister_node("test-node-a")
    with pytest.raises(DeviceError, match="no video node 'test-node-a'"):
        open_node("test-node-a")


def test_checkerboard_source_is_a_valid_bgr_image():
    img = checkerboard_source()(0.5, 64, 48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.max() > 0
