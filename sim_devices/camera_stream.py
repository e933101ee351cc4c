"""A simulated camera behind a network transport: its frames served as MJPEG over HTTP, as IP cameras do.

The server plays the camera's firmware: it streams the wrapped :class:`~drivers.camera.base.Camera`
(a ``SimCamera`` rendering the world), JPEG-compresses every frame and sends it to each HTTP client as
one part of a ``multipart/x-mixed-replace`` response (the format of IP cameras and YARP's mjpeg
carrier). A client opens ``url`` with ``cv2.VideoCapture`` exactly as it opens a real network camera.

Frames leave as they are produced on the camera's clock; the server thread waits for them on the wall
clock (the firmware's own time), so it never advances a lockstep clock itself. Each part carries the
frame's capture time in an ``X-Timestamp`` header (clock seconds), which OpenCV ignores.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2

from drivers.base import DeviceError, DeviceTimeout
from drivers.camera.base import Camera

log = logging.getLogger(__name__)

BOUNDARY = "mjpegframe"
STREAM_PATH = "/video.mjpg"


class MjpegStreamServer:
    """Serve ``camera`` at ``http://host:port/video.mjpg``; ``start()`` opens and streams it."""

    def __init__(
        self,
        camera: Camera,
        *,
        width_px: int,
        height_px: int,
        fps: float,
        host: str = "127.0.0.1",
        port: int = 0,
        jpeg_quality: int = 85,
        buffers: int = 4,
    ) -> None:
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be 1..100, got {jpeg_quality}")
        self.camera = camera
        self.size = (int(width_px), int(height_px))
        self.fps = float(fps)
        self.jpeg_quality = int(jpeg_quality)
        self.buffers = int(buffers)
        self._host, self._port = host, int(port)
        self._cond = threading.Condition()
        self._latest: tuple[int, float, bytes] | None = None  # (frame number, capture time, JPEG)
        self._stop = threading.Event()
        self._server: ThreadingHTTPServer | None = None
        self._threads: list[threading.Thread] = []
        self.counts: Counter[str] = Counter()

    @property
    def url(self) -> str:
        if self._server is None:
            raise RuntimeError("MjpegStreamServer not started")
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}{STREAM_PATH}"

    def start(self) -> MjpegStreamServer:
        if self._server is not None:
            return self
        cam = self.camera
        cam.connect()
        cam.set_format(*self.size)
        cam.set_fps(self.fps)
        cam.request_buffers(self.buffers)
        cam.queue_all()
        cam.stream_on()
        self._server = ThreadingHTTPServer((self._host, self._port), _handler(self))
        self._server.daemon_threads = True
        for target, name in ((self._capture, "mjpeg-capture"), (self._server.serve_forever, "mjpeg-http")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        log.info("camera %s streamed at %s", cam.name, self.url)
        return self

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        self._server = None
        try:
            self.camera.close()
        except DeviceError as exc:
            log.debug("closing streamed camera: %s", exc)

    def __enter__(self) -> MjpegStreamServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the firmware: frames in, JPEG out ----------------------------------------------------------
    def _capture(self) -> None:
        params = [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality]
        n = 0
        while not self._stop.is_set():
            try:
                frame = self.camera.dequeue(timeout_s=0)
            except DeviceTimeout:
                time.sleep(0.2 / self.fps)  # wall-clock wait of the device thread; never the world's clock
                continue
            except DeviceError as exc:
                log.warning("streamed camera %s: %s", self.camera.name, exc)
                return
            try:
                image = frame.image
                if image.ndim == 2:
                    image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
                ok, jpeg = cv2.imencode(".jpg", image, params)
                stamp = frame.timestamp
            finally:
                self.camera.queue(frame)
            if not ok:
                self.counts["encode_failures"] += 1
                continue
            n += 1
            with self._cond:
                self._latest = (n, stamp, jpeg.tobytes())
                self._cond.notify_all()
            self.counts["frames_encoded"] += 1

    def next_jpeg(self, after: int, timeout_s: float = 1.0) -> tuple[int, float, bytes] | None:
        """The newest frame after frame number ``after`` (a slow client skips frames, as on a camera)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self._stop.is_set():
                if self._latest is not None and self._latest[0] > after:
                    return self._latest
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
        return None


def _handler(server: MjpegStreamServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.0"

        def log_message(self, fmt: str, *args: object) -> None:
            log.debug("mjpeg http: " + fmt, *args)

        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            if self.path.split("?")[0] != STREAM_PATH:
                self.send_error(404, f"no stream at {self.path} (try {STREAM_PATH})")
                return
            self.send_response(200)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            server.counts["clients"] += 1
            last = 0
            try:
                while not server._stop.is_set():
                    got = server.next_jpeg(last)
                    if got is None:
                        continue
                    last, stamp, jpeg = got
                    head = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                            f"X-Timestamp: {stamp:.6f}\r\n\r\n").encode()
                    self.wfile.write(head + jpeg + b"\r\n")
                    server.counts["frames_sent"] += 1
            except (BrokenPipeError, ConnectionResetError):
                pass

    return Handler
