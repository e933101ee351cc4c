"""The controller's events in rerun: the workcell in 3-D, both cameras, the guard, samples and faults.

Everything goes on one timeline, ``clock`` (the collecting clock's seconds). Entities:
``world/model`` the nominal collision model posed by the measured encoders (capsules as lines, the
guard's closest pair in red), ``world/plan/*`` the trajectories being executed (block and
head paths), ``world/label`` the stored targets, ``world/estimate`` a localiser's estimate with
its spread, ``world/sim_truth`` (simulation only, labelled so) the true block position;
``cameras/{left,right}`` the images with the detections (and the estimate reprojected); ``guard/*``
the clearance and closest pair; ``events`` rejected samples with their reason and device faults.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from controller.observe import Observer
from drivers.description import CollisionModel

log = logging.getLogger(__name__)

TIMELINE = "clock"
_GREY, _RED, _GREEN, _BLUE, _ORANGE = (170, 170, 170), (230, 40, 40), (40, 200, 60), (60, 120, 230), (240, 150, 30)
_JPEG_QUALITY = 80  # the images go into the log compressed: a raw 640x480 pair is 1.8 MB a sample
_PLAN_POINTS = 24


class ViewerUnavailable(RuntimeError):
    """The rerun SDK is not installed (``pip install calibrationless[viewer]``)."""


def _rr():
    try:
        import rerun as rr
    except ImportError:
        raise ViewerUnavailable("the viewer needs the rerun SDK: pip install 'calibrationless[viewer]'") from None
    return rr


class RerunLogger(Observer):
    """A :class:`controller.observe.ControllerObserver` that logs to a rerun recording stream.

    ``rec``: a ``rerun.RecordingStream`` (or anything with its ``log`` / ``set_time``);
    ``model``: the nominal collision model to draw the robots with (None: no 3-D robots);
    ``sim_truth``: simulation only, a callable giving the true block position (root frame, m),
    drawn under ``world/sim_truth`` and never fed back; ``tick_every``: log the 3-D pose every this
    many control ticks (the guard's clearance is logged every tick, its closest pair when it changes);
    ``image_scale``: the camera images are logged at this scale (JPEG), detections scaled alike (half
    size by default: encoding full frames would cost more than the 10% of a sample the viewer may take).
    """

    def __init__(self, rec: Any, model: CollisionModel | None = None,
                 sim_truth: Callable[[], np.ndarray] | None = None, tick_every: int = 10,
                 image_scale: float = 0.5) -> None:
        self.rr = _rr()
        self.rec = rec
        self.model = model
        self.sim_truth = sim_truth
        self.tick_every = max(1, int(tick_every))
        self.image_scale = float(image_scale)
        self._ticks = 0
        self._closest: tuple | None = None
        if model is not None:
            self._colors = np.array([_BLUE if r == "humanoid" else _ORANGE for r in model.robots], dtype=np.uint8)
            self._groups = np.asarray(model.groups)
        self._labels: list[np.ndarray] = []
        self._fixed_humanoid: dict[str, float] = {}
        self._static()

    # ------------------------------------------------------------------ construction

    @classmethod
    def recording(cls, path: str | Path, application: str = "calibrationless", **kw) -> RerunLogger:
        """Record to an ``.rrd`` file (open it later with ``rerun FILE``)."""
        rr = _rr()
        rec = rr.RecordingStream(application)
        rec.save(str(path))
        return cls(rec, **kw)

    @classmethod
    def spawned(cls, application: str = "calibrationless", **kw) -> RerunLogger:
        """Spawn a viewer process and stream to it."""
        rr = _rr()
        rec = rr.RecordingStream(application)
        rec.spawn()
        return cls(rec, **kw)

    def set_fixed_humanoid(self, joints_deg: Mapping[str, float]) -> None:
        """Joints no bus reports (held at a configured pose), to pose the model with."""
        self._fixed_humanoid = {k: float(v) for k, v in joints_deg.items()}

    def close(self) -> None:
        for name in ("flush", "disconnect"):
            fn = getattr(self.rec, name, None)
            if callable(fn):
                fn()

    # ------------------------------------------------------------------ helpers

    def _t(self, t_s: float) -> None:
        self.rec.set_time(TIMELINE, duration=float(t_s))

    def _static(self) -> None:
        rr = self.rr
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if self.model is not None:
            # what does not change with the pose is logged once (the per-tick logs carry only points)
            self.rec.log("world/model/capsules", rr.LineStrips3D([], labels=self.model.capsule_names,
                                                                 radii=self.model.radii_m), static=True)
            for b in self.model.boxes:
                pose = np.asarray(b.root_T_box, dtype=float)
                q = _quaternion_xyzw(pose[:3, :3])
                self.rec.log(f"world/model/{b.name}", rr.Boxes3D(half_sizes=[b.half_extents_m], centers=[pose[:3, 3]],
                                                                   quaternions=[q], colors=[_GREY]), static=True)

    def _pose_model(self, humanoid_deg: Mapping[str, float], placer_deg: Mapping[str, float] | None,
                    closest: Sequence[str] | None) -> None:
        if self.model is None or placer_deg is None:
            return
        rr = self.rr
        try:
            p0, p1 = self.model.capsules({**self._fixed_humanoid, **humanoid_deg}, placer_deg)
        except (ValueError, KeyError) as exc:
            log.debug("model not posed: %s", exc)
            return
        colors = self._colors
        if closest:
            colors = colors.copy()
            colors[np.isin(self._groups, closest)] = _RED
        strips = np.stack([p0[0], p1[0]], axis=1).astype(np.float32)
        self.rec.log("world/model/capsules", rr.LineStrips3D(strips, colors=colors))

    # ------------------------------------------------------------------ events

    def on_move(self, t_s, moves) -> None:
        if self.model is None or len(moves) != 2:
            return
        self._t(t_s)
        hm, pm = moves
        rr = self.rr
        t = np.linspace(0.0, max(hm.duration_s, pm.duration_s), _PLAN_POINTS)
        try:
            h = hm.positions_at(np.minimum(t, hm.duration_s))
            p = pm.positions_at(np.minimum(t, pm.duration_s))
            hj = [{**self._fixed_humanoid, **dict(zip(hm.names, row, strict=True))} for row in h]
            pj = [dict(zip(pm.names, row, strict=True)) for row in p]
            tool = np.array([_last(self.model.placer.block_pose(q))[:3, 3] for q in pj])
            head = np.array([_last(self.model.humanoid.head_pose(q))[:3, 3] for q in hj])
        except (ValueError, KeyError, AttributeError) as exc:
            log.debug("plan not drawn: %s", exc)
            return
        self.rec.log("world/plan/block", rr.LineStrips3D([tool], colors=[_ORANGE]))
        self.rec.log("world/plan/head", rr.LineStrips3D([head], colors=[_BLUE]))

    def on_tick(self, t_s, humanoid_deg, placer_deg, guard) -> None:
        self._t(t_s)
        rr = self.rr
        closest = None
        if guard is not None:
            pair = guard.pair if guard.pair is not None else guard.min_pair
            closest = tuple(pair) if pair is not None else None
            self.rec.log("guard/clearance_m", rr.Scalars(float(guard.distance_m)))
            if guard.stop:
                self.rec.log("events", rr.TextLog(f"guard stop: {guard}", level="WARN"))
        if self._ticks % self.tick_every == 0:
            self._pose_model(humanoid_deg, placer_deg, closest)
        if closest is not None and closest != self._closest:
            self.rec.log("guard/closest_pair", rr.TextLog(f"{closest[0]} - {closest[1]}: "
                                                          f"{guard.distance_m * 1e3:.1f} mm", level="DEBUG"))
        self._closest = closest
        self._ticks += 1

    def on_stereo(self, t_s, images_bgr, detections) -> None:
        self._t(t_s)
        rr = self.rr
        k = self.image_scale
        for eye, img in images_bgr.items():
            if k != 1.0:
                img = cv2.resize(img, None, fx=k, fy=k, interpolation=cv2.INTER_AREA)
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY])
            if ok:
                self.rec.log(f"cameras/{eye}/image", rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg"))
            det = detections.get(eye)
            if det is not None and np.isfinite(det.x_px):
                self.rec.log(f"cameras/{eye}/detection", rr.Boxes2D(
                    mins=[[k * det.x_px, k * det.y_px]], sizes=[[k * det.w_px, k * det.h_px]],
                    labels=[str(det.status.value)], colors=[_GREEN if det.found else _RED]))
                self.rec.log(f"cameras/{eye}/centre", rr.Points2D([[k * det.cx_px, k * det.cy_px]], colors=[_GREEN],
                                                                  radii=3))
            else:
                self.rec.log(f"cameras/{eye}/detection", rr.Clear(recursive=False))

    def on_sample(self, t_s, sample) -> None:
        self._t(t_s)
        rr = self.rr
        self._labels.append(np.asarray(sample.target_root_m, dtype=float))
        self.rec.log("world/label", rr.Points3D(np.array(self._labels), colors=[_GREEN], radii=0.004))
        self.rec.log("events", rr.TextLog(f"sample stored: RP {sample.rp.rp_id} attempt {sample.attempt}, label "
                                          f"{np.round(sample.target_root_m, 4).tolist()} m", level="INFO"))
        if self.sim_truth is not None:
            truth = np.asarray(self.sim_truth(), dtype=float)
            self.rec.log("world/sim_truth/block", rr.Points3D([truth], colors=[(255, 0, 255)], radii=0.006,
                                                             labels=["sim truth"]))

    def on_reject(self, t_s, reason) -> None:
        self._t(t_s)
        self.rec.log("events", self.rr.TextLog(f"sample rejected: {reason}", level="WARN"))

    def on_fault(self, t_s, message) -> None:
        self._t(t_s)
        self.rec.log("events", self.rr.TextLog(f"device fault: {message}", level="ERROR"))

    def on_estimate(self, t_s, position_m, std_m, pixels=None) -> None:
        self._t(t_s)
        rr = self.rr
        pos = np.asarray(position_m, dtype=float).reshape(3)
        self.rec.log("world/estimate", rr.Points3D([pos], colors=[_RED], radii=0.005, labels=["estimate"]))
        if std_m is not None:
            self.rec.log("world/estimate/spread", rr.Ellipsoids3D(
                centers=[pos], half_sizes=[np.maximum(np.asarray(std_m, dtype=float).reshape(3), 1e-4)],
                colors=[_RED]))
        if self.sim_truth is not None:
            truth = np.asarray(self.sim_truth(), dtype=float)
            self.rec.log("world/sim_truth/block", rr.Points3D([truth], colors=[(255, 0, 255)], radii=0.006,
                                                             labels=["sim truth"]))
        for eye, uv in (pixels or {}).items():
            k = self.image_scale
            self.rec.log(f"cameras/{eye}/estimate", rr.Points2D([[k * uv[0], k * uv[1]]], colors=[_RED], radii=4))


def _last(pose: np.ndarray) -> np.ndarray:
    return pose[-1] if pose.ndim == 3 else pose


def _quaternion_xyzw(r: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return [float(v) for v in Rotation.from_matrix(r).as_quat()]
