"""The simulated camera on a real transport: MJPEG over HTTP on the loopback, opened by the production
OpenCV backend exactly as a network camera (``cv2.VideoCapture`` on the URL, FFmpeg)."""

from __future__ import annotations

import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from drivers.base import DeviceError, MonotonicClock
from drivers.camera.config import NetworkCameraConfig, open_network_camera
from drivers.profile import parse_profile
from sim_devices.camera_stream import MjpegStreamServer
from sim_devices.cameras import SimCamera, checkerboard_source

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def server():
    cam = SimCamera("left", checkerboard_source(), MonotonicClock(), fps_choices=(30.0,))
    srv = MjpegStreamServer(cam, width_px=320, height_px=240, fps=30.0, jpeg_quality=80).start()
    yield srv
    srv.close()


def _open(url: str):
    cfg = NetworkCameraConfig(width_px=320, height_px=240, fps=30.0, buffers=4, url=url)
    cfg.validate()
    cam = open_network_camera(cfg, name="net", clock=MonotonicClock())
    cam.connect()
    return cam


def test_the_opencv_backend_reads_the_stream(server):
    cam = _open(server.url)
    try:
        fmt = cam.get_format()
        assert (fmt.width_px, fmt.height_px) == (320, 240)
        cam.set_fps(30.0)
        cam.request_buffers(4)
        cam.queue_all()
        cam.stream_on()
        frames = [cam.read(timeout_s=5.0) for _ in range(10)]
    finally:
        cam.close()
    yy, xx = np.mgrid[0:240, 0:320]
    board = (((xx // 20) + (yy // 20)) % 2).astype(bool)  # the source's pattern; its grey level tells the time
    for f in frames:
        assert f.image.shape == (240, 320, 3) and not f.error
        img = f.image.astype(float)
        level = np.median(img[board])
        diff = np.abs(img - np.where(board, level, 0.0)[..., None])
        assert level > 30 and 0 < diff.mean() < 6  # JPEG-compressed, as a real stream: close, not identical
    stamps = [f.timestamp for f in frames]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert server.counts["frames_sent"] >= 10 and server.counts["clients"] >= 1


def test_a_wrong_path_and_a_bad_url_are_clear_errors(server):
    with pytest.raises(urllib.error.HTTPError, match="404"):
        urllib.request.urlopen(server.url.replace("video.mjpg", "nothing"), timeout=5)
    with pytest.raises(ValueError, match="url: expected an http"):
        NetworkCameraConfig(url="/dev/video0").validate()
    with pytest.raises(DeviceError, match="cannot open"):
        _open("http://127.0.0.1:9/video.mjpg")  # nothing listens on the discard port


def test_a_profile_line_chooses_the_network_transport():
    text = (ROOT / "drivers" / "profiles" / "sim.toml").read_text()
    for eye in ("left", "right"):
        text = text.replace(f'type = "virtual"\nnode = "${{sim.camera_{eye}}}"',
                            f'type = "network"\nurl = "${{sim.camera_{eye}}}"')
    profile = parse_profile(text, label="sim-stream")
    assert {s.type for s in profile.cameras.values()} == {"network"}
    from drivers.workcell import open_workcell

    wc = open_workcell(profile, sim_options={"renderer": "tiny"})
    try:
        server = wc.host.emulators["cameras.left.stream"]
        assert server.url.startswith("http://127.0.0.1:")
        pair = wc.stereo.read_pair(timeout_s=10.0)
        assert pair.left.image.shape == (480, 640, 3) and pair.right.image.shape == (480, 640, 3)
        assert server.counts["frames_sent"] >= 1
    finally:
        wc.close()
