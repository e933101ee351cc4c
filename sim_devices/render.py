"""Stereo images of the true workcell, as the robot's two cameras would take them.

More in ``docs/modules.md`` (section ``sim_devices.render``).
"""

from __future__ import annotations

import functools
import logging
import math
import statistics
import time
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as p

from drivers import description as kin
from drivers.description import CameraIntrinsics
from sim_devices.egl import RenderError

log = logging.getLogger(__name__)

NEAR_M = 0.02
FAR_M = 6.0
EYES = ("left", "right")
# Where each renderer really puts a point, relative to the OpenCV pixel convention used by the
# projection matrix (measured on fronto-parallel squares): TinyRenderer samples pixel corners
# instead of centres, which shifts its images by half a pixel; the EGL plugin is exact. The
# projection is pre-shifted by the opposite amount so both renderers agree with the camera model.
RENDERER_PIXEL_SHIFT_PX: dict[str, tuple[float, float]] = {"tiny": (0.5, -0.5), "egl": (0.0, 0.0)}
# Canvas size limits by name: "full" keeps the centre near full resolution (scale about 0.88 for the
# iCub lenses); "camera" renders no more pixels than the camera has (scale about 0.70: rendering costs
# about 40% less, and the detections move by up to 0.3 px at the centre and 2 px at the box edges).
CANVAS_LIMITS_PX: dict[str, tuple[int, int] | None] = {"full": (800, 600), "camera": None}


def canvas_limit_px(name: str, cam: CameraIntrinsics) -> tuple[int, int]:
    """The ``max_canvas_px`` a canvas name stands for (``None`` in the table: the camera's own size)."""
    if name not in CANVAS_LIMITS_PX:
        raise ValueError(f"render canvas '{name}' unknown ({', '.join(CANVAS_LIMITS_PX)})")
    limit = CANVAS_LIMITS_PX[name]
    return (int(cam.width_px), int(cam.height_px)) if limit is None else limit


@dataclass(frozen=True)
class StereoPair:
    """Two BGR images (uint8, (H, W, 3)) taken at the same simulated time."""

    left: np.ndarray
    right: np.ndarray
    t_s: float
    renderer: str

    def __getitem__(self, eye: str) -> np.ndarray:
        return {"left": self.left, "right": self.right}[eye]


@dataclass(frozen=True)
class Canvas:
    """The ideal pinhole image that is rendered before the lens distortion is applied."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    scale: float


def opengl_projection(
    fx_px: float, fy_px: float, cx_px: float, cy_px: float, width_px: int, height_px: int,
    near_m: float = NEAR_M, far_m: float = FAR_M,
) -> list[float]:
    """Column-major OpenGL projection matrix of a pinhole camera (OpenCV pixel convention:
    pixel (0, 0) is the centre of the top-left pixel, v grows downward)."""
    w, h, n, f = float(width_px), float(height_px), near_m, far_m
    m = np.array(
        [
            [2 * fx_px / w, 0.0, 1.0 - 2.0 * (cx_px + 0.5) / w, 0.0],
            [0.0, 2 * fy_px / h, 2.0 * (cy_px + 0.5) / h - 1.0, 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2.0 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return [float(v) for v in m.T.reshape(-1)]


def opengl_view(world_T_eye: np.ndarray) -> list[float]:
    """Column-major view matrix of an optical frame (z forward, x right, y down)."""
    gl_T_eye = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL camera: x right, y up, looking down -z
    view = gl_T_eye @ kin.invert_transform(world_T_eye)
    return [float(v) for v in view.T.reshape(-1)]


def plan_canvas(cam: CameraIntrinsics, max_canvas_px: tuple[int, int] = (800, 600), pad_px: int = 2) -> Canvas:
    """The canvas that holds the undistorted view of every output pixel of ``cam``."""
    if not cam.has_distortion:
        return Canvas(cam.width_px, cam.height_px, cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px, 1.0)
    border = _border_pixels(cam.width_px, cam.height_px)
    xy = cam.pixels_to_normalized(border)
    xmin, ymin = xy.min(axis=0)
    xmax, ymax = xy.max(axis=0)
    ext_x, ext_y = cam.fx_px * (xmax - xmin), cam.fy_px * (ymax - ymin)
    scale = min(1.0, (max_canvas_px[0] - 2 * pad_px - 1) / ext_x, (max_canvas_px[1] - 2 * pad_px - 1) / ext_y)
    fx, fy = cam.fx_px * scale, cam.fy_px * scale
    width = int(math.ceil(fx * (xmax - xmin))) + 2 * pad_px + 1
    height = int(math.ceil(fy * (ymax - ymin))) + 2 * pad_px + 1
    return Canvas(width, height, float(fx), float(fy), float(-fx * xmin + pad_px), float(-fy * ymin + pad_px),
                  float(scale))


def _border_pixels(width: int, height: int) -> np.ndarray:
    u = np.arange(width, dtype=float)
    v = np.arange(height, dtype=float)
    return np.concatenate(
        [
            np.column_stack([u, np.zeros_like(u)]),
            np.column_stack([u, np.full_like(u, height - 1)]),
            np.column_stack([np.zeros_like(v), v]),
            np.column_stack([np.full_like(v, width - 1), v]),
        ]
    )


@functools.lru_cache(maxsize=16)
def distortion_maps(cam: CameraIntrinsics, canvas: Canvas) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` tables: for every output (distorted) pixel, where it lies on the canvas.

    Cached per (camera, canvas): the tables are read-only and shared by every renderer."""
    u, v = np.meshgrid(np.arange(cam.width_px, dtype=float), np.arange(cam.height_px, dtype=float))
    uv = np.column_stack([u.ravel(), v.ravel()])
    xy = cam.pixels_to_normalized(uv)
    map_x = (canvas.fx_px * xy[:, 0] + canvas.cx_px).reshape(cam.height_px, cam.width_px).astype(np.float32)
    map_y = (canvas.fy_px * xy[:, 1] + canvas.cy_px).reshape(cam.height_px, cam.width_px).astype(np.float32)
    map_x.flags.writeable = False
    map_y.flags.writeable = False
    return map_x, map_y


class StereoRenderer:
    """Renders the world's two cameras. Build one per world; it precomputes the lens tables.

    ``noise_std`` is the standard deviation of additive Gaussian sensor noise in 8-bit grey levels
    (0 turns it off); the noise is drawn from a generator seeded with ``seed``. ``distortion=False``
    renders ideal pinhole images with the true intrinsics (useful to test detectors).
    """

    def __init__(
        self,
        world,
        *,
        renderer: str | None = None,
        noise_std: float = 2.0,
        seed: int = 0,
        distortion: bool = True,
        max_canvas_px: tuple[int, int] | str = (800, 600),
        cameras: dict[str, CameraIntrinsics] | None = None,
        parallel: bool = False,
    ) -> None:
        # max_canvas_px may name a limit of CANVAS_LIMITS_PX instead of giving it
        self.world = world
        if renderer is not None:
            world.use_renderer(renderer)
        self.renderer = world.renderer
        self._renderer_flag = p.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else p.ER_TINY_RENDERER
        cams = world.true_cameras() if cameras is None else dict(cameras)
        self.cameras = {eye: (cam if distortion else cam.without_distortion()) for eye, cam in cams.items()}
        self.noise_std = float(noise_std)
        self._rng = np.random.default_rng(seed)
        self.canvases: dict[str, Canvas] = {}
        self._maps: dict[str, tuple[np.ndarray, np.ndarray] | None] = {}
        self._proj: dict[str, list[float]] = {}
        self.max_canvas_px = max_canvas_px
        for eye in EYES:
            cam = self.cameras[eye]
            limit = canvas_limit_px(max_canvas_px, cam) if isinstance(max_canvas_px, str) else max_canvas_px
            canvas = plan_canvas(cam, limit)
            self.canvases[eye] = canvas
            self._maps[eye] = distortion_maps(cam, canvas) if cam.has_distortion else None
            du, dv = RENDERER_PIXEL_SHIFT_PX[self.renderer]
            self._proj[eye] = opengl_projection(
                canvas.fx_px, canvas.fy_px, canvas.cx_px - du, canvas.cy_px - dv, canvas.width_px, canvas.height_px
            )
        self._noise_bank = self._make_noise_bank()
        self._worker: _RenderWorker | None = None
        if parallel:
            self._worker = _RenderWorker(
                world, self.cameras["right"], self.canvases["right"], self._proj["right"], self._renderer_flag
            )
        self.parallel = parallel
        log.info(
            "renderer %s, canvases %s", self.renderer,
            {e: (c.width_px, c.height_px, round(c.scale, 3)) for e, c in self.canvases.items()},
        )

    def _make_noise_bank(self, frames: int = 4, pad: int = 16) -> np.ndarray | None:
        if self.noise_std <= 0:
            return None
        h = max(c.height_px for c in self.cameras.values()) + pad
        w = max(c.width_px for c in self.cameras.values()) + pad
        bank = self._rng.normal(0.0, self.noise_std, size=(frames, h, w, 3))
        return np.clip(np.round(bank), -127, 127).astype(np.int16)

    def _request(self, eye: str) -> tuple:
        canvas = self.canvases[eye]
        world_T_eye = self.world.world_T_root @ _eye_pose_shown(self.world, eye)
        return canvas.width_px, canvas.height_px, opengl_view(world_T_eye), self._proj[eye]

    def _render_rgba(self, eye: str) -> np.ndarray:
        world = self.world
        world.sync()
        w, h, view, proj = self._request(eye)
        with world.lock:
            return _camera_image(world.client, w, h, view, proj, self._renderer_flag)

    def render_ideal(self, eye: str) -> np.ndarray:
        """The undistorted canvas image (BGR) of one eye, before lens and noise."""
        return cv2.cvtColor(self._render_rgba(eye), cv2.COLOR_RGBA2BGR)

    def render_eye(self, eye: str) -> np.ndarray:
        """One camera image: BGR uint8 of the camera's size, distorted and noisy."""
        if eye not in EYES:
            raise ValueError(f"eye must be 'left' or 'right', not {eye!r}")
        return self._add_noise(_lens_to_bgr(self._render_rgba(eye), self._maps[eye]))

    def _add_noise(self, img: np.ndarray) -> np.ndarray:
        if self._noise_bank is not None:
            k = int(self._rng.integers(len(self._noise_bank)))
            h, w = img.shape[:2]
            oy = int(self._rng.integers(self._noise_bank.shape[1] - h + 1))
            ox = int(self._rng.integers(self._noise_bank.shape[2] - w + 1))
            noise = self._noise_bank[k, oy : oy + h, ox : ox + w]
            noisy = np.add(img, noise, dtype=np.int16)  # one temporary, clipped in place
            np.clip(noisy, 0, 255, out=noisy)
            img = noisy.astype(np.uint8)
        return img

    def render_pair(self) -> StereoPair:
        """Both eyes at the current simulated time (with ``parallel``, the right eye is drawn and
        bent through its lens by a worker process while this one draws the left)."""
        if self._worker is None:
            left = self.render_eye("left")
            right = self.render_eye("right")
        else:
            world = self.world
            world.sync()
            self._worker.submit(world, opengl_view(world.world_T_root @ _eye_pose_shown(world, "right")))
            left = self.render_eye("left")
            right = self._add_noise(self._worker.result())
        return StereoPair(left, right, self.world.clock.now(), self.renderer)

    def close(self) -> None:
        """Stop the worker process (if any)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def __enter__(self) -> StereoRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _eye_pose_shown(world, eye: str) -> np.ndarray:
    """``root_T_eye`` of the scene being drawn: the pinned past state if any, else now."""
    pin = world.render_pin
    if pin is None:
        return world.true_eye_pose_root(eye)
    return world.true_eye_pose_root(eye, pin.humanoid_deg)


@dataclass(frozen=True)
class SceneState:
    """What the cameras see of the world at one instant: every joint of both robots (true angles)."""

    t_s: float
    humanoid_deg: dict[str, float]
    motors_deg: dict[str, float]


class SceneHistory:
    """The world's recent states, one per clock tick, so that a frame shows the scene of its exposure.

    A clock listener records the joints of both robots after every advance of the simulated clock
    (the world's true state), keeping ``span_s`` of history. ``state_at(t)`` interpolates linearly
    between the two recorded ticks around ``t`` (servo motion within one tick of the control loop
    is smooth); before the history it gives the oldest state, after it the current one.
    ``showing(state)`` pins a state on the world while a frame is drawn (``World.render_pin``).
    """

    def __init__(self, world, span_s: float = 1.0) -> None:
        from collections import deque

        self.world = world
        self.span_s = float(span_s)
        self._t: deque[float] = deque()
        self._states: deque[SceneState] = deque()
        self._record(world.clock.now())
        world.clock.add_listener(self._record)

    def _now_state(self, t_s: float) -> SceneState:
        w = self.world
        return SceneState(float(t_s), w.humanoid_joints_deg(), w.placer_motors_deg())

    def _record(self, t_s: float) -> None:
        if self._t and t_s <= self._t[-1]:
            return
        self._t.append(float(t_s))
        self._states.append(self._now_state(t_s))
        while len(self._t) > 2 and self._t[1] < t_s - self.span_s:
            self._t.popleft()
            self._states.popleft()

    def state_at(self, t_s: float) -> SceneState:
        import bisect

        if not self._t or t_s >= self._t[-1]:
            return self._now_state(t_s)
        k = bisect.bisect_right(self._t, t_s)
        if k == 0:
            log.debug("scene state at %.4f s is older than the history; using the oldest", t_s)
            return self._states[0]
        a, b = self._states[k - 1], self._states[k]
        f = (t_s - a.t_s) / (b.t_s - a.t_s)
        return SceneState(
            float(t_s),
            {n: v + f * (b.humanoid_deg[n] - v) for n, v in a.humanoid_deg.items()},
            {n: v + f * (b.motors_deg[n] - v) for n, v in a.motors_deg.items()},
        )

    def showing(self, state: SceneState):
        """Context manager: the renderers draw ``state`` inside the block."""
        import contextlib

        @contextlib.contextmanager
        def pinned():
            world = self.world
            with world.lock:
                previous = world.render_pin
                world.render_pin = state
                try:
                    yield state
                finally:
                    world.render_pin = previous

        return pinned()

    def close(self) -> None:
        try:
            self.world.clock.remove_listener(self._record)
        except (AttributeError, ValueError):
            pass


def _camera_image(client, width: int, height: int, view, proj, renderer_flag: int) -> np.ndarray:
    if renderer_flag == p.ER_BULLET_HARDWARE_OPENGL:
        # The EGL plugin ignores shadow=0: its normal mode draws a full shadow-map pass before every
        # image (about half the cost of an image on a software GL). Its projective-texture mode is
        # the same shading in one pass without shadows; with the camera's own view and projection
        # as the texture projection, the untextured bodies of the workcell look as in the normal
        # mode, minus the shadows that shadow=0 asks to leave out. The geometry is identical.
        _, _, rgba, _, _ = client.getCameraImage(
            width, height, view, proj, shadow=0, renderer=renderer_flag,
            flags=p.ER_NO_SEGMENTATION_MASK | p.ER_USE_PROJECTIVE_TEXTURE,
            projectiveTextureView=view, projectiveTextureProj=proj,
        )
    else:
        _, _, rgba, _, _ = client.getCameraImage(
            width, height, view, proj, shadow=0, renderer=renderer_flag, flags=p.ER_NO_SEGMENTATION_MASK
        )
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)


def _lens_to_bgr(rgba: np.ndarray, maps: tuple[np.ndarray, np.ndarray] | None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """The canvas bent through the lens (``maps``; ``None``: no lens), as BGR (into ``out`` if given).

    The lens comes first, on the four channels: the remap treats every channel alike, so the
    result is the same as converting the canvas first, and the conversion then works on the
    smaller camera image.
    """
    if maps is not None:
        rgba = cv2.remap(rgba, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if out is None:
        return cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR)
    return cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR, dst=out)


class _RenderWorker:
    """A process with its own copy of the world's bodies that renders one camera on request.

    Only joint states are mirrored (the scene is rebuilt from the same robot instance), so it
    shows what the world shows as long as nobody edits the pybullet bodies directly. It returns
    the image after the lens (without noise, which the caller's seeded generator adds).

    The image comes back through a shared memory-mapped file, the pipe carrying only the request
    and a one-line answer: a 640x480 image through a pipe is some fifteen hand-offs of its 64 KiB
    buffer between the two processes, each a wait for the scheduler on a busy machine.
    """

    def __init__(self, world, cam: CameraIntrinsics, canvas: Canvas, proj: list[float], flag: int) -> None:
        import mmap
        import multiprocessing as mp
        import os
        import tempfile

        self._shape = (cam.height_px, cam.width_px, 3)
        size = int(np.prod(self._shape))
        shm_dir = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, self._path = tempfile.mkstemp(prefix="stereo-render-", suffix=".img", dir=shm_dir)
        try:
            os.ftruncate(fd, size)
            self._mmap = mmap.mmap(fd, size)
        except OSError:
            self._unlink()
            raise
        finally:
            os.close(fd)
        self._image = np.frombuffer(self._mmap, dtype=np.uint8).reshape(self._shape)
        ctx = mp.get_context("spawn")  # a fresh interpreter: forking a live pybullet client is unsafe
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_worker_main,
            args=(child, world.instance.to_json(), world.renderer, cam, canvas, proj, flag, self._path),
            daemon=True,
            name="stereo-render-worker",
        )
        self._proc.start()
        child.close()
        try:
            status = self._conn.recv()
        except EOFError:
            status = "worker exited"
        self._unlink()  # both processes have mapped it: nothing is left behind, however they end
        if status != "ready":
            self.close()
            raise RenderError(f"render worker failed to start: {status}")

    def _unlink(self) -> None:
        import os

        try:
            os.unlink(self._path)
        except OSError:
            pass

    def submit(self, world, view: list[float]) -> None:
        pin = world.render_pin
        if pin is None:
            self._conn.send((world.humanoid_joints_deg(), world.placer_motors_deg(), view))
        else:
            self._conn.send((dict(pin.humanoid_deg), dict(pin.motors_deg), view))

    def result(self) -> np.ndarray:
        data = self._conn.recv_bytes()
        if data[:6] == b"error:":
            raise RenderError(f"render worker: {data[6:].decode()}")
        return self._image.copy()  # the next request overwrites the shared image

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=5.0)
        self._conn.close()
        self._image = None  # type: ignore[assignment]
        try:
            self._mmap.close()
        except BufferError:  # a caller still holds a view; the mapping goes with the process
            pass
        self._unlink()


def _worker_main(conn, instance_json: str, renderer: str, cam, canvas, proj, flag: int, image_path: str) -> None:
    import mmap

    from sim_devices.instance import RobotInstance
    from sim_devices.world import World

    # the worker draws while the parent draws the other eye: OpenCV's own threads would only take
    # the parent's core
    cv2.setNumThreads(1)
    try:
        world = World(RobotInstance.from_json(instance_json), renderer=renderer)
        maps = distortion_maps(cam, canvas) if cam.has_distortion else None
        shape = (cam.height_px, cam.width_px, 3)
        with open(image_path, "r+b") as fh:
            buf = mmap.mmap(fh.fileno(), int(np.prod(shape)))
        out = np.frombuffer(buf, dtype=np.uint8).reshape(shape)
    except Exception as e:  # reported to the parent, which raises
        conn.send(f"{type(e).__name__}: {e}")
        return
    conn.send("ready")
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            joints, motors, view = msg
            try:
                for name, value in joints.items():
                    world.humanoid.set_joint_position_deg(name, value)
                for name, value in motors.items():
                    world.placer.set_joint_position_deg(name, value)
                world.sync()
                rgba = _camera_image(world.client, canvas.width_px, canvas.height_px, view, proj, flag)
                _lens_to_bgr(rgba, maps, out)
                conn.send_bytes(b"ok")
            except Exception as e:
                conn.send_bytes(b"error:" + f"{type(e).__name__}: {e}".encode())
    except EOFError:
        pass
    finally:
        del out
        buf.close()
        world.close()


def measure_render_pair_ms(
    renderer: str = "tiny", n: int = 10, seed: int = 0, warmup: int = 2, parallel: bool = False
) -> dict:
    """Median and spread of the time per stereo pair (render + distort + noise) on a typical view.

    Builds a world for ``RobotInstance.sample(seed)`` with the given renderer, looks at a block in
    the workspace and renders ``warmup + n`` pairs (``parallel``: the right eye in a worker
    process). Returns ``{"renderer", "parallel", "median_ms", "p90_ms", "min_ms", "cpu_ms", "n",
    "canvas"}``; raises ``RenderError`` if the renderer cannot be used.
    """
    from sim_devices.instance import RobotInstance
    from sim_devices.world import World

    with World(RobotInstance.sample(seed), renderer=renderer) as world:
        world.place_block_root((-0.36, -0.08, 0.04))
        world.set_humanoid_pose_deg({"neck_pitch": -25.0, "eyes_tilt": -18.0, "eyes_vergence": 12.0})
        with StereoRenderer(world, seed=seed, parallel=parallel) as r:
            times, cpu = [], []
            for i in range(warmup + n):
                t0, c0 = time.perf_counter(), time.process_time()
                r.render_pair()
                if i >= warmup:
                    times.append((time.perf_counter() - t0) * 1000.0)
                    cpu.append((time.process_time() - c0) * 1000.0)
        times.sort()
        c = r.canvases["left"]
        return {
            "renderer": world.renderer,
            "parallel": parallel,
            "median_ms": statistics.median(times),
            "p90_ms": times[min(len(times) - 1, int(round(0.9 * (len(times) - 1))))],
            "min_ms": times[0],
            # CPU time of this process per pair (all its threads; not the worker's): what a pair
            # costs when the machine is busy with other work and wall times are inflated
            "cpu_ms": statistics.median(cpu),
            "n": n,
            "canvas": [c.width_px, c.height_px, round(c.scale, 4)],
        }
