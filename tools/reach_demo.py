"""``reach-demo``: the humanoid reaches for the block with its left arm, guided by a localiser.

More in ``docs/modules.md`` (section ``tools.reach_demo``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.localisers import LOCALISERS, LocaliserChoiceError, load_learned, make_localiser
from controller import reach_session
from controller.gaze import GAZE_JOINTS, GazeServo
from controller.placer_clearance import PlacerClearance
from controller.reach import (
    ARM,
    LOOK_AGAIN_MODES,
    STILL_UNCERTAIN_POLICIES,
    ArmModel,
    HandCorrection,
    Phase,
    ReachConfig,
    ReachError,
    ReachResult,
    TargetFilter,
    VisualTarget,
    grasp_point_root,
)
from controller.reach_session import REACH_GAZE
from drivers import description as kin
from drivers.profile import load_profile
from tools.cli_options import add_devices_argument, add_instance_seed_argument
from tools.logsetup import init_logging
from tools.profile_args import add_set_option, profile_overrides
from tools.report import plot_results, summarise, table_rows, write_report, write_video
from tools.scoring import TrueReach, moving_destination, random_placements
from viewer.cli import add_viewer_arguments, check_viewer_arguments, open_viewer

log = logging.getLogger("reach-demo")

PROG = "reach-demo"

# The left arm's motor boards (addresses 6 to 9, as in the hardware example profile) on a CAN bus of
# their own, for a simulated profile that lacks the arm.
ARM_BUS_ADDRESSES = ((6, 0), (6, 1), (7, 0), (7, 1), (8, 0), (8, 1), (9, 0))


class UsageError(ValueError):
    pass


# --------------------------------------------------------------------------------------------------
# profile


def arm_bus_overrides(channel: str = "${sim.can_left_arm}") -> dict[str, Any]:
    """Profile overrides adding the ``[joints.left_arm]`` CAN bus and the ``[limits.l_*]`` of the left arm."""
    bus = {"type": "can_joints", "interface": "virtual", "channel": channel, "bitrate": 1000000,
           "stale_after_s": 0.05, "encoder_ticks_per_deg": 182.044, "zero_deg": 0.0,
           "joints": {name: {"address": addr, "axis": axis}
                      for name, (addr, axis) in zip(ARM, ARM_BUS_ADDRESSES, strict=True)}}
    limits = {}
    for name in ARM:
        lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[name]
        a = kin.HUMANOID_MAX_ACCEL_DEG_S2[name]
        limits[name] = {"min_deg": lo, "max_deg": hi, "max_speed_deg_s": kin.HUMANOID_MAX_SPEED_DEG_S[name],
                        "max_accel_deg_s2": a, "max_jerk_deg_s3": 10.0 * a}
    return {"joints.left_arm": bus, "limits": limits}


def resolve_profile(spec: str | Path | Any):
    """The profile, with the left arm's bus added when a simulated profile lacks it."""
    prof = load_profile(spec)
    driven = {j for names in prof.joint_names.values() for j in names}
    missing = [j for j in ARM if j not in driven]
    if not missing:
        return prof
    if prof.sim is None or prof.path is None:
        raise UsageError(f"{prof.label}: no joint bus drives the left arm ({', '.join(missing)}); "
                         "add a [joints.left_arm] section")
    if len(missing) != len(ARM):
        raise UsageError(f"{prof.label}: the left arm is only partly on a joint bus (missing {', '.join(missing)})")
    log.warning("%s has no [joints.left_arm] bus: using it with the left arm's CAN bus added", prof.label)
    return load_profile(prof, overrides=arm_bus_overrides())


# --------------------------------------------------------------------------------------------------
# the session


@dataclass
class TrialRecord:
    index: int
    localiser: str
    placement_m: list[float]
    outcome: str
    message: str
    duration_s: float
    reach_s: float | None
    final_mm: float  # true grasp point to true block centre
    localiser_mm: float  # final estimate to true block centre
    arm_model_mm: float  # true grasp point to the (hand-corrected) model's, at the final pose
    controller_mm: float  # the (hand-corrected) model's grasp point to the final estimate
    true_contacts: int  # arm-placer contacts other than the palm on the block
    contact_links: list[str]
    palm_touched_block: bool
    table_contacts: int
    moving: bool
    tracking_last_s_mm: float | None
    vision: dict
    tick_ms_median: float
    tick_ms_p95: float
    vision_tick_ms_median: float
    guard_ms_median: float
    nominal_arm_mm: float = float("nan")  # true grasp point to the uncorrected nominal model's
    hand_offset_mm: float | None = None  # size of the hand correction applied (None: none)
    hand_samples: int = 0
    # the guarded retreat to the ready pose after the trial: its contacts count in ``true_contacts``
    retreat_contacts: int = 0
    retreat_ok: bool | None = None  # None: no retreat (a teleport)
    # looking again while the target is too uncertain: the mode, the looks made, each look's 95 % radius
    # and worst-axis sigma, and those of the looks' last fusion (None: no sigma), committed to or not
    look_again: str = "sigma"
    looks: int = 0
    look_radius_mm: list[float] = field(default_factory=list)
    look_sigma_mm: list[float] = field(default_factory=list)
    fused_radius_mm: float | None = None
    fused_sigma_mm: float | None = None
    fused_committed: bool = False
    fused_localiser_mm: float | None = None  # the looks' fused estimate to the true block centre
    series_t_s: list[float] = field(default_factory=list)
    series_true_mm: list[float] = field(default_factory=list)
    series_est_mm: list[float] = field(default_factory=list)

    def brief(self) -> dict:
        d = asdict(self)
        for k in ("series_t_s", "series_true_mm", "series_est_mm"):
            d.pop(k)
        return d


def _fmt(p: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"


class ReachSession(reach_session.ReachSession):
    """One simulated workcell, its reach controller (:class:`controller.reach_session.ReachSession`),
    and the trials run on it, scored on the simulator's truth."""

    def __init__(
        self,
        profile: Any,
        seed: int,
        *,
        renderer: str = "auto",
        config: ReachConfig | None = None,
        vision_period_s: float = 0.1,
        hand_correction: bool = True,
    ) -> None:
        from drivers.workcell import open_workcell

        wc = open_workcell(profile, sim_options={"seed": int(seed), "katana_calibrated": True, "renderer": renderer})
        try:
            wc.activate()
            if wc.host is None:
                raise UsageError(f"{PROG}: the profile is not simulated; the demo scores against the simulator")
            if wc.placer is None:
                raise UsageError(f"{PROG}: the profile has no placer")
            self.world = wc.host.world
            self.instance = self.world.instance
            super().__init__(wc, seed, config=config, vision_period_s=vision_period_s,
                             hand_correction=hand_correction)
            self.true_arm = ArmModel(self.instance.true_humanoid_geometry())
        except BaseException:
            wc.close()
            raise
        self.viewer: Any | None = None  # a controller.observe.ControllerObserver (--viewer / --rrd)
        self.timing: dict[str, float] = {}
        self.teleports = 0  # resets through the simulator instead of a motion (the benchmarks use none)
        self.last_ticks: tuple[np.ndarray, np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0), np.zeros(0))

    def _recover_placer(self) -> None:
        super()._recover_placer()
        self.world.clear_placer_collision()

    def teleport_ready(self) -> None:
        """Put the arm back at the ready pose through the simulator (a reset, not a motion: counted in
        ``teleports``; the benchmarks retreat for real)."""
        self.teleports += 1
        self.clock.sleep(0.05)  # set points still on the bus reach the boards first
        self.world.set_humanoid_pose_deg(self.ready_deg)
        self._recover_placer()
        self.clock.sleep(0.05)
        # a fresh control mode: the driver judges the next set point from the measured position
        self.arm_bus.set_control_mode(self._position_mode, list(ARM))
        self.arm_bus.set_control_mode(self._direct_mode, list(ARM))

    def retreat_scored(self) -> tuple[bool, list[str], int]:
        """The guarded retreat to the ready pose, scored on the truth: (reached the ready pose,
        arm-placer contacts that began during it, table contacts that began during it). The palm
        leaving the block it was under is not a contact."""
        n0 = len(self.world.contact_events)
        ok = self.to_ready()
        bad, table = [], 0
        for c in self.world.contact_events[n0:]:
            if c.body_a == "humanoid" and c.body_b == "placer":
                if not (c.link_a == "l_hand" and c.link_b == "red_block"):
                    bad.append(f"retreat:{c.link_a}/{c.link_b}")
            elif c.body_a == "humanoid" and c.body_b == "table":
                table += 1
        return ok, bad, table

    # truth ---------------------------------------------------------------------------------------

    def true_grasp_point(self) -> np.ndarray:
        return grasp_point_root(self.world.true_palm_pose_root(), self.grasp)

    def classify_contacts(self) -> tuple[list[str], bool, int]:
        """(forbidden arm-placer contact link pairs, palm on block, table contacts) at this instant."""
        bad, palm, table = [], False, 0
        for c in self.world.true_contacts(margin_m=0.0):
            if c.body_a != "humanoid":
                continue
            if c.body_b == "placer":
                if c.link_a == "l_hand" and c.link_b == "red_block":
                    palm = True
                else:
                    bad.append(f"{c.link_a}/{c.link_b}")
            elif c.body_b == "table":
                table += 1
        return bad, palm, table

    # one trial -----------------------------------------------------------------------------------

    def trial(
        self,
        index: int,
        placement: Sequence[float],
        localiser_kind: str,
        localiser: Any,
        reachability: Any | None = None,
        moving_to: Sequence[float] | None = None,
        video: list | None = None,
        place: bool = True,
        reset: str = "retreat",
        look_again: str | None = None,
    ) -> TrialRecord:
        """One reach at ``placement``; ``look_again`` ("sigma" / "off", default the session's config) for this
        trial only."""
        from calibrationless.vision import MarkerDetector, RedBlockDetector

        if look_again is not None:
            self.controller.config = replace(self.controller.config, look_again=look_again).validate()

        t_phase = time.perf_counter()
        if place:
            self.place(placement)
        self.glance()
        self.timing["place+glance"] = self.timing.get("place+glance", 0.0) + time.perf_counter() - t_phase
        gaze = GazeServo(REACH_GAZE,
                         limits_deg={n: (self.wc.limits[n].min_deg, self.wc.limits[n].max_deg) for n in GAZE_JOINTS})
        frames: dict[str, Any] = {}

        viewer = self.viewer
        viewer_placer = {"deg": self.placer_deg() if viewer is not None else None}

        def on_frame(fr) -> None:
            frames["last"] = fr
            if viewer is not None:
                images = {"left": fr.left_bgr} if fr.left_bgr is not None else {}
                viewer.on_stereo(fr.t_s, images, {"left": fr.left_detection, "right": fr.right_detection})
                if fr.estimate_m is not None:
                    viewer.on_estimate(fr.t_s, fr.estimate_m, None)

        source = VisualTarget(
            self.wc.stereo, RedBlockDetector(), localiser, reachability=reachability,
            target_filter=TargetFilter(), gaze=gaze,
            head=self.head_bus, vision_period_s=self.vision_period_s,
            far_vision_period_s=max(0.4, self.vision_period_s),
            on_frame=on_frame if (video is not None or viewer is not None) else None,
            marker_detector=MarkerDetector() if self.hand_correction else None,
            hand=HandCorrection(self.controller.kin) if self.hand_correction else None,
        )
        series_t, series_true, series_est = [], [], []
        state = {"k": 0, "moving_started": False, "bad": set(), "palm": False, "table": 0, "events": 0,
                 "touching": False, "next_video": 0.0}
        n_events0 = len(self.world.contact_events)

        def observe(t_s: float, phase: Phase, joints: dict) -> None:
            state["k"] += 1
            if viewer is not None:
                if moving_to is not None and state["k"] % 10 == 0:
                    viewer_placer["deg"] = self.placer_deg()  # the placer carries the block: read it now and then
                viewer.on_tick(t_s, joints, viewer_placer["deg"], None)
            if moving_to is not None and not state["moving_started"] and phase is not Phase.LOOK:
                state["moving_started"] = True
                try:
                    self.place(moving_to, speed_deg_s=4.0, wait=False)
                except ReachError as exc:
                    log.warning("the block stays where it is: %s", exc)
            events = self.world.contact_events[n_events0:]
            if len(events) > state["events"]:
                for c in events[state["events"]:]:
                    if c.body_a == "humanoid" and c.body_b == "placer":
                        state["touching"] = True
                state["events"] = len(events)
            if state["touching"] and state["k"] % 2 == 0:
                bad, palm, table = self.classify_contacts()
                state["bad"].update(bad)
                state["palm"] = state["palm"] or palm
                state["table"] += table
            if state["k"] % 3 == 0:
                g = self.true_grasp_point()
                b = self.world.true_block_position_root()
                series_t.append(t_s)
                series_true.append(1000.0 * float(np.linalg.norm(g - b)))
                est = source.filter.estimate(t_s)
                series_est.append(1000.0 * float(np.linalg.norm(est - b)) if est is not None else float("nan"))
            if video is not None and t_s >= state["next_video"]:
                state["next_video"] = t_s + 0.1
                video.append(self.video_frame(frames.get("last"), phase, t_s))

        self._obs = observe
        t_wall = time.perf_counter()
        self.timing.setdefault("reach", 0.0)
        try:
            res: ReachResult = self.controller.reach(source)
        finally:
            self._obs = None
        # the end state, on the simulator's truth
        g_true = self.true_grasp_point()
        block = self.world.true_block_position_root()
        joints = {n: r.value for n, r in self.joints.positions().items()}
        g_nom = self.controller.grasp_point(joints)
        g_model = g_nom + (res.hand_offset_m if res.hand_offset_m is not None else 0.0)
        est = res.target_m
        bad, palm, table = self.classify_contacts()
        state["bad"].update(bad)
        for c in self.world.contact_events[n_events0:]:
            if c.body_a == "humanoid" and c.body_b == "placer":
                if c.link_a == "l_hand" and c.link_b == "red_block":
                    palm = True
                else:
                    state["bad"].add(f"{c.link_a}/{c.link_b}")
            elif c.body_a == "humanoid" and c.body_b == "table":
                table += 1
        tracking = None
        if moving_to is not None and series_t:
            t_end = series_t[-1]
            last = [e for t, e in zip(series_t, series_true, strict=True) if t >= t_end - 1.0]
            tracking = float(np.mean(last)) if last else None
        vs = source.stats
        rec = TrialRecord(
            index=index, localiser=localiser_kind, placement_m=[float(v) for v in placement],
            outcome=res.outcome.value, message=res.message, duration_s=res.duration_s, reach_s=res.reach_started_s,
            final_mm=1000.0 * float(np.linalg.norm(g_true - block)),
            localiser_mm=1000.0 * float(np.linalg.norm(est - block)) if est is not None else float("nan"),
            arm_model_mm=1000.0 * float(np.linalg.norm(g_true - g_model)),
            controller_mm=1000.0 * float(np.linalg.norm(g_model - est)) if est is not None else float("nan"),
            nominal_arm_mm=1000.0 * float(np.linalg.norm(g_true - g_nom)),
            hand_offset_mm=None if res.hand_offset_m is None else 1000.0 * float(np.linalg.norm(res.hand_offset_m)),
            hand_samples=res.hand_samples,
            true_contacts=len(state["bad"]), contact_links=sorted(state["bad"]),
            palm_touched_block=bool(palm or state["palm"]), table_contacts=int(table + state["table"]),
            moving=moving_to is not None, tracking_last_s_mm=tracking,
            vision={"frames": vs.frames, "used": vs.used, "not_seen": vs.not_seen, "truncated": vs.truncated,
                    "occluded": vs.occluded, "extrapolated": vs.extrapolated, "gated": vs.gated,
                    "marker_seen": vs.marker_seen, "marker_used": vs.marker_used, "hidden_by_hand": vs.hidden_by_hand,
                    "wall_s": time.perf_counter() - t_wall},
            tick_ms_median=float(np.median(res.tick_ms)) if res.tick_ms.size else float("nan"),
            tick_ms_p95=float(np.percentile(res.tick_ms, 95)) if res.tick_ms.size else float("nan"),
            vision_tick_ms_median=float(np.median(res.vision_tick_ms)) if res.vision_tick_ms.size else float("nan"),
            guard_ms_median=float(np.median(res.guard_ms)) if res.guard_ms.size else float("nan"),
            look_again=self.controller.config.look_again, looks=len(res.looks),
            look_radius_mm=[lk["radius_mm"] for lk in res.looks],
            look_sigma_mm=[max(lk["sigma_mm"]) for lk in res.looks],
            fused_radius_mm=None if res.fused is None else res.fused["radius_mm"],
            fused_sigma_mm=None if res.fused is None else max(res.fused["sigma_mm"]),
            fused_committed=res.fused is not None and bool(res.fused["committed"]),
            fused_localiser_mm=None if res.fused is None else 1000.0 * float(
                np.linalg.norm(np.asarray(res.fused["position_m"]) - block)),
            series_t_s=[t - series_t[0] for t in series_t] if series_t else [],
            series_true_mm=series_true, series_est_mm=series_est,
        )
        self.last_ticks = (res.tick_ms, res.vision_tick_ms, res.guard_ms)
        log.info("trial %d %s: %s, final %.1f mm (localiser %.1f, arm model %.1f, controller %.1f), contacts %d%s",
                 index, localiser_kind, rec.outcome, rec.final_mm, rec.localiser_mm, rec.arm_model_mm,
                 rec.controller_mm, rec.true_contacts, f" {rec.contact_links}" if rec.contact_links else "")
        self.timing["reach"] += time.perf_counter() - t_wall
        t_phase = time.perf_counter()
        if reset == "teleport":
            self.teleport_ready()
        else:
            ok, bad, table = self.retreat_scored()
            rec.retreat_ok = ok
            rec.retreat_contacts = len(bad)
            rec.true_contacts += len(bad)
            rec.contact_links = sorted(set(rec.contact_links) | set(bad))
            rec.table_contacts += table
            if not ok:
                log.warning("trial %d: the arm did not get back to the ready pose", index)
            if bad:
                log.warning("trial %d: contacts during the retreat: %s", index, bad)
        self.timing["retreat"] = self.timing.get("retreat", 0.0) + time.perf_counter() - t_phase
        return rec

    # video ---------------------------------------------------------------------------------------

    def external_view(self, width: int = 480, height: int = 480) -> np.ndarray:
        """A side view of both robots from the humanoid's left, rendered from the world (BGR)."""
        import pybullet as p

        w = self.world
        w.sync()
        z0 = w.layout.root_height_m
        view = w.client.computeViewMatrix(cameraEyePosition=[-0.30, -1.05, z0 + 0.45],
                                          cameraTargetPosition=[-0.32, -0.08, z0 + 0.02],
                                          cameraUpVector=[0.0, 0.0, 1.0])
        proj = w.client.computeProjectionMatrixFOV(fov=50.0, aspect=width / height, nearVal=0.05, farVal=5.0)
        flag = p.ER_BULLET_HARDWARE_OPENGL if w.renderer == "egl" else p.ER_TINY_RENDERER
        with w.lock:
            _, _, rgba, _, _ = w.client.getCameraImage(width, height, view, proj, shadow=0, renderer=flag,
                                                       flags=p.ER_NO_SEGMENTATION_MASK)
        img = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
        return img[:, :, ::-1].copy()

    def video_frame(self, frame: Any, phase: Phase, t_s: float) -> np.ndarray:
        import cv2

        from calibrationless.vision import draw_detection

        side = self.external_view()
        if frame is not None and frame.left_bgr is not None:
            eye = draw_detection(frame.left_bgr, frame.left_detection)
            if frame.left_marker is not None:
                eye = draw_detection(eye, frame.left_marker, color=(255, 0, 255))  # the hand's marker
        else:
            eye = np.full((480, 640, 3), 255, dtype=np.uint8)
        out = np.concatenate([side, eye], axis=1)
        g = self.true_grasp_point()
        b = self.world.true_block_position_root()
        text = f"t {t_s:5.2f} s  {phase.name.lower():8s}  palm-block {1000 * np.linalg.norm(g - b):5.1f} mm"
        cv2.putText(out, text, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(out, "left eye", (490, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        return out


# --------------------------------------------------------------------------------------------------
# the command


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    add_devices_argument(ap)
    add_set_option(ap)
    ap.add_argument("--model", type=Path, help="localiser model file (train-localiser's model.json)")
    ap.add_argument("--reachability", type=Path,
                    help="reachability classifier file (default: reachability.json beside the model, if any)")
    ap.add_argument("--localiser", choices=LOCALISERS, default="learned")
    ap.add_argument("--calibration", type=Path,
                    help="calibration file: of calibrate-cameras for --localiser geometric-calibrated, of "
                         "identify-robot for --localiser geometric-identified")
    ap.add_argument("--trials", type=int, default=5)
    add_instance_seed_argument(ap, None, "the simulated robot instance (default 0)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the placements (default: the instance seed)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--moving", action="store_true", help="the placer carries the block slowly during the reach")
    ap.add_argument("--placements", choices=("reachable", "any"), default="reachable",
                    help="reachable: only placements the true arm can reach; any: unreachable ones too")
    ap.add_argument("--vision-period", type=float, default=0.1, help="s between processed stereo pairs (default 0.1)")
    ap.add_argument("--renderer", choices=("auto", "tiny", "egl"), default="auto")
    ap.add_argument("--hand-correction", action=argparse.BooleanOptionalAction, default=True,
                    help="find the marker on the hand and correct the arm model's error with it (default on)")
    ap.add_argument("--look-again", choices=LOOK_AGAIN_MODES, default="sigma",
                    help="sigma: look again from another head pose while the target's calibrated 95 %% radius "
                         "exceeds the grasp tolerance (10 mm), then commit (default); off: commit on a "
                         "steady estimate")
    ap.add_argument("--when-uncertain", choices=STILL_UNCERTAIN_POLICIES, default="reach",
                    help="with --look-again sigma, a target still over the tolerance after the last look: reach for "
                         "the looks' fusion all the same, the trial saying so (default), or give up ('uncertain')")
    ap.add_argument("--grasp-tolerance-mm", type=float, default=None,
                    help="with --look-again sigma: the 95 %% radius a target may have for the reach to commit "
                         "(default 10)")
    ap.add_argument("--video", action=argparse.BooleanOptionalAction, default=True, help="write reach.mp4")
    ap.add_argument("--plots", action=argparse.BooleanOptionalAction, default=True, help="write the PNG figures")
    add_viewer_arguments(ap)
    return ap


def check_args(args: argparse.Namespace) -> None:
    if args.instance_seed is None:
        if args.seed is not None:  # before --instance-seed existed, --seed named the robot too
            print(f"{PROG}: warning: --seed seeds the placements only; the robot instance is --instance-seed "
                  f"(using instance 0)", file=sys.stderr)
        args.instance_seed = 0
    if args.seed is None:  # one number reproduces a run: the placements follow the robot instance
        args.seed = args.instance_seed
    if args.trials < 1:
        raise UsageError(f"--trials must be >= 1 (got {args.trials})")
    tol = getattr(args, "grasp_tolerance_mm", None)
    if tol is not None and not (math.isfinite(tol) and tol > 0):
        raise UsageError(f"--grasp-tolerance-mm must be a number > 0 (got {tol})")
    if not (math.isfinite(args.vision_period) and 0.02 <= args.vision_period <= 1.0):
        raise UsageError(f"--vision-period must lie in [0.02, 1] s (got {args.vision_period})")
    try:
        check_viewer_arguments(args)
    except (ValueError, RuntimeError) as exc:
        raise UsageError(str(exc)) from None
    if args.localiser == "learned" and args.model is None:
        raise UsageError("--localiser learned needs --model FILE")
    if args.localiser == "geometric-identified" and args.calibration is None:
        raise UsageError("--localiser geometric-identified needs --calibration FILE (from identify-robot)")
    if args.localiser == "geometric-calibrated" and args.calibration is None:
        raise UsageError("--localiser geometric-calibrated needs --calibration FILE (from calibrate-cameras)")
    for opt in ("model", "reachability", "calibration"):
        p = getattr(args, opt)
        if p is not None and not p.is_file():
            raise UsageError(f"--{opt} {p}: no such file")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        probe = args.out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot write there ({exc.strerror or exc})") from None


def run(args: argparse.Namespace) -> dict:
    from calibrationless.reachability import Reachability
    from sim_devices.instance import RobotInstance

    check_args(args)
    profile = resolve_profile(load_profile(args.devices, overrides=profile_overrides(args)))
    # Refuse a mismatched model before opening anything.
    instance = RobotInstance.sample(args.instance_seed)
    model = load_learned(args.model, instance) if args.model is not None and args.localiser == "learned" else None
    if args.localiser == "geometric-identified":
        from calibrationless.identify import CalibrationFileError, IdentifiedLocaliser

        try:  # the root frame: where the identified eyes and the nominal arm chain both live
            model = IdentifiedLocaliser.load(args.calibration, frame="root")
        except CalibrationFileError as exc:
            raise UsageError(str(exc)) from None
    reach_path = args.reachability
    if reach_path is None and args.model is not None and (args.model.parent / "reachability.json").is_file():
        reach_path = args.model.parent / "reachability.json"
    reachability = Reachability.load(reach_path) if reach_path is not None else None
    calibration = None
    if args.localiser == "geometric-calibrated":
        from calibrationless.camera_calibration import CalibrationFileError, StereoCalibration

        try:
            calibration = StereoCalibration.load(args.calibration)
        except CalibrationFileError as exc:
            raise UsageError(str(exc)) from None
    if reachability is None:
        log.info("no reachability classifier: the nominal arm's own feasibility check gates the reach")
    tol_mm = args.grasp_tolerance_mm
    config = ReachConfig(when_still_uncertain=args.when_uncertain)
    if tol_mm is not None:
        config = replace(config, grasp_tolerance_m=tol_mm / 1000.0)
    session = ReachSession(profile, args.instance_seed, renderer=args.renderer, vision_period_s=args.vision_period,
                           hand_correction=args.hand_correction, config=config)
    true_reach = None
    records: list[TrialRecord] = []
    frames: list[np.ndarray] = []
    try:
        session.viewer = open_viewer(args, PROG, model=session.model,
                                     sim_truth=session.world.true_block_position_root)
        if session.instance.to_dict() != instance.to_dict():
            raise UsageError(f"{PROG}: the workcell's robot instance is not the one of --instance-seed "
                             f"{args.instance_seed}")
        loc = make_localiser(args.localiser, model, calibration, oracle_instance=session.world.instance)
        true_reach = TrueReach(session.instance, session.base, session.config)
        rng = np.random.default_rng(args.seed + 1000)  # the placements
        want = True if args.placements == "reachable" else None
        clearance = PlacerClearance(session.wc.root_T_placer_base, {**session.base, **session.ready_deg})
        placements = random_placements(args.trials, rng, true_reach, session.wc.root_T_placer_base, reachable=want,
                                       placer_ok=clearance)
        for i, (p, ok) in enumerate(placements):
            dest = moving_destination(p, rng, true_reach, placer_ok=clearance) if args.moving else None
            rec = session.trial(i, p, args.localiser, loc, reachability, moving_to=dest,
                                video=frames if (args.video and i == 0) else None, look_again=args.look_again)
            rec.message += "" if ok else " [placement out of the true arm's reach]"
            records.append(rec)
            print(f"trial {i}: {_fmt(p)} {'reachable' if ok else 'UNREACHABLE'}: {rec.outcome}, final "
                  f"{rec.final_mm:.1f} mm, contacts {rec.true_contacts}")
    finally:
        if true_reach is not None:
            true_reach.close()
        if session.viewer is not None:
            session.viewer.close()
        session.close()
    summary = summarise(records)
    log.info("wall time by part: %s", ", ".join(f"{k} {v:.1f} s" for k, v in session.timing.items()))
    out: Path = args.out
    figures = plot_results(out, records) if args.plots else []
    video = write_video(out / "reach.mp4", frames) if frames else None
    meta = {"seed": args.instance_seed, "placement_seed": args.seed, "trials": args.trials, "moving": args.moving,
            "localiser": args.localiser,
            "hand_correction": args.hand_correction,
            "model": str(args.model) if args.model else None, "reachability_model": str(reach_path) if reach_path
            else None, "pair_margins_m": session.pair_margins, "profile": getattr(profile, "label", str(profile)),
            "teleports": session.teleports}
    metrics = {"summary": summary, "meta": meta, "trials": [r.brief() for r in records]}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n", encoding="utf-8")
    report = write_report(out, summary, records, meta, figures, video)
    metrics["report"] = str(report)
    return metrics


def main(argv: list[str] | None = None) -> int:
    init_logging()
    args = build_parser().parse_args(argv)
    from calibrationless.modelfile import ModelFileError
    from drivers.profile import ProfileError

    try:
        metrics = run(args)
    except (UsageError, LocaliserChoiceError, ModelFileError, ProfileError, ReachError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    for line in table_rows(metrics["summary"]):
        print(line)
    print(f"report: {metrics['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
