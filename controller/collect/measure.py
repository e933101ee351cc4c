"""Taking one sample at a settled pose: encoders, a stereo pair after them, the placer, both detections.

A sample counts only when both robots stayed still across the grab, the placer holds its target,
the frames' skew and the encoders' age are within tolerance and both detections are whole.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from calibrationless.dataset.format import PLACER_TARGET_COLUMNS
from calibrationless.features import FEATURE_NAMES, JOINT_NAMES, TARGET_NAMES, feature_vector
from calibrationless.vision import Detection, DetectionStatus, Detector
from controller.collect.config import CollectConfig
from controller.collect.devices import CollectionDevices
from controller.motion import GuardedMotion, Sections
from controller.placement import ReferencePoint
from drivers.base import Clock, DeviceError, DeviceState, StaleReadingError

log = logging.getLogger(__name__)


class SampleRejected(Exception):
    """No sample at this pose; ``reason`` is one of the collection's rejection reasons."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class Grab:
    """What a sample is made of: the pair, its detections, the readings around it and their checks."""

    pair: Any
    left: Detection
    right: Detection
    joints_deg: dict[str, float]
    placer_deg: dict[str, float]
    # the checks, by their diagnostic column: skew_s, encoder_age_s, humanoid_motion_deg,
    # placer_motion_deg, placer_error_deg
    checks: dict[str, float]


class SampleGrabber:
    """Grabs and checks one sample (:meth:`grab`), raising :class:`SampleRejected` with the reason."""

    def __init__(self, cfg: CollectConfig, dev: CollectionDevices, motion: GuardedMotion, clock: Clock,
                 detector: Detector, max_skew_s: float, *, section: Sections, observer: Any | None = None) -> None:
        self.cfg, self.dev, self.motion, self.clock = cfg, dev, motion, clock
        self.detector = detector
        self.max_skew_s = max_skew_s
        self.section = section
        self.observer = observer
        self.h_names = motion.h_names
        self.p_names = motion.p_names

    def _fresh_positions(self, t_frame_s: float) -> dict[str, Any]:
        h1 = self.motion.positions()
        # a lost broadcast leaves a reading older than the frame: the robot is still, so a
        # reading a few milliseconds later stands for the frame's time
        for _ in range(self.cfg.fresh_reading_retries):
            if min(float(r.timestamp) for r in h1.values()) >= t_frame_s - 1e-9:
                break
            self.clock.sleep(self.cfg.fresh_reading_wait_s)
            h1 = self.motion.positions()
        return h1

    def grab(self, rp: ReferencePoint) -> Grab:
        cfg, dev, motion = self.cfg, self.dev, self.motion
        with self.section("bus"):
            try:
                if not dev.joints.motion_done():
                    raise SampleRejected("humanoid_moving")
                h0 = motion.positions()
            except StaleReadingError:
                raise SampleRejected("encoder_stale") from None
            # the placer's last reading (its arrival, or the previous sample) stands for "before"
            cache = motion.placer_cache
            p0 = dict(cache) if cache is not None else motion.placer_now()
            moving = bool(dev.placer.is_moving())
            if getattr(dev.placer, "state", None) is DeviceState.FAULT:
                raise DeviceError(f"placer in fault: {getattr(dev.placer, 'fault_reason', '')}")
            t_settled = self.clock.now()
        with self.section("rendering"):
            try:
                pair = dev.stereo.read_pair(timeout_s=cfg.camera_timeout_s, not_before_s=t_settled)
            except DeviceError as exc:
                log.info("no stereo pair: %s", exc)
                raise SampleRejected("camera_timeout") from None
        t_frame = float(pair.left.timestamp)
        with self.section("bus"):
            try:
                h1 = self._fresh_positions(t_frame)
            except StaleReadingError:
                raise SampleRejected("encoder_stale") from None
            p1 = motion.placer_now()
        h_motion = max(abs(float(h1[n].value) - float(h0[n].value)) for n in self.h_names)
        p_motion = max(abs(p1[n] - p0[n]) for n in self.p_names)
        p_err = max(abs(p1[n] - rp.motors_deg[n]) for n in self.p_names)
        enc_age = max(bracket_age(t_frame, float(h0[n].timestamp), float(h1[n].timestamp)) for n in self.h_names)
        skew = float(pair.skew_s)
        if h_motion > cfg.still_tolerance_deg:
            raise SampleRejected("humanoid_moving")
        if moving or p_motion > cfg.still_tolerance_deg:
            raise SampleRejected("placer_moving")
        if p_err > cfg.placer_tolerance_deg:
            raise SampleRejected("placer_not_at_target")
        if abs(skew) > self.max_skew_s:
            raise SampleRejected("stereo_skew")
        if enc_age > cfg.max_encoder_age_s:
            raise SampleRejected("encoder_age")
        with self.section("detection"):
            left = self.detector.detect(pair.left.image)
            right = self.detector.detect(pair.right.image)
        if self.observer is not None:
            self.observer.on_stereo(t_frame, {"left": pair.left.image, "right": pair.right.image},
                                    {"left": left, "right": right})
        for det, eye in ((left, "left"), (right, "right")):
            if det.status is DetectionStatus.NOT_FOUND:
                raise SampleRejected(f"not_found_{eye}")
            if det.status is DetectionStatus.TRUNCATED:
                raise SampleRejected(f"truncated_{eye}")
        joints = {n: float(h1[n].value) for n in self.h_names}
        checks = {"skew_s": skew, "encoder_age_s": enc_age, "humanoid_motion_deg": h_motion,
                  "placer_motion_deg": p_motion, "placer_error_deg": p_err}
        return Grab(pair, left, right, joints, p1, checks)


def sample_row(rp: ReferencePoint, attempt: int, session: int, g: Grab, target_root_m: np.ndarray,
               target_placer_m: np.ndarray) -> dict:
    """The ``samples.csv`` row of a grab: features, the target, and the diagnostic columns."""
    pair, left, right = g.pair, g.left, g.right
    feats = feature_vector(left.box, right.box, {j: g.joints_deg[j] for j in JOINT_NAMES})
    row: dict[str, Any] = {"rp_id": rp.rp_id, "t_s": float(pair.left.timestamp), "reachable": None}
    row.update(zip(FEATURE_NAMES, (float(v) for v in feats), strict=True))
    row.update(zip(TARGET_NAMES, (float(v) for v in target_root_m), strict=True))
    row.update({
        "pose_attempt": attempt,
        "session": session,
        "t_right_s": float(pair.right.timestamp),
        **g.checks,
        "placer_moving": 0,
        "target_vs_plan_m": float(np.linalg.norm(target_root_m - np.asarray(rp.position_root_m))),
        "left_area_px": float(left.area_px),
        "right_area_px": float(right.area_px),
    })
    row.update(zip(PLACER_TARGET_COLUMNS, (float(v) for v in target_placer_m), strict=True))
    return row


def bracket_age(t_frame_s: float, t_before_s: float, t_after_s: float) -> float:
    """How far a frame's exposure lies from a joint's readings: 0 when one reading came before it and
    one after (the frames arrive a transport latency after their exposure, and the robot is checked
    still between the two readings, so both are the joint at the exposure); else the nearer one."""
    if t_before_s - 1e-9 <= t_frame_s <= t_after_s + 1e-9:
        return 0.0
    return min(abs(t_frame_s - t_before_s), abs(t_frame_s - t_after_s))


__all__ = ["Grab", "SampleGrabber", "SampleRejected", "bracket_age", "sample_row"]
