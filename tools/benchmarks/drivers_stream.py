"""Camera-over-network figures for ``bench drivers``: latency and frame rate of the MJPEG transport.

A simulated 30 fps camera (640x480) is served as MJPEG over HTTP on the loopback
(``sim_devices.camera_stream``) and read by the production OpenCV backend as a network camera. Each
frame's source paints its capture time (ms, 32 one-bit blocks, robust to JPEG) into the image, so
``camera_stream_latency_ms`` is the median time from capture to the driver's dequeue (JPEG encode,
HTTP, FFmpeg decode, the capture thread) and ``camera_stream_fps`` the frames received per second.
Both run in real time on the wall clock; the in-process path (no transport) has no latency to add.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from drivers.base import MonotonicClock

BITS = 32
BLOCK_PX = 16


def stamped_source(clock: MonotonicClock):
    """A frame source that writes its capture time (ms, modulo 2^32) as black/white blocks."""

    def source(timestamp_s: float, width_px: int, height_px: int) -> np.ndarray:
        img = np.full((height_px, width_px, 3), 96, np.uint8)
        ms = int(clock.now() * 1000.0) & 0xFFFFFFFF
        for b in range(BITS):
            if ms >> b & 1:
                img[:BLOCK_PX, b * BLOCK_PX:(b + 1) * BLOCK_PX] = 255
            else:
                img[:BLOCK_PX, b * BLOCK_PX:(b + 1) * BLOCK_PX] = 0
        return img

    return source


def read_stamp_ms(image: np.ndarray) -> int:
    bits = [image[2:BLOCK_PX - 2, b * BLOCK_PX + 2:(b + 1) * BLOCK_PX - 2].mean() > 128 for b in range(BITS)]
    return sum(1 << b for b, on in enumerate(bits) if on)


def bench_camera_stream(quick: bool = False) -> dict:
    from drivers.camera.config import NetworkCameraConfig, open_network_camera
    from sim_devices.camera_stream import MjpegStreamServer
    from sim_devices.cameras import SimCamera

    n = 90 if quick else 300
    clock = MonotonicClock()
    cam = SimCamera("stream", stamped_source(clock), clock, fps_choices=(30.0,), render="eager")
    server = MjpegStreamServer(cam, width_px=640, height_px=480, fps=30.0).start()
    client = open_network_camera(NetworkCameraConfig(width_px=640, height_px=480, fps=30.0, buffers=4,
                                                     url=server.url), name="stream", clock=clock)
    latencies, stamps = [], []
    try:
        client.connect()
        client.set_fps(30.0)
        client.request_buffers(4)
        client.queue_all()
        client.stream_on()
        for _ in range(10):  # warm-up: connection, decoder start
            client.read(timeout_s=5.0)
        t0 = time.perf_counter()
        for _ in range(n):
            frame = client.dequeue(timeout_s=5.0)
            now_ms = int(clock.now() * 1000.0) & 0xFFFFFFFF
            latencies.append((now_ms - read_stamp_ms(frame.image)) & 0xFFFFFFFF)
            stamps.append(frame.timestamp)
            client.queue(frame)
        elapsed = time.perf_counter() - t0
    finally:
        client.close()
        server.close()
    return {
        "camera_stream_latency_ms": float(statistics.median(latencies)),
        "camera_stream_latency_p90_ms": float(sorted(latencies)[int(0.9 * (len(latencies) - 1))]),
        "camera_stream_fps": n / elapsed,
        "camera_stream_frames": n,
        "camera_stream_period_ms": 1000.0 / 30.0,
    }


if __name__ == "__main__":
    import sys

    for key, value in bench_camera_stream("--quick" in sys.argv).items():
        print(f"{key:32s} {value:10.3f}" if isinstance(value, float) else f"{key:32s} {value:10d}")
