"""The OpenCV backend's adapter logic, fed by a video file through ``VideoCapture`` (no device needed).

A file stands in for ``/dev/video*``: OpenCV's file backend offers the same grab/retrieve,
``POS_MSEC`` and property calls, so format read-back, the buffer hand-over, sequence numbering from
timestamps and the end-of-stream error are exercised here; the V4L2 conformance suite covers real
devices where they exist.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drivers.base import DeviceError, MonotonicClock
from drivers.camera.opencv import OpenCVCamera


@pytest.fixture
def video(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (320, 240))
    if not writer.isOpened():
        pytest.skip("OpenCV cannot write MJPG files here")
    for i in range(12):
        writer.write(np.full((240, 320, 3), 20 * i, np.uint8))
    writer.release()
    return str(path)


def camera(path):
    return OpenCVCamera(path, name="file", clock=MonotonicClock(), api=cv2.CAP_ANY)


def test_open_failure_is_one_clear_error(tmp_path):
    cam = camera(str(tmp_path / "missing.avi"))
    with pytest.raises(DeviceError, match="cannot open"):
        cam.connect()


def test_format_is_read_back_from_the_capture(video):
    with camera(video) as cam:
        fmt = cam.get_format()
        assert (fmt.width_px, fmt.height_px, fmt.pixelformat) == (320, 240, "MJPG")
        assert cam.capability().can_stream


def test_frames_in_order_then_drops_then_end_of_stream(video):
    cam = camera(video)
    cam.connect()
    cam.set_fps(30.0)
    assert cam.request_buffers(3) == 3
    cam.queue_all()
    cam.stream_on()
    frames = [cam.dequeue(timeout_s=5.0) for _ in range(3)]
    # the buffers were filled by the first three frames; the thread went on grabbing and lost the rest
    assert [f.sequence for f in frames] == [0, 1, 2]
    assert [round(float(f.image[8:-8, 8:-8].mean()) / 20) for f in frames] == [0, 1, 2]  # lossy JPEG
    assert all(b.timestamp > a.timestamp for a, b in zip(frames, frames[1:], strict=False))
    seen = [f.sequence for f in frames]
    for f in frames:
        cam.queue(f)
    # from here on the thread may or may not be done: whatever comes is numbered by the file's own
    # frame count (dropped frames included), and the stream's end is an error, not a hang
    with pytest.raises(DeviceError, match="grab"):
        for _ in range(20):
            f = cam.dequeue(timeout_s=5.0)
            assert f.sequence > seen[-1]
            assert round(float(f.image[8:-8, 8:-8].mean()) / 20) == f.sequence
            seen.append(f.sequence)
            cam.queue(f)
    assert seen[-1] <= 11
    cam.close()
