"""The object's position from the cameras: detect, localise, filter, classify, and look at it.

``VisualTarget`` (a :class:`~controller.reach.target.TargetSource`) grabs stereo pairs, runs the detectors and the
localiser on the encoders of each pair's exposure (``JointHistory``), filters the estimates, feeds the hand
correction, and drives the gaze; ``VisionConfig`` holds its thresholds.
"""

from __future__ import annotations

import bisect
import dataclasses
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from calibrationless.features import JOINT_NAMES, feature_vector
from calibrationless.vision import DetectionStatus
from controller.gaze import GazeServo
from controller.reach.config import ReachError, VisionConfig
from controller.reach.hand import HandCorrection
from controller.reach.target import TargetEstimate, TargetFilter
from drivers.base import DeviceError
from drivers.description import NOMINAL_HUMANOID
from drivers.description.gaze import look_at as fixate
from drivers.description.names import GAZE_JOINTS

log = logging.getLogger(__name__)


class PointLocaliser(Protocol):
    def predict(self, features: np.ndarray) -> np.ndarray: ...


class Classifier(Protocol):
    def predict_proba(self, features: np.ndarray) -> np.ndarray: ...


@dataclass
class VisionFrame:
    """The last stereo pair the visual source used (for videos and reports)."""

    t_s: float
    left_bgr: np.ndarray | None  # kept only with ``keep_frames`` (or handed to ``on_frame``)
    left_detection: Any
    right_detection: Any
    measurement_m: np.ndarray | None
    estimate_m: np.ndarray | None
    left_marker: Any = None  # the hand marker's detections (None without a marker detector)
    right_marker: Any = None
    marker_m: np.ndarray | None = None  # the marker's placement by the localiser


@dataclass
class VisionStats:
    frames: int = 0
    used: int = 0
    not_seen: int = 0
    truncated: int = 0
    occluded: int = 0
    extrapolated: int = 0
    gated: int = 0
    hidden_by_hand: int = 0  # pairs where the hand's marker meets the block in an image
    marker_seen: int = 0  # pairs with the hand marker whole in both images
    marker_used: int = 0  # ... whose placement went into the hand correction
    detect_s: float = 0.0
    localise_s: list[float] = field(default_factory=list)


def _touching(a: Any, b: Any, gap_px: float = 2.0) -> bool:
    """Whether two detections' boxes overlap or come within ``gap_px`` of each other."""
    if a.status is DetectionStatus.NOT_FOUND or b.status is DetectionStatus.NOT_FOUND:
        return False
    return (a.x_px < b.x_px + b.w_px + gap_px and b.x_px < a.x_px + a.w_px + gap_px
            and a.y_px < b.y_px + b.h_px + gap_px and b.y_px < a.y_px + a.h_px + gap_px)


class JointHistory:
    """The encoders of the last ``span_s`` (one reading per control tick), read back at any time.

    A stereo pair is exposed some tens of milliseconds before it is processed (the transport
    latency), so the localiser must see the joints of the pair's exposure, not of the tick that
    processes it: ``at(t)`` interpolates linearly between the ticks around ``t`` (before the
    history: the oldest reading; after it: the newest).
    """

    def __init__(self, span_s: float = 1.0) -> None:
        self.span_s = float(span_s)
        self._t: deque[float] = deque()
        self._q: deque[dict[str, float]] = deque()

    def clear(self) -> None:
        self._t.clear()
        self._q.clear()

    def record(self, t_s: float, joints_deg: Mapping[str, float]) -> None:
        if self._t and t_s <= self._t[-1]:
            self._q[-1] = dict(joints_deg)
            return
        self._t.append(float(t_s))
        self._q.append(dict(joints_deg))
        while len(self._t) > 2 and self._t[1] < t_s - self.span_s:
            self._t.popleft()
            self._q.popleft()

    def at(self, t_s: float) -> dict[str, float] | None:
        if not self._t:
            return None
        if t_s >= self._t[-1]:
            return dict(self._q[-1])
        if t_s <= self._t[0]:
            return dict(self._q[0])
        k = bisect.bisect_right(self._t, t_s)
        t0, t1 = self._t[k - 1], self._t[k]
        a, b = self._q[k - 1], self._q[k]
        f = (t_s - t0) / (t1 - t0)
        return {n: v + f * (b.get(n, v) - v) for n, v in a.items()}


class VisualTarget:
    """The object's position from the cameras: detect, localise, filter, classify, and look at it.

    ``stereo``: a ``StereoCamera``-like object (``grab_pair(timeout_s, not_before_s, latest)``,
    ``release``); ``detector``: ``detect(image) -> Detection``; ``localiser``: anything with
    ``predict((N, 21)) -> (N, 3)`` (the numpy runtime, the geometric baseline), used through
    ``predict_one`` and ``extrapolated`` when it has them; ``reachability``: ``predict_proba``
    (optional); ``gaze`` and ``head``: a gaze servo and the joint bus that streams its set points
    (optional: without them the head stays still).

    A detection is used only when both eyes find the object whole (not touching the border) and
    its area has not shrunk well below the recent median (something in front of it). A new pair is
    processed every ``vision_period_s``.

    With a ``marker_detector`` and a ``hand`` (:class:`HandCorrection`) the same pairs are searched
    for the hand's marker; a marker whole in both eyes (and not shrunk, as the block is checked) is
    placed by the same localiser and fed to the correction, whose offset every estimate carries.
    When the block's blob meets the marker's in an image, the marker (nearer the eyes) hides part
    of the block: that block detection is not used and the estimate is held (``hidden_hold_s``),
    unless the object is moving or the detection, its blob as large as before, places it well away
    from the held estimate.
    The gaze then aims ``hand_gaze_weight`` of the way from the block toward the marker in each eye
    that sees both, so that the hand stays in view too.
    """

    def __init__(
        self,
        stereo: Any,
        detector: Any,
        localiser: PointLocaliser,
        *,
        reachability: Classifier | None = None,
        reach_threshold: float | None = None,
        abort_threshold: float | None = None,
        target_filter: TargetFilter | None = None,
        gaze: GazeServo | None = None,
        head: Any | None = None,
        vision_period_s: float | None = None,
        far_vision_period_s: float | None = None,
        occlusion_ratio: float | None = None,
        keep_frames: bool = False,
        on_frame: Callable[[VisionFrame], None] | None = None,
        marker_detector: Any | None = None,
        hand: HandCorrection | None = None,
        hand_gaze_weight: float | None = None,
        config: VisionConfig | None = None,
    ) -> None:
        given = {"vision_period_s": vision_period_s, "far_vision_period_s": far_vision_period_s,
                 "occlusion_ratio": occlusion_ratio, "hand_gaze_weight": hand_gaze_weight}
        cfg = dataclasses.replace(config or VisionConfig(), **{k: v for k, v in given.items() if v is not None})
        if not cfg.far_vision_period_s:
            cfg = dataclasses.replace(cfg, far_vision_period_s=None)
        self.config = cfg = cfg.validate()
        self.stereo = stereo
        self.detector = detector
        self.localiser = localiser
        self.reachability = reachability
        default = float(getattr(reachability, "threshold", 0.5)) if reachability is not None else 0.5
        self.reach_threshold = default if reach_threshold is None else float(reach_threshold)
        self.abort_threshold = (cfg.abort_share * self.reach_threshold if abort_threshold is None
                                else float(abort_threshold))
        if not 0.0 <= self.abort_threshold <= self.reach_threshold < 1.0:
            raise ReachError("VisualTarget: need 0 <= abort_threshold <= reach_threshold < 1")
        self.filter = target_filter or TargetFilter()
        self.gaze = gaze
        self.head = head
        self.vision_period_s = float(cfg.vision_period_s)
        self.far_vision_period_s = float(cfg.far_vision_period_s or cfg.vision_period_s)
        self.occlusion_ratio = float(cfg.occlusion_ratio)
        self.phase: Any = None
        self.keep_frames = keep_frames
        self.on_frame = on_frame
        self.stats = VisionStats()
        self.last_frame: VisionFrame | None = None
        self._areas: deque[float] = deque(maxlen=cfg.area_window)
        self._t_last: float | None = None
        self._t_seen: float | None = None
        self._status = "not_seen"
        self._prob: float | None = None
        self._predict_one = getattr(localiser, "predict_one", None)
        self._extrapolated = getattr(localiser, "extrapolated", None)
        self._dt_last = 0.01
        self._t_prev_poll: float | None = None
        if (marker_detector is None) != (hand is None):
            raise ReachError("VisualTarget: a marker detector and a hand correction go together")
        self.marker_detector = marker_detector
        self.hand = hand
        self.hand_gaze_weight = float(cfg.hand_gaze_weight)
        self._marker_areas: deque[float] = deque(maxlen=cfg.area_window)
        self._joints = JointHistory(cfg.joint_history_s)
        self._t_hidden: float | None = None
        self._last_boxes: tuple[Any, Any] = (None, None)  # the block's last detections used
        # a calibrated localiser's sigma and 95 % radius of the block's recent measurements (this look's)
        self._full = getattr(localiser, "predict_full", None) if getattr(localiser, "is_calibrated", False) else None
        # the numpy runtime's single-vector path with its sigma (about half predict_full's time)
        cal = getattr(getattr(localiser, "model", None), "calibration", None)
        self._sigma_one = getattr(localiser, "estimate_one", None) if cal is not None else None
        self._radius_of = getattr(cal, "radius_m", None)
        self._sigmas: deque[np.ndarray] = deque(maxlen=self.filter.window)
        self._radii: deque[float] = deque(maxlen=self.filter.window)
        self.look = 0  # which look of the object the estimates come from (see relook)
        self._ramp: _HeadRamp | None = None

    def reset(self) -> None:
        self.filter.reset()
        self._areas.clear()
        self._marker_areas.clear()
        self._joints.clear()
        self._t_hidden = None
        self._last_boxes = (None, None)
        self._sigmas.clear()
        self._radii.clear()
        self.look = 0
        self._ramp = None
        if self.hand is not None:
            self.hand.reset()
        self._t_last = None
        self._t_seen = None
        self._status = "not_seen"
        self._prob = None
        if self.gaze is not None:
            self.gaze.reset()

    @property
    def seen_s(self) -> float | None:
        """When the object was last used (clock time), or None."""
        return self._t_seen

    def locate(self, features: np.ndarray) -> tuple[np.ndarray, bool]:
        """(position (3,), extrapolated) for one feature vector."""
        if self._predict_one is not None:
            p = np.asarray(self._predict_one(features), dtype=float).reshape(3)
        else:
            p = np.asarray(self.localiser.predict(features[None, :]), dtype=float).reshape(3)
        extra = bool(self._extrapolated(features[None, :])[0]) if self._extrapolated is not None else False
        return p, extra or not bool(np.all(np.isfinite(p)))

    def locate_with_sigma(self, features: np.ndarray) -> tuple[np.ndarray, bool, np.ndarray | None, float | None]:
        """(position (3,), extrapolated, calibrated sigma (3,) or None, 95 % radius or None) for one vector."""
        if self._sigma_one is not None and self._radius_of is not None:
            p, sigma = self._sigma_one(features)
            p = np.asarray(p, dtype=float).reshape(3)
            extra = self._extrapolated is not None and bool(self._extrapolated(features[None, :])[0])
            extra = extra or not bool(np.all(np.isfinite(p)))
            if sigma is None:
                return p, extra, None, None
            sigma = np.asarray(sigma, dtype=float).reshape(3)
            return p, extra, sigma, float(self._radius_of(sigma))
        if self._full is None:
            p, extra = self.locate(features)
            return p, extra, None, None
        est = self._full(features[None, :])
        p = np.asarray(est.position_m, dtype=float).reshape(-1, 3)[0]
        extra = bool(np.asarray(est.extrapolated)[0]) or not bool(np.all(np.isfinite(p)))
        sigma = None if est.sigma_m is None else np.asarray(est.sigma_m, dtype=float).reshape(-1, 3)[0]
        radius = None if est.radius_m is None else float(np.asarray(est.radius_m).reshape(-1)[0])
        return p, extra, sigma, radius

    def relook(self, now_s: float, joints_deg: Mapping[str, float]) -> bool:
        """Look at the object again from the next head pose (``VisionConfig.relook_neck_shares``): the neck
        takes that share of the head turn toward the current estimate, the eyes centre and verge on it
        (nominal model, within the joint limits). The head ramps there; the new look's estimates start
        afresh once it has been still ``relook_settle_s``. False when there is no head, no estimate or no
        pose left."""
        shares = self.config.relook_neck_shares
        p = self.filter.estimate(now_s)
        if self.head is None or p is None or self.look >= len(shares):
            return False
        base = {n: float(v) for n, v in joints_deg.items()}
        base["neck_pitch"] = base["neck_yaw"] = 0.0
        limits = self.gaze.limits_deg if self.gaze is not None else None
        pose = fixate(NOMINAL_HUMANOID, base, p, neck_share=float(shares[self.look]), limits_deg=limits)
        start = {n: float(joints_deg[n]) for n in GAZE_JOINTS}
        goal = {n: float(pose[n]) for n in GAZE_JOINTS}
        log.info("vision: looking again from neck pitch %.1f yaw %.1f deg (was %.1f, %.1f)", goal["neck_pitch"],
                 goal["neck_yaw"], start["neck_pitch"], start["neck_yaw"])
        self._ramp = _HeadRamp(start, goal, self.config.relook_speed_deg_s)
        self.look += 1
        self.filter.reset()
        self._sigmas.clear()
        self._radii.clear()
        self._status = "unsteady"
        self._t_seen = None
        return True

    def _relooking(self, now_s: float, joints_deg: Mapping[str, float]) -> TargetEstimate:
        """A tick of the head's move to the next look's pose: no pairs are used until it has settled."""
        assert self._ramp is not None and self.head is not None
        dt = self._dt_last if self._t_prev_poll is None else max(now_s - self._t_prev_poll, 1e-6)
        self._t_prev_poll, self._dt_last = now_s, dt
        ramp = self._ramp
        cmd = ramp.step(dt)
        if cmd is not None:
            self.head.move_direct(cmd)
        elif ramp.done_s is None:
            ramp.done_s = now_s
        elif now_s - ramp.done_s >= self.config.relook_settle_s:
            self._ramp = None
            if self.gaze is not None:
                self.gaze.reset({**joints_deg, **ramp.goal})
            self._t_last = ramp.done_s  # the next pair exposed once the head was still
        offset = self.hand.offset_m if self.hand is not None else None
        return TargetEstimate("unsteady", None, None, self._prob, False, now_s, False, offset, look=self.look)

    def _process(self, now_s: float, joints_deg: Mapping[str, float]) -> bool:
        pair = self.stereo.grab_pair(timeout_s=self.config.grab_timeout_s, not_before_s=self._t_last, latest=True)
        try:
            left_img = pair.left.image
            right_img = pair.right.image
            t_image = 0.5 * (float(getattr(pair.left, "timestamp", now_s)) + float(getattr(pair.right, "timestamp",
                                                                                             now_s)))
        finally:
            self.stereo.release(pair)
        if not math.isfinite(t_image) or t_image > now_s:
            t_image = now_s
        # the encoders of the pair's exposure (the tick's own are up to a transport latency later)
        joints_deg = self._joints.at(t_image) or joints_deg
        self.stats.frames += 1
        t0 = time.perf_counter()
        dl = self.detector.detect(left_img)
        dr = self.detector.detect(right_img)
        ml = mr = None
        if self.marker_detector is not None:
            ml = self.marker_detector.detect(left_img)
            mr = self.marker_detector.detect(right_img)
        self.stats.detect_s += time.perf_counter() - t0
        measurement = None
        cfg = self.config
        # a truncated blob still says which way to look
        centres = (None if dl.status is DetectionStatus.NOT_FOUND else (dl.cx_px, dl.cy_px),
                   None if dr.status is DetectionStatus.NOT_FOUND else (dr.cx_px, dr.cy_px))
        if ml is not None and mr is not None and self.hand_gaze_weight > 0.0:
            w = self.hand_gaze_weight
            centres = tuple(
                c if c is None or m.status is DetectionStatus.NOT_FOUND else
                (c[0] + w * (m.cx_px - c[0]), c[1] + w * (m.cy_px - c[1]))
                for c, m in zip(centres, (ml, mr), strict=True)
            )
        marker_s, marker_m = 0.0, None
        if ml is not None and mr is not None and ml.found and mr.found:
            t1 = time.thread_time()
            marker_m = self._marker(ml, mr, joints_deg, t_image)
            marker_s = time.thread_time() - t1
        if self.gaze is not None:
            self.gaze.update(centres[0], centres[1], joints_deg, now_s)
        # in an eye that no longer sees the block whole, where it was last seen whole counts
        hidden = ml is not None and mr is not None and any(
            _touching(d if d.found else last, m, cfg.touch_gap_px)
            for d, last, m in zip((dl, dr), self._last_boxes, (ml, mr), strict=True) if last is not None or d.found
        )
        if hidden and dl.found and dr.found and self._t_seen is not None:
            # ... unless the object moves: then a current, if pulled, measurement beats a stale one
            held = self.filter.estimate(now_s)
            moving = float(np.linalg.norm(self.filter.v)) > cfg.hidden_speed_m_s
            if held is None or moving:
                hidden = False
            else:
                t1 = time.thread_time()
                f = feature_vector(dl.box, dr.box, {n: joints_deg[n] for n in JOINT_NAMES})
                p, extra = self.locate(f)
                # a blob that shrank is cut by the hand, not moved
                med = float(np.median(self._areas)) if self._areas else 0.0
                cut = 0.5 * (dl.area_px + dr.area_px) < cfg.hidden_area_ratio * med
                hidden = extra or cut or float(np.linalg.norm(p - held)) <= cfg.hidden_gate_m
                marker_s += time.thread_time() - t1  # localising, too: counted in the tick
        if hidden and self._t_seen is not None:
            # the block's blob meets the hand's marker: the marker (nearer the eyes, on the wrist side
            # of the hand) hides part of the block and would pull its centre; the estimate is held
            self.stats.hidden_by_hand += 1
            self._status = "hidden"
            self._t_hidden = now_s
            self.stats.localise_s.append(marker_s)
        elif not (dl.found and dr.found):
            if DetectionStatus.NOT_FOUND in (dl.status, dr.status):
                self.stats.not_seen += 1
            else:
                self.stats.truncated += 1
            self._status = "not_seen"
        else:
            area = 0.5 * (dl.area_px + dr.area_px)
            med = float(np.median(self._areas)) if len(self._areas) >= cfg.area_min_count else None
            if med is not None and area < self.occlusion_ratio * med:
                self.stats.occluded += 1
                self._status = "not_seen"
            else:
                self._areas.append(area)
                t1 = time.thread_time()
                f = feature_vector(dl.box, dr.box, {n: joints_deg[n] for n in JOINT_NAMES})
                p, extra, sigma, radius = self.locate_with_sigma(f)
                if extra:
                    self.stats.extrapolated += 1
                    self._status = "extrapolation"
                else:
                    measurement = p
                    self._last_boxes = (dl, dr)
                    if not self.filter.update(p, t_image):
                        self.stats.gated += 1
                    elif sigma is not None and radius is not None:
                        self._sigmas.append(sigma)
                        self._radii.append(radius)
                    self.stats.used += 1
                    self._t_seen = now_s
                    self._status = "ok" if self.filter.steady else "unsteady"
                if self.reachability is not None:
                    self._prob = float(self.reachability.predict_proba(f[None, :])[0])
                # the marker's placement is part of this tick's localising
                self.stats.localise_s.append(time.thread_time() - t1 + marker_s)
        est = self.filter.estimate(now_s)
        self.last_frame = VisionFrame(now_s, left_img if self.keep_frames else None, dl, dr, measurement, est,
                                      ml, mr, marker_m)
        if self.on_frame is not None:
            self.on_frame(VisionFrame(now_s, left_img, dl, dr, measurement, est, ml, mr, marker_m))
        return True

    def _marker(self, ml: Any, mr: Any, joints_deg: Mapping[str, float], t_image_s: float) -> np.ndarray | None:
        """Place the hand marker seen whole in both eyes and feed the hand correction."""
        assert self.hand is not None
        self.stats.marker_seen += 1
        area = 0.5 * (ml.area_px + mr.area_px)
        med = float(np.median(self._marker_areas)) if len(self._marker_areas) >= self.config.area_min_count else None
        self._marker_areas.append(area)
        if med is not None and area < self.occlusion_ratio * med:
            return None  # partly hidden (by the block, as the hand goes under it): its centre is off
        f = feature_vector(ml.box, mr.box, {n: joints_deg[n] for n in JOINT_NAMES})
        p, extra = self.locate(f)
        if extra:
            return None
        if self.hand.update(p, t_image_s):
            self.stats.marker_used += 1
        return p

    def set_phase(self, phase: Any) -> None:
        """The reach's phase: while the hand is on its way (``SIDE``, ``VIA``, ``APPROACH``) a static estimate
        needs fewer looks, so pairs come every ``far_vision_period_s`` then."""
        self.phase = phase

    def poll(self, now_s: float, joints_deg: Mapping[str, float]) -> TargetEstimate:
        fresh = False
        self._joints.record(now_s, joints_deg)
        if self.hand is not None:
            self.hand.record(now_s, joints_deg)
        if self._ramp is not None:
            return self._relooking(now_s, joints_deg)
        far = self.phase is not None and getattr(self.phase, "name", "") in ("SIDE", "VIA", "APPROACH")
        period = self.far_vision_period_s if far else self.vision_period_s
        if self._t_last is None or now_s - self._t_last >= period - 1e-9:
            try:
                fresh = self._process(now_s, joints_deg)
            except DeviceError as exc:  # a camera timeout: try again next period
                log.info("vision: no stereo pair (%s)", exc)
            self._t_last = now_s
        dt = self._dt_last if self._t_prev_poll is None else max(now_s - self._t_prev_poll, 1e-6)
        self._t_prev_poll = now_s
        self._dt_last = dt
        if self.gaze is not None and self.head is not None:
            cmd = self.gaze.step(joints_deg, now_s, dt)
            if cmd is not None:
                self.head.move_direct(cmd)
        est = self.filter.estimate(now_s)
        reachable = None if self._prob is None else self._prob >= self.reach_threshold
        out_of_reach = self._prob is not None and self._prob < self.abort_threshold
        status = self._status
        if status == "ok" and est is None:
            status = "unsteady"
        if status == "hidden":
            # hidden by the robot's own hand: the last estimate stands (the object was there and the
            # hand is what moved), for a while
            held = est is not None and self._t_seen is not None and now_s - self._t_seen <= self.config.hidden_hold_s
            status = "ok" if held else "not_seen"
        elif status in ("not_seen", "extrapolation") and est is not None and self._t_seen is not None:
            # a recent good estimate stays usable for a moment (a dropped frame, a passing occlusion)
            if now_s - self._t_seen <= self.config.dropout_periods * self.vision_period_s:
                status = "ok"
        offset = self.hand.offset_m if self.hand is not None else None
        sigma = radius = None
        if self._sigmas:
            # the recent measurements' median: the calibrated sigma is mostly the model's own error at
            # this place and pose, which averaging the measurements of one look does not take out
            sigma = np.median(np.array(self._sigmas), axis=0)
            radius = float(np.median(np.array(self._radii)))
        return TargetEstimate(status, est, reachable, self._prob, fresh, now_s, out_of_reach, offset, sigma, radius,
                              self.look)


class _HeadRamp:
    """The gaze joints' set points from ``start`` to ``goal`` at ``speed_deg_s`` each (deg)."""

    def __init__(self, start: Mapping[str, float], goal: Mapping[str, float], speed_deg_s: float) -> None:
        self.setpoint = dict(start)
        self.goal = dict(goal)
        self.speed_deg_s = float(speed_deg_s)
        self.done_s: float | None = None

    def step(self, dt_s: float) -> dict[str, float] | None:
        """The next set points, or None once at the goal."""
        if all(abs(self.goal[n] - v) < 1e-9 for n, v in self.setpoint.items()):
            return None
        d = self.speed_deg_s * dt_s
        self.setpoint = {n: v + float(np.clip(self.goal[n] - v, -d, d)) for n, v in self.setpoint.items()}
        return dict(self.setpoint)

