"""What decides a reference-point collection: its configuration (stored in ``meta.json``) and its error.

Same configuration and seed, same dataset; every tolerance, timeout and rate is a named field
with its unit, and the guarded motion's settings are derived from them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from calibrationless.active import ActiveError, ActiveSettings
from controller.motion import MotionSettings
from controller.placement import COLLECT_PLACEMENTS, PlacementError, PoseSpec
from controller.safety import DEFAULT_SAFE_POSES
from drivers import description as kin


class CollectError(RuntimeError):
    """The collection cannot go on (bad configuration, a folder that cannot be resumed, no safe way)."""



def _tuple3(v) -> tuple[float, float, float] | None:
    return None if v is None else tuple(float(x) for x in v)  # type: ignore[return-value]


@dataclass(frozen=True)
class CollectConfig:
    """Everything that decides what a collection does (stored in ``meta.json``; same config and
    seed, same dataset)."""

    samples: int
    rps: int | None = None  # reference points; default ceil(samples / poses_per_rp)
    poses_per_rp: int = 10
    seed: int = 0
    placement: str = "coverage"
    workspace_min_m: tuple[float, float, float] | None = None  # default: the layout's block workspace
    workspace_max_m: tuple[float, float, float] | None = None
    pose: PoseSpec = field(default_factory=PoseSpec)
    arm_pose_deg: Mapping[str, float] | None = None  # joints no bus moves; default: the guard's safe arm pose
    control_rate_hz: float = 20.0
    speed_factor: float = 0.9  # trajectory limits: velocity x f, acceleration x f^2 (the servos keep up)
    margin_m: float = 0.03
    plan_clearance_m: float = 0.01
    low_margin_m: float = 0.01  # block-table and gripper-table margin (the workspace reaches near the table)
    brake_check_every: int = 4
    placer_every: int = 4  # the placer (a serial link) gets a set point every this many control ticks
    max_sleep_step_s: float = 0.025  # waits on the clock are cut into steps no longer than this
    max_skew_s: float | None = None  # default: the stereo camera's pairing limit
    max_encoder_age_s: float = 0.02
    still_tolerance_deg: float = 0.02
    settle_tolerance_deg: float = 0.1
    placer_tolerance_deg: float = 0.25
    settle_timeout_s: float = 6.0
    placer_timeout_s: float = 30.0
    camera_timeout_s: float = 1.0
    recover_timeout_s: float = 20.0
    attempts_per_sample: float = 3.0  # an RP is given up after quota * this + 2 attempts
    spare_rps: int | None = None  # extra RPs used when some are given up; default max(2, rps // 10)
    meta_every: int = 20  # progress written to meta.json every this many attempts (and per RP)
    fresh_reading_retries: int = 3  # waits for joint readings newer than the stereo frame
    fresh_reading_wait_s: float = 0.005
    scaling_margin_m: float = 0.05  # the stored target scaling: the RP workspace plus this on every side
    active: ActiveSettings = field(default_factory=ActiveSettings)  # placement "active": how it chooses

    def resolved_rps(self) -> int:
        return int(self.rps) if self.rps is not None else max(1, math.ceil(self.samples / self.poses_per_rp))

    def resolved_spares(self) -> int:
        return int(self.spare_rps) if self.spare_rps is not None else max(2, self.resolved_rps() // 10)

    def arm_pose(self) -> dict[str, float]:
        if self.arm_pose_deg is not None:
            return {k: float(v) for k, v in self.arm_pose_deg.items()}
        return {n: float(DEFAULT_SAFE_POSES.humanoid_deg[n]) for n in kin.ARM_JOINT_NAMES}

    def motion_settings(self) -> MotionSettings:
        """The guarded motion's settings for this collection (its tolerances and timeouts)."""
        return MotionSettings(
            brake_check_every=self.brake_check_every, placer_every=self.placer_every,
            still_tolerance_deg=self.still_tolerance_deg, settle_tolerance_deg=self.settle_tolerance_deg,
            settle_timeout_s=self.settle_timeout_s, placer_timeout_s=self.placer_timeout_s,
            recover_timeout_s=self.recover_timeout_s,
        )

    def validate(self) -> None:
        def bad(msg: str) -> CollectError:
            return CollectError(f"collect config: {msg}")

        if not isinstance(self.samples, int) or self.samples < 1:
            raise bad(f"samples must be an integer >= 1 (got {self.samples!r})")
        if self.rps is not None and (not isinstance(self.rps, int) or self.rps < 1):
            raise bad(f"rps must be an integer >= 1 (got {self.rps!r})")
        if self.resolved_rps() > self.samples:
            raise bad(f"rps ({self.resolved_rps()}) must not exceed samples ({self.samples})")
        if self.poses_per_rp < 1:
            raise bad("poses_per_rp must be >= 1")
        if self.placement not in COLLECT_PLACEMENTS:
            raise bad(f"placement must be one of {', '.join(COLLECT_PLACEMENTS)} (got {self.placement!r})")
        try:
            self.active.validate()
        except ActiveError as exc:
            raise bad(str(exc)) from None
        for name in ("control_rate_hz", "speed_factor", "max_encoder_age_s", "still_tolerance_deg",
                     "settle_tolerance_deg", "placer_tolerance_deg", "settle_timeout_s", "placer_timeout_s",
                     "camera_timeout_s", "recover_timeout_s", "attempts_per_sample", "max_sleep_step_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise bad(f"{name} must be a finite number > 0 (got {v!r})")
        for name in ("margin_m", "plan_clearance_m", "low_margin_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise bad(f"{name} must be >= 0 (got {v!r})")
        if self.max_skew_s is not None and not self.max_skew_s > 0:
            raise bad(f"max_skew_s must be > 0 (got {self.max_skew_s!r})")
        if self.brake_check_every < 1 or self.meta_every < 1 or self.placer_every < 1:
            raise bad("brake_check_every, placer_every and meta_every must be >= 1")
        if self.fresh_reading_retries < 0 or not self.fresh_reading_wait_s > 0 or not self.scaling_margin_m >= 0:
            raise bad("fresh_reading_retries must be >= 0, fresh_reading_wait_s > 0 and scaling_margin_m >= 0")
        if self.spare_rps is not None and self.spare_rps < 0:
            raise bad("spare_rps must be >= 0")
        for name in self.arm_pose():
            if name not in kin.HUMANOID_JOINT_NAMES:
                raise bad(f"arm_pose_deg names an unknown joint {name!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pose"] = self.pose.to_dict()
        d["arm_pose_deg"] = None if self.arm_pose_deg is None else dict(self.arm_pose_deg)
        for k in ("workspace_min_m", "workspace_max_m"):
            d[k] = None if d[k] is None else list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CollectConfig:
        kw = dict(d)
        try:
            kw["pose"] = PoseSpec.from_dict(kw.get("pose", {}))
            kw["active"] = ActiveSettings.from_dict(kw.get("active"))
            for k in ("workspace_min_m", "workspace_max_m"):
                kw[k] = _tuple3(kw.get(k))
            cfg = cls(**kw)
        except (TypeError, PlacementError, ActiveError) as exc:
            raise CollectError(f"collect config: {exc}") from None
        cfg.validate()
        return cfg
