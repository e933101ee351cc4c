"""The automated reference-point collection loop: the placer shows the block, the humanoid looks.

For each reference point (RP, planned by :mod:`controller.placement`), the placer moves the block
there and the humanoid then looks at it from several random poses. Every move of either robot is a
ruckig trajectory (:mod:`controller.trajectory`) planned from the measured positions, checked by the
collision guard along its whole length before it starts (:mod:`controller.safety`), and streamed to
the joint drivers as set points at the control rate with a :class:`~controller.safety.BrakingWatch`
watching; when the guard stops a move, both robots brake, retreat to their safe poses and the loop
plans again ("collisions avoided").

At each settled pose the loop reads the encoders (joint buses), grabs a stereo pair taken after the
robots settled, detects the block in both images, reads the placer's motors (serial) and turns them
into the target in the humanoid's root frame through the configured placer base and the nominal
Katana kinematics. A sample is stored only when both detections are whole, both robots are still
(joints report motion done and the encoders did not change across the grab; the placer holds its
target), the stereo skew and the encoder age are within tolerance; every other outcome is counted
by its reason.

The loop talks ONLY to the drivers of a workcell (:class:`CollectionDevices`: joint buses, placer,
stereo camera, clock, limits, base transform); it never sees a simulated world. The dataset is
written with :class:`calibrationless.dataset.DatasetWriter` (one whole row per sample, flushed):
``meta.json`` holds the reference-point plan and the progress (which RP and pose attempt come
next), so a killed collection resumes where it stopped, losing at most the sample in flight and
never storing one twice. Pose proposals are counter-based (they depend only on the seed, the RP and
the attempt), so a resumed run proposes what an uninterrupted one would have.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.dataset import DatasetWriter
from calibrationless.dataset.format import PLACER_TARGET_COLUMNS, DatasetError
from calibrationless.dataset.images import ImageCodec, ImageStoreWriter, has_images
from calibrationless.features import FEATURE_NAMES, JOINT_NAMES, TARGET_NAMES, ScalingLimits, feature_vector
from calibrationless.vision import Detection, DetectionStatus, Detector, RedBlockDetector
from controller.kinematics import CollisionModel, PlacerKinematics
from controller.observe import ControllerObserver
from controller.placement import (
    PLACEMENTS,
    GazeSolver,
    PlacementError,
    PoseSampler,
    PoseSpec,
    ReferencePoint,
    ReferencePointPlanner,
    Workspace,
)
from controller.safety import DEFAULT_SAFE_POSES, BrakingWatch, CollisionGuard, GuardError, GuardStatus
from controller.trajectory import (
    MotionLimits,
    MoveRequest,
    PlannedMove,
    RunResult,
    Setpoint,
    TrajectoryError,
    TrajectoryRunner,
    plan_stops,
    plan_synchronised,
)
from drivers import kinematics as kin
from drivers.base import Clock, DeviceError, DeviceState, StaleReadingError

log = logging.getLogger(__name__)

COLLECTION_KIND = "rp-collection"
# Diagnostic columns of samples.csv (floats), after the core columns.
DIAGNOSTIC_COLUMNS: tuple[str, ...] = (
    "pose_attempt",  # attempt index at this RP (the resume key, with rp_id)
    "session",  # 0 for the first run, +1 per resume (t_s restarts with each session's clock)
    "t_right_s",  # right frame timestamp (t_s is the left one)
    "skew_s",  # right - left frame timestamp
    "encoder_age_s",  # largest time from the frame's exposure to the readings around it (0: between them)
    "humanoid_motion_deg",  # largest encoder change across the grab
    "placer_motion_deg",  # largest placer motor change across the grab
    "placer_moving",  # 1 if the placer reported a moving motor at the sample (never stored: 0)
    "placer_error_deg",  # largest |measured - planned| placer motor angle
    "target_vs_plan_m",  # distance between the stored target and the planned RP position
    "left_area_px",
    "right_area_px",
    # the stored target in the placer's own base frame (from its encoders, nominal kinematics; the
    # root-frame target is this through the registration in meta.json)
    *PLACER_TARGET_COLUMNS,
)
REJECTION_REASONS: tuple[str, ...] = (
    "no_view_pose",  # no pose found that sees the RP (nominal model)
    "guard_rejected",  # the planned move failed the collision check before starting
    "guard_stop",  # the guard stopped the move and the re-planned one could not finish
    "plan_error",  # ruckig refused the move
    "device_fault",  # a driver failed during the attempt (recovered afterwards)
    "settle_timeout",  # the robots did not settle at the target in time
    "humanoid_moving",  # motion not done, or the encoders changed across the grab
    "placer_moving",  # the placer reported motion or changed across the grab
    "placer_not_at_target",  # the placer is still but not where the RP needs it
    "encoder_stale",  # a joint reading too old to use
    "encoder_age",  # encoder readings too far in time from the frames
    "stereo_skew",  # left and right frames too far apart
    "camera_timeout",  # no stereo pair in time
    "not_found_left",
    "not_found_right",
    "truncated_left",
    "truncated_right",
)
TIME_KEYS = ("moving", "rendering", "bus", "detection", "planning", "io")
_STALE_RETRIES = 10  # 5 ms waits for a fresh joint reading before a stale one counts as a fault
_FRESH_RETRIES = 3  # 5 ms waits for joint readings newer than the stereo frame


class CollectError(RuntimeError):
    """The collection cannot go on (bad configuration, a folder that cannot be resumed, no safe way)."""


# --------------------------------------------------------------------------------------------------
# configuration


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

    def resolved_rps(self) -> int:
        return int(self.rps) if self.rps is not None else max(1, math.ceil(self.samples / self.poses_per_rp))

    def resolved_spares(self) -> int:
        return int(self.spare_rps) if self.spare_rps is not None else max(2, self.resolved_rps() // 10)

    def arm_pose(self) -> dict[str, float]:
        if self.arm_pose_deg is not None:
            return {k: float(v) for k, v in self.arm_pose_deg.items()}
        return {n: float(DEFAULT_SAFE_POSES.humanoid_deg[n]) for n in kin.ARM_JOINT_NAMES}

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
        if self.placement not in PLACEMENTS:
            raise bad(f"placement must be one of {', '.join(PLACEMENTS)} (got {self.placement!r})")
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
            for k in ("workspace_min_m", "workspace_max_m"):
                kw[k] = _tuple3(kw.get(k))
            cfg = cls(**kw)
        except (TypeError, PlacementError) as exc:
            raise CollectError(f"collect config: {exc}") from None
        cfg.validate()
        return cfg


class SteppedClock:
    """A view of a clock whose ``sleep`` waits in steps of at most ``max_step_s``.

    On a lockstep simulated clock every ``sleep`` is one cycle of every device emulator: a 50 ms
    sleep would be a single CAN broadcast after 50 ms (the stale limit), so waits are cut into
    steps as short as a real board's broadcast period allows readings to be. On a real clock it
    only costs a few more wake-ups.
    """

    def __init__(self, clock: Clock, max_step_s: float) -> None:
        self.clock = clock
        self.max_step_s = float(max_step_s)

    def now(self) -> float:
        return self.clock.now()

    def sleep(self, dt_s: float) -> None:
        remaining = float(dt_s)
        while remaining > 1e-12:
            step = min(self.max_step_s, remaining)
            self.clock.sleep(step)
            remaining -= step


# --------------------------------------------------------------------------------------------------
# what the loop may use of a workcell


@dataclass
class CollectionDevices:
    """The drivers and configuration the loop uses: nothing else of a workcell (no simulated host).

    ``joints``: the humanoid's joints (``positions``, ``move_to``, ``motion_done``, ``stop``,
    ``joint_names``); ``buses``: the same joints per bus (for streaming set points without a
    read-back); ``placer``: a :class:`drivers.katana.PlacerArm`; ``stereo``: a
    :class:`drivers.camera.StereoCamera`; ``limits``: the profile's joint limits.
    """

    clock: Clock
    joints: Any
    buses: Mapping[str, Any]
    placer: Any
    stereo: Any
    limits: Mapping[str, Any]
    root_T_placer_base: np.ndarray
    model: str
    placer_model: str
    profile_name: str
    image_size_px: tuple[int, int] = (640, 480)

    @classmethod
    def from_workcell(cls, wc: Any) -> CollectionDevices:
        if wc.placer is None:
            raise CollectError(f"profile {wc.profile.name!r} has no [placer]: a collection needs one")
        if wc.stereo is None:
            raise CollectError(f"profile {wc.profile.name!r} has no [stereo] camera pair")
        size = (640, 480)
        fmt = getattr(wc, "granted_formats", {}).get(getattr(wc.profile.stereo, "left", "left"))
        if fmt is not None:
            size = (int(fmt.width_px), int(fmt.height_px))
        return cls(
            clock=wc.clock,
            joints=wc.humanoid.joints,
            buses=dict(wc.humanoid.buses),
            placer=wc.placer,
            stereo=wc.stereo,
            limits=dict(wc.limits),
            root_T_placer_base=np.asarray(wc.root_T_placer_base, dtype=float).copy(),
            model=wc.model,
            placer_model=wc.placer_model,
            profile_name=wc.profile.name,
            image_size_px=size,
        )

    def devices(self) -> list[Any]:
        return [*self.buses.values(), self.placer]


def collection_scaling(limits: Mapping[str, Any], workspace: Workspace, image_size_px: tuple[int, int],
                       name: str, target_margin_m: float = 0.05) -> ScalingLimits:
    """Fixed scaling limits for collected data: the image size, the profile's joint limits, and the
    reference-point workspace plus a margin (the paper's Table I, for this robot)."""
    w, h = image_size_px
    img = (w, h, w, h, w, h)
    fmin, fmax = [], []
    for j in JOINT_NAMES:
        lim = limits.get(j)
        lo, hi = (lim.min_deg, lim.max_deg) if lim is not None else kin.HUMANOID_JOINT_LIMITS_DEG[j]
        fmin.append(float(lo))
        fmax.append(float(hi))
    return ScalingLimits(
        name=name,
        feature_min=(0.0,) * 12 + tuple(fmin),
        feature_max=tuple(float(v) for v in img * 2) + tuple(fmax),
        target_min_m=tuple(v - target_margin_m for v in workspace.min_m),  # type: ignore[arg-type]
        target_max_m=tuple(v + target_margin_m for v in workspace.max_m),  # type: ignore[arg-type]
    )


# --------------------------------------------------------------------------------------------------
# bookkeeping


@dataclass
class CollectCounts:
    attempts: int = 0
    accepted: int = 0
    moves: int = 0  # trajectory runs started (moves of either robot, brakes and retreats excluded)
    placer_moves: int = 0
    plans_checked: int = 0
    plans_rejected: int = 0
    collisions_avoided: int = 0  # runs the guard stopped (brake + retreat + re-plan)
    retreats: int = 0
    device_faults: int = 0
    recoveries: int = 0
    rps_given_up: int = 0
    resumes: int = 0
    brake_check_errors: int = 0  # look-ahead brakes ruckig could not plan (the tick's distances were clear)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CollectCounts:
        return cls(**{k: int(v) for k, v in d.items() if k in cls.__dataclass_fields__})


@dataclass
class CollectReport:
    """What a collection did (also written, summarised, to ``meta.json``)."""

    folder: Path
    samples: int  # rows stored in the folder
    new_samples: int  # stored by this run
    samples_target: int
    reference_points: int  # RPs with at least one stored sample
    counts: CollectCounts
    rejections: dict[str, int]
    time_split_s: dict[str, float]  # wall time of this run per section
    wall_s: float  # this run
    clock_s: float  # collecting-clock time of this run
    complete: bool
    resumed: bool
    guard_rejected_share: float = 0.0
    clock_split_s: dict[str, float] = field(default_factory=dict)  # collecting-clock time per section

    @property
    def acceptance(self) -> float:
        return self.counts.accepted / self.counts.attempts if self.counts.attempts else 0.0


class _Timer:
    """Wall time (and collecting-clock time) per section; nested sections charge the innermost."""

    def __init__(self, initial: Mapping[str, float] | None = None, clock: Clock | None = None) -> None:
        self.total: dict[str, float] = dict.fromkeys(TIME_KEYS, 0.0)
        self.run: dict[str, float] = dict.fromkeys(TIME_KEYS, 0.0)
        self.clock_run: dict[str, float] = dict.fromkeys(TIME_KEYS, 0.0)
        for k, v in (initial or {}).items():
            self.total[k] = self.total.get(k, 0.0) + float(v)
        self.clock = clock
        self._stack: list[str] = []

    @contextmanager
    def __call__(self, key: str) -> Iterator[None]:
        t0 = time.perf_counter()
        c0 = self.clock.now() if self.clock is not None else 0.0
        outer = self._stack[-1] if self._stack else None
        self._stack.append(key)
        try:
            yield
        finally:
            self._stack.pop()
            dt = time.perf_counter() - t0
            dc = (self.clock.now() - c0) if self.clock is not None else 0.0
            self.total[key] += dt
            self.run[key] += dt
            self.clock_run[key] += dc
            if outer is not None:
                self.total[outer] -= dt
                self.run[outer] -= dt
                self.clock_run[outer] -= dc


@dataclass
class _Progress:
    rp_index: int = 0
    attempt: int = 0
    accepted_at_rp: int = 0
    carry: int = 0  # samples still owed by RPs given up, taken over by the next ones

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Sample:
    """An accepted sample (what the row holds), passed to ``on_sample`` callbacks."""

    rp: ReferencePoint
    attempt: int
    row: dict
    target_root_m: np.ndarray
    placer_motors_deg: dict[str, float]
    joints_deg: dict[str, float]


class MoveRefused(Exception):
    """A move that did not happen or did not finish; ``reason`` is one of ``REJECTION_REASONS``."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


# --------------------------------------------------------------------------------------------------
# the loop


class Collector:
    """Runs (or resumes) a collection into a dataset folder. See the module docstring.

    ``meta`` adds fields to ``meta.json`` (device profile details, robot instance, ...);
    ``progress(report)`` is called after every attempt; ``on_sample(sample)`` after every stored
    sample (e.g. to score it against a ground truth the loop does not have).
    """

    def __init__(
        self,
        devices: CollectionDevices,
        config: CollectConfig | None,
        folder: str | Path,
        *,
        resume: bool = False,
        meta: Mapping[str, Any] | None = None,
        detector: Detector | None = None,
        progress: Callable[[CollectReport], None] | None = None,
        on_sample: Callable[[Sample], None] | None = None,
        keep_images: ImageCodec | None = None,
        observer: ControllerObserver | None = None,
    ) -> None:
        self.dev = devices
        self.observer = observer
        self.keep_images = keep_images
        self.images: ImageStoreWriter | None = None
        self.folder = Path(folder)
        self.resume = resume
        self.extra_meta = dict(meta or {})
        self.detector: Detector = detector or RedBlockDetector()
        self.progress_cb = progress
        self.on_sample = on_sample
        if resume:
            config = self._config_from_folder(config)
        if config is None:
            raise CollectError("collect: a configuration is needed (except to resume)")
        config.validate()
        self.cfg = config
        self._setup()

    # ------------------------------------------------------------------ setup

    def _config_from_folder(self, given: CollectConfig | None) -> CollectConfig:
        import json

        meta_path = self.folder / "meta.json"
        if not (self.folder / "samples.csv").is_file() or not meta_path.is_file():
            raise CollectError(f"{self.folder}: nothing to resume (samples.csv and meta.json needed)")
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise CollectError(f"{meta_path}: cannot resume ({exc})") from None
        coll = meta.get("collection") if isinstance(meta, dict) else None
        if not isinstance(meta, dict) or meta.get("kind") != COLLECTION_KIND or not isinstance(coll, dict) \
                or "config" not in coll:
            raise CollectError(f"{meta_path}: not a reference-point collection (no collection plan to resume)")
        cfg = CollectConfig.from_dict(coll["config"])
        if given is not None and given.to_dict() != cfg.to_dict():
            log.warning("resuming with the configuration stored in %s (the one given differs)", meta_path)
        return cfg

    def _setup(self) -> None:
        cfg, dev = self.cfg, self.dev
        self.h_names: tuple[str, ...] = tuple(dev.joints.joint_names)
        self.p_names: tuple[str, ...] = kin.KATANA_MOTOR_NAMES
        try:
            full_h = MotionLimits.from_profile(dev.limits, self.h_names)
            full_p = MotionLimits.from_profile(dev.limits, self.p_names)
        except TrajectoryError as exc:
            raise CollectError(f"profile {dev.profile_name!r}: {exc}") from None
        self.h_limits = full_h.scaled(cfg.speed_factor)
        self.p_limits = full_p.scaled(cfg.speed_factor)
        self.h_vmax = full_h.max_velocity_deg_s.copy()
        self.p_vmax = full_p.max_velocity_deg_s.copy()
        max_speed = getattr(dev.placer, "max_speed_deg_s", None)
        if callable(max_speed):
            self.p_vmax = np.minimum(self.p_vmax, [max_speed(n) for n in self.p_names])
        # The arm stays at its configured pose: held by its bus if it has one, else given to the guard.
        self.arm_pose = cfg.arm_pose()
        self.fixed_deg = {n: v for n, v in self.arm_pose.items() if n not in self.h_names}
        missing = [n for n in kin.HUMANOID_JOINT_NAMES
                   if n not in self.h_names and n not in self.fixed_deg and not n.startswith("eyes_")]
        if missing:
            raise CollectError(f"no bus moves joint(s) {', '.join(missing)} and the config gives no fixed pose "
                               f"for them")
        try:
            model = CollisionModel.for_profile(dev)
        except ValueError as exc:
            raise CollectError(str(exc)) from None
        low = cfg.low_margin_m
        self.guard = CollisionGuard(model, margin_m=cfg.margin_m, plan_clearance_m=cfg.plan_clearance_m,
                                    pair_margins={("block", "table"): low, ("placer_gripper", "table"): low},
                                    fixed_humanoid_deg=self.fixed_deg)
        self.clock = SteppedClock(dev.clock, cfg.max_sleep_step_s)
        self.runner = TrajectoryRunner(self.clock, cfg.control_rate_hz)
        self.pk = PlacerKinematics(kin.NOMINAL_KATANA, dev.root_T_placer_base)
        limits_deg = {n: (float(dev.limits[n].min_deg), float(dev.limits[n].max_deg))
                      for n in self.h_names if n in dev.limits}
        self.gaze = GazeSolver(limits_deg=limits_deg)
        lo = cfg.workspace_min_m or kin.NOMINAL_LAYOUT.block_workspace_min_m
        hi = cfg.workspace_max_m or kin.NOMINAL_LAYOUT.block_workspace_max_m
        try:
            self.workspace = Workspace(tuple(lo), tuple(hi))  # type: ignore[arg-type]
            self.poses = PoseSampler(cfg.pose, self.h_names, limits_deg, self.gaze, self.arm_pose, seed=cfg.seed)
        except PlacementError as exc:
            raise CollectError(str(exc)) from None
        self.max_skew_s = cfg.max_skew_s if cfg.max_skew_s is not None else float(
            getattr(dev.stereo, "max_skew_s", 0.005))
        self.safe_head = {n: float(v) for n, v in {**DEFAULT_SAFE_POSES.humanoid_deg, **self.arm_pose}.items()
                          if n in self.h_names}
        self.counts = CollectCounts()
        self.rejections: Counter[str] = Counter()
        self._timer = _Timer(clock=dev.clock)
        self.session = 0
        self._p_cache: dict[str, float] | None = None
        self._placer_at: str | None = None  # the RP the placer holds the block at (None: unknown)
        self._placer_target: dict[str, float] | None = None
        self._retreated = False
        self._stream_kwargs = {part: _accepts_verify(bus) for part, bus in dev.buses.items()}
        self._tour_key: tuple[int, int] | None = None
        self._tour: list[int] = []
        self._target_placer = np.zeros(3)  # the sample in flight's target in the placer frame

    # ------------------------------------------------------------------ public

    def run(self) -> CollectReport:
        """Collect until ``samples`` rows are stored (or every RP is used up)."""
        wall0 = time.perf_counter()
        clock0 = self.dev.clock.now()
        self._timer = _Timer(clock=self.dev.clock)
        self._ensure_active()
        writer, plan_rps, quotas, prog = self._open_folder()
        self.writer, self.plan, self.quotas = writer, plan_rps, quotas
        stored0 = writer.rows
        try:
            self.images = self._open_images(writer)
            if writer.rows < self.cfg.samples:
                self._start_pose()
            self._collect(prog)
        finally:
            report = self._report(stored0, wall0, clock0, writer.rows >= self.cfg.samples)
            try:
                self._write_meta(prog, report)
            finally:
                writer.close()
                if self.images is not None:
                    self.images.close()
        return report

    def _open_images(self, writer: DatasetWriter) -> ImageStoreWriter | None:
        """The image store beside the samples: resumed (kept consistent with the CSV) whenever the
        folder has one, created when ``keep_images`` asks for one."""
        try:
            if has_images(self.folder):
                if self.keep_images is None:
                    log.info("%s keeps images: the resumed collection keeps them too", self.folder)
                return ImageStoreWriter.resume(self.folder, writer.next_sample_id)
            if self.keep_images is not None:
                if writer.rows:
                    log.warning("%s: images kept from sample %d on (the earlier ones have none)", self.folder,
                                writer.next_sample_id)
                return ImageStoreWriter.create(self.folder, self.keep_images)
        except DatasetError as exc:
            raise CollectError(str(exc)) from None
        return None

    # ------------------------------------------------------------------ the folder

    def _base_meta(self, plan_rps: list[ReferencePoint], quotas: list[int]) -> dict:
        cfg, dev = self.cfg, self.dev
        scaling = collection_scaling(dev.limits, self.workspace, dev.image_size_px, name=f"{dev.profile_name}-collect")
        return {
            "kind": COLLECTION_KIND,
            "frame": "root",
            "units": {"targets": "m", "features_px": "px", "features_deg": "deg", "t_s": "s (collecting clock)",
                      "skew_s": "s", "encoder_age_s": "s", "humanoid_motion_deg": "deg", "placer_motion_deg": "deg",
                      "placer_error_deg": "deg", "target_vs_plan_m": "m", "left_area_px": "px^2",
                      "right_area_px": "px^2"},
            "frames": {"targets": "humanoid root (iCub root = CSWorld): x backward, y right, z up",
                       "target_from": "placer motors (serial) through nominal Katana FK and root_T_placer_base",
                       "root_T_placer_base": np.asarray(dev.root_T_placer_base).tolist()},
            "label_frame": "root",
            "registration": {"method": "profile", "source": "root_T_placer_base of the devices",
                             "root_T_placer_base": np.asarray(dev.root_T_placer_base).tolist()},
            "scaling": scaling.to_dict(),
            "seed": cfg.seed,
            "software_version": _software_version(),
            "device_profile": {"name": dev.profile_name, "model": dev.model, "placer_model": dev.placer_model,
                               "limits": {n: _limit_dict(v) for n, v in dev.limits.items()}},
            "tolerances": {"max_skew_s": self.max_skew_s, "max_encoder_age_s": cfg.max_encoder_age_s,
                           "still_tolerance_deg": cfg.still_tolerance_deg,
                           "placer_tolerance_deg": cfg.placer_tolerance_deg},
            **self.extra_meta,
            "collection": {
                "config": cfg.to_dict(),
                "plan": [rp.to_dict() for rp in plan_rps],
                "quotas": list(quotas),
                "workspace": self.workspace.to_dict(),
                "progress": _Progress().to_dict(),
                "status": "running",
            },
            "rejections": {},
            "counts": CollectCounts().to_dict(),
            "time_split_s": dict.fromkeys(TIME_KEYS, 0.0),
        }

    def _open_folder(self) -> tuple[DatasetWriter, list[ReferencePoint], list[int], _Progress]:
        if not self.resume:
            plan_rps, quotas = self._plan()
            try:
                writer = DatasetWriter.create(self.folder, self._base_meta(plan_rps, quotas), DIAGNOSTIC_COLUMNS)
            except DatasetError as exc:
                raise CollectError(str(exc)) from None
            self.session = 0
            return writer, plan_rps, quotas, _Progress()
        try:
            writer = DatasetWriter.resume(self.folder)
        except DatasetError as exc:
            raise CollectError(str(exc)) from None
        meta = writer.meta
        coll = meta["collection"]
        try:
            plan_rps = [ReferencePoint.from_dict(d) for d in coll["plan"]]
            quotas = [int(q) for q in coll["quotas"]]
            prog = _Progress(**{k: int(v) for k, v in coll.get("progress", {}).items()})
        except (KeyError, TypeError, ValueError, PlacementError) as exc:
            writer.close()
            raise CollectError(f"{self.folder / 'meta.json'}: collection plan is damaged ({exc})") from None
        missing = [c for c in DIAGNOSTIC_COLUMNS if c not in writer.header]
        if missing:
            writer.close()
            raise CollectError(f"{self.folder / 'samples.csv'}: not written by this collection loop "
                               f"(no columns {missing})")
        self.counts = CollectCounts.from_dict(meta.get("counts", {}))
        self.counts.resumes += 1
        self.rejections = Counter({k: int(v) for k, v in meta.get("rejections", {}).items()})
        self._timer = _Timer(meta.get("time_split_s"), clock=self.dev.clock)
        rows = _read_rows(self.folder, writer.header)
        self.session = max([int(coll.get("session", 0))] + [int(float(r["session"])) for r in rows]) + 1
        self.counts.accepted = len(rows)
        # rows written after the last progress update advance the progress
        at_rp = [r for r in rows if int(r["rp_id"]) == plan_rps[min(prog.rp_index, len(plan_rps) - 1)].rp_id]
        if prog.rp_index < len(plan_rps) and at_rp:
            prog.accepted_at_rp = len(at_rp)
            prog.attempt = max(prog.attempt, max(int(float(r["pose_attempt"])) for r in at_rp) + 1)
        log.info("resuming %s: %d samples stored, at RP %d attempt %d", self.folder, len(rows), prog.rp_index,
                 prog.attempt)
        return writer, plan_rps, quotas, prog

    def _plan(self) -> tuple[list[ReferencePoint], list[int]]:
        cfg = self.cfg
        k = cfg.resolved_rps()
        spares = cfg.resolved_spares()
        planner = ReferencePointPlanner(
            self.dev.root_T_placer_base, self.guard, self.workspace, self.gaze,
            neutral_pose_deg={**self.arm_pose, **self.safe_head},
            motor_limits_deg={n: (float(self.dev.limits[n].min_deg), float(self.dev.limits[n].max_deg))
                              for n in self.p_names},
            image_margin_px=cfg.pose.image_margin_px,
        )
        try:
            start: dict[str, float] | None = self._placer_now()
        except DeviceError:
            start = None
        try:
            rps, _ = planner.plan(k + spares, cfg.placement, cfg.seed, start_motors_deg=start,
                                  speeds_deg_s=dict(zip(self.p_names, self.p_vmax, strict=True)))
        except PlacementError as exc:
            raise CollectError(str(exc)) from None
        # the spares are the ones farthest down the tour; quotas spread the samples over the first k
        base, extra = divmod(cfg.samples, k)
        quotas = [base + (1 if i < extra else 0) for i in range(k)] + [0] * spares
        return rps, quotas

    def _write_meta(self, prog: _Progress, report: CollectReport | None = None) -> None:
        coll = dict(self.writer.meta["collection"])
        coll["progress"] = prog.to_dict()
        coll["session"] = self.session
        if report is not None:
            coll["status"] = "complete" if report.complete else "stopped"
        with self._timer("io"):
            self.writer.update_meta(
                collection=coll,
                rejections=dict(sorted(self.rejections.items())),
                counts=self.counts.to_dict(),
                time_split_s={k: round(v, 6) for k, v in self._timer.total.items()},
                samples=self.writer.rows,
            )

    def _report(self, stored0: int, wall0: float, clock0: float, complete: bool) -> CollectReport:
        rows = _read_rows(self.folder, self.writer.header) if self.writer.rows else []
        share = self.counts.plans_rejected / self.counts.plans_checked if self.counts.plans_checked else 0.0
        return CollectReport(
            folder=self.folder,
            samples=self.writer.rows,
            new_samples=self.writer.rows - stored0,
            samples_target=self.cfg.samples,
            reference_points=len({int(r["rp_id"]) for r in rows}),
            counts=CollectCounts(**self.counts.to_dict()),
            rejections=dict(sorted(self.rejections.items())),
            time_split_s=dict(self._timer.run),
            wall_s=time.perf_counter() - wall0,
            clock_s=self.dev.clock.now() - clock0,
            complete=complete,
            resumed=self.resume,
            guard_rejected_share=share,
            clock_split_s=dict(self._timer.clock_run),
        )

    # ------------------------------------------------------------------ the main loop

    def _collect(self, prog: _Progress) -> None:
        cfg = self.cfg
        while prog.rp_index < len(self.plan) and self.writer.rows < cfg.samples:
            rp = self.plan[prog.rp_index]
            quota = self.quotas[prog.rp_index] + prog.carry
            quota = min(quota, cfg.samples - self.writer.rows + prog.accepted_at_rp)
            max_attempts = int(math.ceil(quota * cfg.attempts_per_sample)) + 2
            self._write_meta(prog)
            while prog.accepted_at_rp < quota and prog.attempt < max_attempts and self.writer.rows < cfg.samples:
                accepted = self._attempt(rp, prog.attempt, quota)
                prog.attempt += 1
                self.counts.attempts += 1
                if accepted:
                    prog.accepted_at_rp += 1
                    self.counts.accepted += 1
                if prog.attempt % cfg.meta_every == 0:
                    self._write_meta(prog)
                if self.progress_cb is not None:
                    self.progress_cb(self._snapshot())
            owed = max(0, quota - prog.accepted_at_rp)
            if owed:
                self.counts.rps_given_up += 1
                log.warning("RP %d given up after %d attempts (%d of %d samples)", rp.rp_id, prog.attempt,
                            prog.accepted_at_rp, quota)
            prog.carry = owed if self.writer.rows < cfg.samples else 0
            prog.rp_index += 1
            prog.attempt = 0
            prog.accepted_at_rp = 0
        self._write_meta(prog)

    def _start_pose(self) -> None:
        """Bring the humanoid to its safe pose (arm out of the workspace) before the first RP: the
        placer holds, or parks first if the guard wants the way clear."""
        try:
            self.move(self.safe_head, None)
            return
        except MoveRefused as exc:
            log.info("start pose with the placer where it is: %s; parking it first", exc.reason)
        try:
            self.move(None, dict(kin.KATANA_PARK_DEG))
            self.move(self.safe_head, None)
        except MoveRefused as exc:
            raise CollectError(f"cannot reach the start poses safely ({exc.reason})") from None

    def _snapshot(self) -> CollectReport:
        share = self.counts.plans_rejected / self.counts.plans_checked if self.counts.plans_checked else 0.0
        return CollectReport(self.folder, self.writer.rows, 0, self.cfg.samples, 0, self.counts,
                             dict(self.rejections), dict(self._timer.run), 0.0, 0.0, False, self.resume, share)

    def _reject(self, reason: str) -> bool:
        self.rejections[reason] += 1
        if self.observer is not None:
            self.observer.on_reject(self.dev.clock.now(), reason)
        log.debug("attempt rejected: %s", reason)
        return False

    def _pose_index(self, rp: ReferencePoint, attempt: int, quota: int) -> int:
        """Which pose an attempt takes: the RP's first ``quota`` poses in a short tour, then new ones."""
        key = (rp.rp_id, quota)
        if self._tour_key != key:
            speeds = {n: float(v) for n, v in zip(self.h_names, self.h_limits.max_velocity_deg_s, strict=True)}
            self._tour = self.poses.tour(rp.position_root_m, rp.rp_id, quota, speeds)
            self._tour_key = key
        return self._tour[attempt] if attempt < len(self._tour) else attempt

    def _attempt(self, rp: ReferencePoint, attempt: int, quota: int) -> bool:
        """One pose at one RP: propose, move, measure; True when a sample was stored."""
        with self._timer("planning"):
            pose = self.poses.propose(rp.position_root_m, rp.rp_id, self._pose_index(rp, attempt, quota))
        if pose is None:
            return self._reject("no_view_pose")
        key = f"rp{rp.rp_id}"
        try:
            # a retreat parks the placer: then show the block again (once) before measuring
            for _ in range(2):
                self._retreated = False
                if self._placer_at != key:
                    self._placer_at = None
                    self._show(rp, pose)
                    if not self._retreated:
                        self._placer_at, self._placer_target = key, dict(rp.motors_deg)
                else:
                    self.move(pose, None)
                if not self._retreated:
                    break
            else:
                return self._reject("guard_stop")
        except MoveRefused as exc:
            return self._reject(exc.reason)
        except DeviceError as exc:
            self._on_device_error(exc)
            return self._reject("device_fault")
        try:
            return self._measure(rp, attempt, pose)
        except DeviceError as exc:
            self._on_device_error(exc)
            return self._reject("device_fault")

    def _show(self, rp: ReferencePoint, pose: Mapping[str, float]) -> None:
        """Bring the placer to ``rp`` and the humanoid to ``pose``: together if the guard allows it,
        else the placer first (the humanoid upright), then the humanoid."""
        try:
            self.move(pose, rp.motors_deg)
            return
        except MoveRefused as exc:
            if exc.reason != "guard_rejected":
                raise
        self.move(self.safe_head, rp.motors_deg)
        self.move(pose, None)

    # ------------------------------------------------------------------ moving

    def _positions(self) -> dict[str, Any]:
        """The joints' latest readings, waiting a little (on the clock) for fresh ones if one is stale."""
        for _ in range(_STALE_RETRIES):
            try:
                return self.dev.joints.positions()
            except StaleReadingError:
                self.clock.sleep(0.005)
        return self.dev.joints.positions()

    def _humanoid_now(self) -> dict[str, float]:
        with self._timer("bus"):
            return {n: float(r.value) for n, r in self._positions().items()}

    def _placer_now(self) -> dict[str, float]:
        r = self.dev.placer.read_positions_deg()
        self._p_cache = {n: float(r.value[n]) for n in self.p_names}
        return dict(self._p_cache)

    def _clip(self, limits: MotionLimits, values: np.ndarray) -> np.ndarray:
        return np.clip(values, limits.min_deg, limits.max_deg)

    def _plan_pair(self, h_target: Mapping[str, float] | None, p_target: Mapping[str, float] | None
                   ) -> tuple[PlannedMove, PlannedMove, dict[str, float], dict[str, float]]:
        h_now = self._humanoid_now()
        with self._timer("bus"):
            p_now = self._placer_now() if (p_target is not None or self._p_cache is None) else dict(self._p_cache)
        hl, pl = self.h_limits, self.p_limits
        h0 = self._clip(hl, np.array([h_now[n] for n in self.h_names]))
        p0 = self._clip(pl, np.array([p_now[n] for n in self.p_names]))
        # joints a target leaves out stay where they are
        h1 = h0 if h_target is None else self._clip(
            hl, np.array([float(h_target.get(n, h_now[n])) for n in self.h_names]))
        p1 = p0 if p_target is None else self._clip(
            pl, np.array([float(p_target.get(n, p_now[n])) for n in self.p_names]))
        with self._timer("planning"):
            try:
                hm, pm = plan_synchronised([MoveRequest(hl, h0, h1, label="humanoid"),
                                            MoveRequest(pl, p0, p1, label="placer")])
            except TrajectoryError as exc:
                log.warning("move not planned: %s", exc)
                raise MoveRefused("plan_error") from None
        return hm, pm, h_now, p_now

    def move(self, h_target: Mapping[str, float] | None, p_target: Mapping[str, float] | None) -> None:
        """Move both robots (``None``: hold; joints a target leaves out hold) on a checked, watched,
        synchronised trajectory, and wait until they settle; after a guard stop, brake, retreat to the
        safe poses and try once more. :class:`MoveRefused` when the move was refused or stopped."""
        for round_ in range(2):
            hm, pm, _, _ = self._plan_pair(h_target, p_target)
            with self._timer("planning"):
                chk = self.guard.check_plan(hm, pm, dt_s=0.02)
            self.counts.plans_checked += 1
            if not chk.ok:
                self.counts.plans_rejected += 1
                raise MoveRefused("guard_rejected")
            placer_moves = _moves(pm)
            self.counts.moves += 1
            self.counts.placer_moves += int(placer_moves)
            res = self._run(hm, pm, placer_moves, watch=True)
            if res.completed:
                self._settle(hm, pm if placer_moves else None)
                return
            if not isinstance(res.stopped_by, GuardStatus):
                raise MoveRefused("guard_stop")
            self.counts.collisions_avoided += 1
            log.warning("guard stop (%s): braking and retreating", res.stopped_by)
            self._brake_and_retreat(res)
            if round_ == 1:
                break
        raise MoveRefused("guard_stop")

    def _run(self, hm: PlannedMove, pm: PlannedMove, placer_moves: bool, watch: bool) -> RunResult:
        h_sink = self._sink(hm, self._send_humanoid, self.h_vmax)
        p_sink = (self._sink(pm, self._send_placer, self.p_vmax, every=self.cfg.placer_every, speed_step=0.25)
                  if placer_moves else _no_op)

        # The placer is read every tick while it moves, and every ``placer_every`` ticks while it
        # should hold (a placer that moves when it should not is what the watch is for).
        every = 1 if placer_moves else self.cfg.placer_every
        ticks = [0]

        def measured():
            h = {n: float(r.value) for n, r in self._positions().items()}
            if ticks[0] % every == 0 or self._p_cache is None:
                self._placer_now()
            ticks[0] += 1
            return h, self._p_cache

        obs = self.observer
        if obs is not None:
            obs.on_move(self.dev.clock.now(), [hm, pm])
        monitor = None
        if watch:
            braking = BrakingWatch(self.guard, [hm, pm], [self.h_limits, self.p_limits], tick_s=self.runner.dt_s,
                                   check_every=self.cfg.brake_check_every, measured=measured)

            def monitor(t_s: float, setpoints: Sequence[Setpoint]):
                try:
                    status = braking(t_s, setpoints)
                    if obs is not None:
                        obs.on_tick(self.dev.clock.now(), braking.last_measured[0], braking.last_measured[1],
                                    status or braking.last_watch)
                    return status
                except TrajectoryError as exc:
                    # the measured distances of this tick were checked first and were clear; only the
                    # look-ahead brake could not be planned: go on, the next check plans it again
                    self.counts.brake_check_errors += 1
                    log.warning("brake check not planned at t=%.3f s: %s", t_s, str(exc)[:160])
                    return None

        with self._timer("moving"):
            try:
                return self.runner.run([hm, pm], [h_sink, p_sink], monitor=monitor)
            except DeviceError:
                self._stop_all()
                raise

    def _sink(self, move: PlannedMove, send: Callable[[dict, dict, bool], None], vmax: np.ndarray,
              every: int = 1, speed_step: float | None = None) -> Callable[[Setpoint], None]:
        """Streams a move as position targets ``every`` ticks, each aimed that far ahead at the speed
        that reaches it in time (the servo's own profile follows in between); the last target at
        full speed. ``speed_step`` rounds speeds up to multiples of that share of the maximum (fewer
        speed changes to send on a slow link)."""
        if move.duration_s <= 0.0 or np.allclose(move.start_deg, move.target_deg, atol=1e-9):
            return _no_op  # a robot that holds gets no commands
        lead = self.runner.dt_s * every
        # only the joints this move changes get commands; the others hold where they are
        idx = np.flatnonzero(np.abs(move.target_deg - move.start_deg) > 1e-9)
        if move.kind == "stop":
            idx = np.arange(len(move.names))
        names = [move.names[i] for i in idx]
        lo, hi = move.limits.min_deg[idx], move.limits.max_deg[idx]
        vmax = vmax[idx]
        floor = np.minimum(vmax, 1.0)
        state = {"ticks": 0, "done": False}

        def sink(sp: Setpoint) -> None:
            if state["done"]:
                return
            tick = state["ticks"]
            state["ticks"] = tick + 1
            final = sp.t_s + lead >= move.duration_s - 1e-9
            if tick % every and not final:
                return
            nxt, vel, _ = move.at_time(sp.t_s + lead)
            nxt, vel, pos, v_now = nxt[idx], vel[idx], sp.position_deg[idx], sp.velocity_deg_s[idx]
            if final:
                speed = vmax
                state["done"] = True
            else:
                need = np.maximum(np.maximum(np.abs(v_now), np.abs(vel)), np.abs(nxt - pos) / lead) * 1.1
                if speed_step:
                    need = np.ceil(need / (vmax * speed_step)) * (vmax * speed_step)
                speed = np.clip(need, floor, vmax)
            target = np.clip(nxt, lo, hi)
            send({n: float(v) for n, v in zip(names, target, strict=True)},
                 {n: float(v) for n, v in zip(names, speed, strict=True)}, final)

        return sink

    def _send_humanoid(self, targets: dict, speeds: dict, final: bool) -> None:
        if final:
            self.dev.joints.move_to(targets, speeds)  # every bus checks and reads back its targets
            return
        for part, bus in self.dev.buses.items():
            sub = {n: targets[n] for n in bus.joint_names if n in targets}
            if not sub:
                continue
            spd = {n: speeds[n] for n in sub}
            if self._stream_kwargs[part]:
                bus.move_to(sub, spd, verify=False)  # intermediate set points: the next one follows anyway
            else:
                bus.move_to(sub, spd)

    def _send_placer(self, targets: dict, speeds: dict, final: bool) -> None:
        self.dev.placer.move_to(targets, speeds)

    def _settle(self, hm: PlannedMove, pm: PlannedMove | None) -> None:
        """Wait on the clock until the humanoid reads its target (and the placer reports arrival)."""
        cfg = self.cfg
        target = dict(zip(hm.names, hm.end_deg, strict=True))
        clock = self.clock
        with self._timer("moving"):
            if pm is not None:
                arrived = self.dev.placer.wait_arrived(timeout_s=cfg.placer_timeout_s)
                self._p_cache = {n: float(arrived.value[n]) for n in self.p_names}
            deadline = clock.now() + cfg.settle_timeout_s
            last = None
            while True:
                h = {n: float(r.value) for n, r in self._positions().items()}
                err = max(abs(h[n] - target[n]) for n in self.h_names)
                if err <= cfg.settle_tolerance_deg and last is not None and max(
                        abs(h[n] - last[n]) for n in self.h_names) <= cfg.still_tolerance_deg:
                    return
                if clock.now() >= deadline:
                    raise MoveRefused("settle_timeout")
                last = h
                clock.sleep(0.01)

    def _brake_and_retreat(self, res: RunResult) -> None:
        placer_moving = bool(np.any(np.abs(res.last_setpoints[1].velocity_deg_s) > 1e-9))
        if not placer_moving:
            # the placer was meant to hold: whatever moves it now, stop it where it is
            self.dev.placer.stop()
        try:
            brakes = plan_stops(res.last_setpoints, [self.h_limits, self.p_limits])
        except TrajectoryError as exc:
            # no synchronised brake: every servo brakes on its own, within its own limits
            log.warning("brake not planned (%s): stopping every joint where it is", exc)
            self._stop_all()
            brakes = None
        if brakes is not None:
            self._run(brakes[0], brakes[1], placer_moving, watch=False)
        with self._timer("moving"):
            if placer_moving:
                self.dev.placer.wait_arrived(timeout_s=self.cfg.placer_timeout_s)
            else:
                self._wait_placer_still()
            if brakes is None:
                self.dev.joints.wait_until_done(timeout_s=self.cfg.settle_timeout_s)
        self._placer_at = None
        self._retreated = True
        # The guard has tripped: every motion driver refuses moves (and holds) until the retreat is
        # done; each retreat stage frees only the robot it moves. After a CollectError (no safe
        # retreat) they stay inhibited.
        stuck = True
        try:
            self._inhibit_all(f"guard stop ({res.stopped_by})")
            h_now = {**self.fixed_deg, **self._humanoid_now()}
            with self._timer("bus"):
                p_now = self._placer_now()
            try:
                with self._timer("planning"):
                    retreat = self.guard.retreat_plan(h_now, p_now, self.h_limits, self.p_limits)
            except GuardError as exc:
                raise CollectError(f"the guard stopped a move and finds no safe retreat: {exc}") from None
            self.counts.retreats += 1
            for hm, pm in retreat.stages:
                placer_moves = _moves(pm)
                if _moves(hm):
                    for bus in self.dev.buses.values():
                        bus.release_motion()
                if placer_moves:
                    self.dev.placer.release_motion()
                res2 = self._run(hm, pm, placer_moves, watch=False)
                if not res2.completed:
                    raise CollectError("retreat did not complete")
                self._settle(hm, pm if placer_moves else None)
            stuck = False
        except CollectError:
            raise
        except BaseException:
            stuck = False  # a device error or a refused move: the loop's fault handling takes over
            raise
        finally:
            if not stuck:
                self._release_all()

    def _inhibit_all(self, reason: str) -> None:
        """The guard's interlock at the drivers: every motion driver refuses moves and holds."""
        for dev in self.dev.devices():
            dev.inhibit_motion(reason, stop=True)

    def _release_all(self) -> None:
        for dev in self.dev.devices():
            dev.release_motion()

    def _wait_placer_still(self) -> None:
        deadline = self.clock.now() + self.cfg.placer_timeout_s
        while self.dev.placer.is_moving():
            if self.clock.now() >= deadline:
                raise MoveRefused("settle_timeout")
            self.clock.sleep(0.04)

    # ------------------------------------------------------------------ faults

    def _stop_all(self) -> None:
        for what, fn in (("joints", self.dev.joints.stop), ("placer", self.dev.placer.stop)):
            try:
                fn()
            except DeviceError as exc:
                log.warning("stopping the %s failed: %s", what, exc)

    def _on_device_error(self, exc: DeviceError) -> None:
        log.warning("device error: %s", exc)
        if self.observer is not None:
            self.observer.on_fault(self.dev.clock.now(), str(exc))
        self.counts.device_faults += 1
        self._stop_all()
        self._p_cache = None
        self._recover()
        # the block is still shown if the placer stands where the RP needs it (a humanoid fault)
        if self._placer_at is not None and self._placer_target is not None:
            try:
                with self._timer("bus"):
                    p = self._placer_now()
                if max(abs(p[n] - self._placer_target[n]) for n in self.p_names) > self.cfg.placer_tolerance_deg:
                    self._placer_at = None
            except DeviceError:
                self._placer_at = None

    def _recover(self) -> None:
        """Bring every faulted device back (waiting out a bus-off or a crash), re-activate it, and wait
        for fresh joint readings."""
        clock = self.clock
        deadline = clock.now() + self.cfg.recover_timeout_s
        with self._timer("bus"):
            for dev in self.dev.devices():
                while True:
                    try:
                        if dev is self.dev.placer and _crashed(dev):
                            dev.clear_crash()
                        if getattr(dev, "state", DeviceState.ACTIVE) is DeviceState.FAULT:
                            dev.recover()
                        if getattr(dev, "state", DeviceState.ACTIVE) is not DeviceState.ACTIVE:
                            dev.activate()
                            self.counts.recoveries += 1
                        break
                    except DeviceError as exc:
                        if clock.now() >= deadline:
                            raise CollectError(f"{getattr(dev, 'name', dev)}: did not recover: {exc}") from None
                        clock.sleep(0.1)
            while True:
                try:
                    self.dev.joints.positions()
                    break
                except StaleReadingError as exc:
                    if clock.now() >= deadline:
                        raise CollectError(f"joint readings stay stale: {exc}") from None
                    clock.sleep(0.01)

    def _ensure_active(self) -> None:
        for dev in self.dev.devices():
            state = getattr(dev, "state", DeviceState.ACTIVE)
            if state is DeviceState.DISCONNECTED:
                raise CollectError(f"{getattr(dev, 'name', dev)}: not connected")
        self._recover()

    # ------------------------------------------------------------------ measuring

    def _measure(self, rp: ReferencePoint, attempt: int, pose: Mapping[str, float]) -> bool:
        cfg, dev = self.cfg, self.dev
        with self._timer("bus"):
            try:
                if not dev.joints.motion_done():
                    return self._reject("humanoid_moving")
                h0 = self._positions()
            except DeviceError as exc:
                if _is_stale(exc):
                    return self._reject("encoder_stale")
                raise
            # the placer's last reading (its arrival, or the previous sample) stands for "before"
            p0 = dict(self._p_cache) if self._p_cache is not None else self._placer_now()
            moving = bool(dev.placer.is_moving())
            if getattr(dev.placer, "state", None) is DeviceState.FAULT:
                raise DeviceError(f"placer in fault: {getattr(dev.placer, 'fault_reason', '')}")
            t_settled = self.clock.now()
        with self._timer("rendering"):
            try:
                pair = dev.stereo.read_pair(timeout_s=cfg.camera_timeout_s, not_before_s=t_settled)
            except DeviceError as exc:
                log.info("no stereo pair: %s", exc)
                return self._reject("camera_timeout")
        t_frame = float(pair.left.timestamp)
        with self._timer("bus"):
            try:
                h1 = self._positions()
                # a lost broadcast leaves a reading older than the frame: the robot is still, so a
                # reading a few milliseconds later stands for the frame's time
                for _ in range(_FRESH_RETRIES):
                    if min(float(r.timestamp) for r in h1.values()) >= t_frame - 1e-9:
                        break
                    self.clock.sleep(0.005)
                    h1 = self._positions()
            except DeviceError as exc:
                if _is_stale(exc):
                    return self._reject("encoder_stale")
                raise
            p1 = self._placer_now()
        h_motion = max(abs(float(h1[n].value) - float(h0[n].value)) for n in self.h_names)
        p_motion = max(abs(p1[n] - p0[n]) for n in self.p_names)
        p_err = max(abs(p1[n] - rp.motors_deg[n]) for n in self.p_names)
        enc_age = max(_bracket_age(t_frame, float(h0[n].timestamp), float(h1[n].timestamp)) for n in self.h_names)
        skew = float(pair.skew_s)
        if h_motion > cfg.still_tolerance_deg:
            return self._reject("humanoid_moving")
        if moving or p_motion > cfg.still_tolerance_deg:
            return self._reject("placer_moving")
        if p_err > cfg.placer_tolerance_deg:
            self._placer_at = None
            return self._reject("placer_not_at_target")
        if abs(skew) > self.max_skew_s:
            return self._reject("stereo_skew")
        if enc_age > cfg.max_encoder_age_s:
            return self._reject("encoder_age")
        with self._timer("detection"):
            left = self.detector.detect(pair.left.image)
            right = self.detector.detect(pair.right.image)
        if self.observer is not None:
            self.observer.on_stereo(t_frame, {"left": pair.left.image, "right": pair.right.image},
                                    {"left": left, "right": right})
        for det, eye in ((left, "left"), (right, "right")):
            if det.status is DetectionStatus.NOT_FOUND:
                return self._reject(f"not_found_{eye}")
            if det.status is DetectionStatus.TRUNCATED:
                return self._reject(f"truncated_{eye}")
        joints = {n: float(h1[n].value) for n in self.h_names}
        target = self.pk.block_pose(p1)[:3, 3]
        self._target_placer = kin.katana_block_pose(kin.NOMINAL_KATANA, p1)[:3, 3]
        row = self._row(rp, attempt, pair, left, right, joints, target, h_motion, p_motion, p_err, enc_age, skew)
        with self._timer("io"):
            if self.images is not None:
                # the images first: a stored row always has them (a resume cuts images without a row)
                self.images.append(self.writer.next_sample_id, {"left": pair.left.image, "right": pair.right.image},
                                   rois_px={"left": [left.box[2:]], "right": [right.box[2:]]})
            self.writer.append(row)
        sample = Sample(rp, attempt, row, target.copy(), dict(p1), joints)
        if self.on_sample is not None:
            self.on_sample(sample)
        if self.observer is not None:
            self.observer.on_sample(t_frame, sample)
        return True

    def _row(self, rp: ReferencePoint, attempt: int, pair, left: Detection, right: Detection,
             joints: dict[str, float], target: np.ndarray, h_motion: float, p_motion: float, p_err: float,
             enc_age: float, skew: float) -> dict:
        feats = feature_vector(left.box, right.box, {j: joints[j] for j in JOINT_NAMES})
        row: dict[str, Any] = {"rp_id": rp.rp_id, "t_s": float(pair.left.timestamp), "reachable": None}
        row.update(zip(FEATURE_NAMES, (float(v) for v in feats), strict=True))
        row.update(zip(TARGET_NAMES, (float(v) for v in target), strict=True))
        row.update({
            "pose_attempt": attempt,
            "session": self.session,
            "t_right_s": float(pair.right.timestamp),
            "skew_s": skew,
            "encoder_age_s": enc_age,
            "humanoid_motion_deg": h_motion,
            "placer_motion_deg": p_motion,
            "placer_moving": 0,
            "placer_error_deg": p_err,
            "target_vs_plan_m": float(np.linalg.norm(target - np.asarray(rp.position_root_m))),
            "left_area_px": float(left.area_px),
            "right_area_px": float(right.area_px),
        })
        row.update(zip(PLACER_TARGET_COLUMNS, (float(v) for v in self._target_placer), strict=True))
        return row


# --------------------------------------------------------------------------------------------------
# helpers


def _software_version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("calibrationless")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _no_op(_sp: Setpoint) -> None:
    return None


def _moves(move: PlannedMove) -> bool:
    return move.duration_s > 0.0 and not np.allclose(move.start_deg, move.target_deg, atol=1e-9)


def _accepts_verify(bus: Any) -> bool:
    import inspect

    try:
        return "verify" in inspect.signature(bus.move_to).parameters
    except (TypeError, ValueError):
        return False


def _crashed(placer: Any) -> bool:
    fn = getattr(placer, "crashed", None)
    return bool(fn()) if callable(fn) else False


def _bracket_age(t_frame_s: float, t_before_s: float, t_after_s: float) -> float:
    """How far a frame's exposure lies from a joint's readings: 0 when one reading came before it and
    one after (the frames arrive a transport latency after their exposure, and the robot is checked
    still between the two readings, so both are the joint at the exposure); else the nearer one."""
    if t_before_s - 1e-9 <= t_frame_s <= t_after_s + 1e-9:
        return 0.0
    return min(abs(t_frame_s - t_before_s), abs(t_frame_s - t_after_s))


def _is_stale(exc: Exception) -> bool:
    return isinstance(exc, StaleReadingError)


def _limit_dict(lim: Any) -> dict:
    return {k: float(getattr(lim, k)) for k in ("min_deg", "max_deg", "max_speed_deg_s", "max_accel_deg_s2",
                                                "max_jerk_deg_s3") if hasattr(lim, k)}


def _read_rows(folder: Path, header: Sequence[str]) -> list[dict[str, str]]:
    import csv

    with (folder / "samples.csv").open(newline="") as fh:
        reader = csv.reader(fh)
        next(reader, None)
        return [dict(zip(header, row, strict=False)) for row in reader if row]


def collect(devices: CollectionDevices, config: CollectConfig, folder: str | Path, **kwargs) -> CollectReport:
    """Run a collection (see :class:`Collector`)."""
    return Collector(devices, config, folder, **kwargs).run()
