"""The placement-to-sample loop: the placer shows the block at each RP, the humanoid looks and samples.

Every move of either robot is one :class:`controller.motion.GuardedMotion`; at each settled pose
the loop grabs a stereo pair, checks stillness and timing, and stores the sample (or its reason).
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.dataset import DatasetWriter
from calibrationless.dataset.images import ImageCodec, ImageStoreWriter
from calibrationless.vision import Detector, RedBlockDetector
from controller.collect import store
from controller.collect.config import CollectConfig, CollectError
from controller.collect.devices import CollectionDevices
from controller.collect.measure import SampleGrabber, SampleRejected, sample_row
from controller.collect.records import CollectCounts, CollectReport, Progress, Sample, SectionTimer
from controller.motion import GuardedMotion, MotionError, MoveRefused, SteppedClock
from controller.observe import ControllerObserver
from controller.placement import (
    ACTIVE,
    GazeSolver,
    PlacementError,
    PoseSampler,
    ReferencePoint,
    ReferencePointPlanner,
    Workspace,
)
from controller.safety import DEFAULT_SAFE_POSES, CollisionGuard
from controller.trajectory import MotionLimits, TrajectoryError
from drivers import description as kin
from drivers.base import DeviceError
from drivers.description import CollisionModel, PlacerKinematics

log = logging.getLogger(__name__)


@contextmanager
def _as_collect_error() -> Iterator[None]:
    """The motion's "cannot go on" is the collection's."""
    try:
        yield
    except MotionError as exc:
        raise CollectError(str(exc)) from None


class Collector:
    """Runs (or resumes) a collection into a dataset folder. See :mod:`controller.collect`.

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
            config = store.config_from_folder(self.folder, config)
        if config is None:
            raise CollectError("collect: a configuration is needed (except to resume)")
        config.validate()
        self.cfg = config
        self._setup()

    # ------------------------------------------------------------------ setup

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
        h_vmax = full_h.max_velocity_deg_s.copy()
        p_vmax = full_p.max_velocity_deg_s.copy()
        max_speed = getattr(dev.placer, "max_speed_deg_s", None)
        if callable(max_speed):
            p_vmax = np.minimum(p_vmax, [max_speed(n) for n in self.p_names])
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
        self._timer = SectionTimer(clock=dev.clock)
        self.motion = GuardedMotion(
            dev, self.guard, self.h_limits, self.p_limits, settings=cfg.motion_settings(), clock=self.clock,
            rate_hz=cfg.control_rate_hz, humanoid_vmax_deg_s=h_vmax, placer_vmax_deg_s=p_vmax,
            fixed_humanoid_deg=self.fixed_deg, section=lambda key: self._timer(key), observer=self.observer,
            on_retreat=self._on_retreat,
        )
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
        self.session = 0
        self._placer_at: str | None = None  # the RP the placer holds the block at (None: unknown)
        self._placer_target: dict[str, float] | None = None
        self._retreated = False
        self._tour_key: tuple[int, int] | None = None
        self._tour: list[int] = []
        self.active = None  # placement "active": the chooser (made when the seed set is done)
        self.grabber = SampleGrabber(cfg, dev, self.motion, self.clock, self.detector, self.max_skew_s,
                                     section=lambda key: self._timer(key), observer=self.observer)

    @property
    def counts(self) -> CollectCounts:
        return self._counts

    @counts.setter
    def counts(self, counts: CollectCounts) -> None:
        self._counts = counts
        self.motion.counts = counts  # the motion counts its moves, stops and recoveries into the same record

    def _on_retreat(self) -> None:
        self._placer_at = None
        self._retreated = True

    # ------------------------------------------------------------------ public

    def run(self) -> CollectReport:
        """Collect until ``samples`` rows are stored (or every RP is used up)."""
        wall0 = time.perf_counter()
        clock0 = self.dev.clock.now()
        self._timer = SectionTimer(clock=self.dev.clock)
        self._ensure_active()
        writer, plan_rps, quotas, prog = self._open_folder()
        self.writer, self.plan, self.quotas = writer, plan_rps, quotas
        stored0 = writer.rows
        try:
            self.images = store.open_images(self.folder, writer, self.keep_images)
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

    # ------------------------------------------------------------------ the folder

    def _open_folder(self) -> tuple[DatasetWriter, list[ReferencePoint], list[int], Progress]:
        if not self.resume:
            plan_rps, quotas = self._plan()
            meta = store.base_meta(self.cfg, self.dev, self.workspace, self.max_skew_s, plan_rps, quotas,
                                   self.extra_meta)
            writer = store.create_store(self.folder, meta)
            self.session = 0
            return writer, plan_rps, quotas, Progress()
        resumed = store.resume_store(self.folder)
        self.counts = resumed.counts
        self.rejections = resumed.rejections
        self._timer = SectionTimer(resumed.time_split_s, clock=self.dev.clock)
        self.session = resumed.session
        return resumed.writer, resumed.plan, resumed.quotas, resumed.progress

    def _planner(self) -> ReferencePointPlanner:
        return ReferencePointPlanner(
            self.dev.root_T_placer_base, self.guard, self.workspace, self.gaze,
            neutral_pose_deg={**self.arm_pose, **self.safe_head},
            motor_limits_deg={n: (float(self.dev.limits[n].min_deg), float(self.dev.limits[n].max_deg))
                              for n in self.p_names},
            image_margin_px=self.cfg.pose.image_margin_px,
        )

    def _placer_start(self) -> dict[str, float] | None:
        try:
            return self._placer_now()
        except DeviceError:
            return None

    def _placer_speeds(self) -> dict[str, float]:
        return dict(zip(self.p_names, self.motion.p_vmax, strict=True))

    def _quota(self, index: int) -> int:
        """Samples planned at the plan's ``index``-th RP: spread over the first k, none at spares."""
        k = self.cfg.resolved_rps()
        base, extra = divmod(self.cfg.samples, k)
        return base + (1 if index < extra else 0) if index < k else 0

    def _plan(self) -> tuple[list[ReferencePoint], list[int]]:
        cfg = self.cfg
        k = cfg.resolved_rps()
        spares = cfg.resolved_spares()
        # active: only the coverage seed set is planned now; the rest is chosen as samples arrive
        n, placement = (min(cfg.active.seed_rps, k), "coverage") if cfg.placement == ACTIVE else (
            k + spares, cfg.placement)
        try:
            rps, _ = self._planner().plan(n, placement, cfg.seed, start_motors_deg=self._placer_start(),
                                          speeds_deg_s=self._placer_speeds())
        except PlacementError as exc:
            raise CollectError(str(exc)) from None
        # the spares are the ones farthest down the tour; quotas spread the samples over the first k
        return rps, [self._quota(i) for i in range(n)]

    def _extend_plan(self) -> bool:
        """Placement ``active``: append the next batch of reference points, chosen on the samples so
        far (at most k + spares RPs in all, as a planned collection); False when none is left."""
        cfg = self.cfg
        room = cfg.resolved_rps() + cfg.resolved_spares() - len(self.plan)
        if cfg.placement != ACTIVE or room <= 0 or self.writer.rows < 2:
            return False
        from calibrationless.features import FEATURE_NAMES, TARGET_NAMES, ScalingLimits
        from controller.collect.active import ActivePlacement

        with self._timer("planning"):
            if self.active is None:
                scaling = ScalingLimits.from_dict(self.writer.meta["scaling"])
                try:
                    self.active = ActivePlacement(cfg.active, self._planner(), self.poses, scaling, cfg.seed)
                except PlacementError as exc:
                    raise CollectError(str(exc)) from None
                self.active.mark_planned(self.plan)
            rows = store.read_rows(self.folder, self.writer.header)
            f = np.array([[float(r[n]) for n in FEATURE_NAMES] for r in rows])
            t = np.array([[float(r[n]) for n in TARGET_NAMES] for r in rows])
            first = max(rp.rp_id for rp in self.plan) + 1
            new = self.active.next_reference_points(f, t, first, min(cfg.active.batch_rps, room),
                                                    self._placer_start(), self._placer_speeds(), taken=self.plan)
        if not new:
            return False
        quotas = [self._quota(len(self.plan) + i) for i in range(len(new))]
        self.plan.extend(new)
        self.quotas.extend(quotas)
        with self._timer("io"):
            store.write_plan(self.writer, self.plan, self.quotas,
                             {"rounds": self.active.chooser.model.rounds, "cpu_s": round(self.active.cpu_s, 3)})
        return True

    def _write_meta(self, prog: Progress, report: CollectReport | None = None) -> None:
        status = None if report is None else ("complete" if report.complete else "stopped")
        with self._timer("io"):
            store.write_progress(self.writer, prog, self.session, self.rejections, self.counts, self._timer.total,
                                 status)

    def _report(self, stored0: int, wall0: float, clock0: float, complete: bool) -> CollectReport:
        rows = store.read_rows(self.folder, self.writer.header) if self.writer.rows else []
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

    def _collect(self, prog: Progress) -> None:
        cfg = self.cfg
        while self.writer.rows < cfg.samples:
            if prog.rp_index >= len(self.plan) and not self._extend_plan():
                break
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

    def move(self, h_target: Mapping[str, float] | None, p_target: Mapping[str, float] | None) -> None:
        """One guarded move of both robots (:meth:`controller.motion.GuardedMotion.move`):
        :class:`MoveRefused` when it was refused or stopped, :class:`CollectError` when no safe
        way on is left."""
        with _as_collect_error():
            self.motion.move(h_target, p_target)

    def _humanoid_now(self) -> dict[str, float]:
        return self.motion.humanoid_now()

    def _placer_now(self) -> dict[str, float]:
        return self.motion.placer_now()

    # ------------------------------------------------------------------ faults

    def _on_device_error(self, exc: DeviceError) -> None:
        log.warning("device error: %s", exc)
        if self.observer is not None:
            self.observer.on_fault(self.dev.clock.now(), str(exc))
        self.counts.device_faults += 1
        self.motion.recovery.stop_all()
        self.motion.placer_cache = None
        with _as_collect_error():
            self.motion.recovery.recover()
        # the block is still shown if the placer stands where the RP needs it (a humanoid fault)
        if self._placer_at is not None and self._placer_target is not None:
            try:
                with self._timer("bus"):
                    p = self._placer_now()
                if max(abs(p[n] - self._placer_target[n]) for n in self.p_names) > self.cfg.placer_tolerance_deg:
                    self._placer_at = None
            except DeviceError:
                self._placer_at = None

    def _ensure_active(self) -> None:
        with _as_collect_error():
            self.motion.recovery.ensure_active()

    # ------------------------------------------------------------------ measuring

    def _measure(self, rp: ReferencePoint, attempt: int, pose: Mapping[str, float]) -> bool:
        try:
            g = self.grabber.grab(rp)
        except SampleRejected as exc:
            if exc.reason == "placer_not_at_target":
                self._placer_at = None
            return self._reject(exc.reason)
        target = self.pk.block_pose(g.placer_deg)[:3, 3]
        target_placer = kin.katana_block_pose(kin.NOMINAL_KATANA, g.placer_deg)[:3, 3]
        row = sample_row(rp, attempt, self.session, g, target, target_placer)
        pair = g.pair
        with self._timer("io"):
            if self.images is not None:
                # the images first: a stored row always has them (a resume cuts images without a row)
                self.images.append(self.writer.next_sample_id, {"left": pair.left.image, "right": pair.right.image},
                                   rois_px={"left": [g.left.box[2:]], "right": [g.right.box[2:]]})
            self.writer.append(row)
        sample = Sample(rp, attempt, row, target.copy(), dict(g.placer_deg), g.joints_deg)
        if self.on_sample is not None:
            self.on_sample(sample)
        if self.observer is not None:
            self.observer.on_sample(float(pair.left.timestamp), sample)
        return True


def collect(devices: CollectionDevices, config: CollectConfig, folder: str | Path, **kwargs) -> CollectReport:
    """Run a collection (see :class:`Collector`)."""
    return Collector(devices, config, folder, **kwargs).run()
