"""How the reach behaves: every tuned threshold of the controller, the solver and the vision, with its unit.

``ReachConfig`` (the phases, the task, the streaming), ``IKConfig`` (the offline solver's steps and stops)
and ``VisionConfig`` (the visual target's timing and occlusion rules); defaults are the tuned values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from drivers.description import ARM_JOINT_NAMES, HUMANOID_HOME_DEG

ARM: tuple[str, ...] = ARM_JOINT_NAMES
LOOK_AGAIN_MODES = ("sigma", "off")
STILL_UNCERTAIN_POLICIES = ("reach", "give-up")


class ReachError(ValueError):
    """Bad reach input (configuration, target, devices); one line naming the problem."""


def _check(owner: str, obj: object, positive: tuple[str, ...], non_negative: tuple[str, ...]) -> None:
    for name in positive:
        v = getattr(obj, name)
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise ReachError(f"{owner}.{name}: must be a finite number > 0 (got {v!r})")
    for name in non_negative:
        v = getattr(obj, name)
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ReachError(f"{owner}.{name}: must be a finite number >= 0 (got {v!r})")


@dataclass(frozen=True)
class IKConfig:
    """The offline solver (:func:`controller.reach.ik.solve_ik`): how far one iteration goes, when it stops."""

    step_max_m: float = 0.05  # the position error asked per iteration is cut to this length
    rotation_step_max_rad: float = 0.3  # ... the orientation error to this, per axis
    joint_step_max_rad: float = 0.3  # the joint step box, per joint and iteration
    null_gain: float = 0.05  # share of the posture error pulled in per iteration (null space) ...
    null_beyond_m: float = 0.005  # ... while farther than this from the goal (near it, it would bias the solution)
    done_tolerance_share: float = 0.25  # converged: within this share of the tolerance ...
    done_step_rad: float = 1e-4  # ... and no joint steps more than this
    progress_m: float = 5e-4  # an iteration that gets closer by at least this is progress ...
    stall_iterations: int = 15  # ... and this many without it give up on the start

    def validate(self) -> IKConfig:
        _check("IKConfig", self, tuple(f.name for f in fields(self) if f.name != "stall_iterations"), ())
        if self.stall_iterations < 1:
            raise ReachError("IKConfig.stall_iterations: must be >= 1")
        return self


@dataclass(frozen=True)
class ReachConfig:
    """How the reach behaves. Distances in metres, times in seconds, angles in degrees."""

    rate_hz: float = 50.0
    timeout_s: float = 15.0  # the whole reach, looking included
    look_timeout_s: float = 6.0  # give up if no usable estimate came in this long
    lost_timeout_s: float = 1.5  # after starting, give up when the object is not seen this long
    approach_speed_m_s: float = 0.3
    close_speed_m_s: float = 0.08
    position_gain_per_s: float = 4.0
    rotation_gain_per_s: float = 3.0
    max_angular_speed_rad_s: float = 1.2
    rotation_weight_m: float = 0.08  # 1 rad of orientation error weighs as much as this many metres
    damping_m: float = 0.01  # least-squares damping far from singularities
    damping_max_m: float = 0.06  # ... raised to this at a singularity
    singular_value_threshold: float = 0.04
    null_gain_per_s: float = 0.6  # pull toward the preferred posture, in the null space of the task
    joint_margin_deg: float = 2.0  # distance kept from the joint limits
    velocity_scale: float = 0.9  # share of the joint speed limits the reach uses
    acceleration_scale: float = 0.8
    pregrasp_back_m: float = 0.05  # pre-grasp: this far back along the hand axis ...
    pregrasp_below_m: float = 0.035  # ... and this far below the target
    pregrasp_tolerance_m: float = 0.012
    # The way in: first down beside the workspace (toward root y = side_y_m, left of it for the left
    # arm; None: straight to the next waypoint), then to a point via_below_m under the pre-grasp point,
    # then to the pre-grasp point; neither lower than via_min_z_m (the grasp point's height: the hand
    # is 3.5 cm under it and the table top 10 cm below root).
    side_y_m: float | None = -0.40
    via_below_m: float = 0.03
    via_min_z_m: float = 0.01
    via_tolerance_m: float = 0.03
    tolerance_m: float = 0.003  # nominal grasp point to the estimate, to call the reach done
    orientation_tolerance_deg: float = 25.0
    orientation_deadband_deg: float = 5.0  # closer than this to the wanted orientation is good enough
    settle_s: float = 0.15  # within tolerance and nearly still for this long
    settle_speed_deg_s: float = 2.0
    steady_frames: int = 3  # consecutive usable estimates needed before starting
    feasibility_check: bool = True  # nominal IK check of the target before starting
    # With a hand correction the nominal arm need only come this near the target (the arm model's
    # error that the correction takes out), and waits at the pre-grasp point at most this long for it.
    hand_error_allowance_m: float = 0.015
    pregrasp_hold_s: float = 1.5
    guard_every: int = 1  # guard checks every this many ticks
    placer_period_s: float = 0.05  # how often the placer's measured position is refreshed
    preferred_deg: Mapping[str, float] = field(default_factory=lambda: {n: HUMANOID_HOME_DEG[n] for n in ARM})
    # The feasibility check: the pre-grasp point need only be solved this closely (the hand passes
    # through it) and at this orientation; the target at least this closely, whatever the tolerance.
    pregrasp_check_tolerance_m: float = 0.02
    pregrasp_check_orientation_deg: float = 35.0
    target_check_min_tolerance_m: float = 0.002
    refused_again_within_m: float = 0.01  # a target this near one just refused is refused without solving
    # A waypoint is passed when the hand is near it, or when it has not come waypoint_progress_m
    # nearer for waypoint_stall_s (as near as the arm gets).
    waypoint_progress_m: float = 0.003
    waypoint_stall_s: float = 0.4
    side_reached_within_m: float = 0.07  # beside the workspace: this near side_y_m (and at the via height)
    pregrasp_stall_tolerance_m: float = 0.03  # a stalled approach this near the pre-grasp point counts
    command_limit_margin_deg: float = 0.1  # set points stay this far inside the joint range
    backing_out_slack_m: float = 0.002  # backing out of a margin: a pair may get this much closer
    retrace_settled_deg: float = 0.3  # the retrace starts once the arm is this near the last set point ...
    retrace_max_offset_deg: float = 2.0  # ... and refuses if it is farther than this from it
    retreat_tolerance_m: float = 0.02  # the straight move back to the pre-grasp point when no retrace
    hand_waypoint_tolerance_factor: float = 2.0  # move_hand passes intermediate waypoints this much looser
    # Looking again: with look_again "sigma", a target whose calibrated uncertainty (the radius holding
    # 95 % of the localiser's errors, fused over the looks so far) exceeds grasp_tolerance_m (the reach
    # criterion, 10 mm) is looked at again from another head pose before the reach commits, at most
    # max_looks looks in all; "off": the reach commits on a steady estimate, whatever its uncertainty.
    look_again: str = "sigma"
    grasp_tolerance_m: float = 0.010
    max_looks: int = 3
    # still too uncertain after the last look: "reach" commits to the looks' fusion all the same (the best
    # estimate there is; the result says it was over the tolerance), "give-up" ends the reach "uncertain"
    when_still_uncertain: str = "reach"
    ik: IKConfig = field(default_factory=IKConfig)

    def validate(self) -> ReachConfig:
        positive = (
            "rate_hz", "timeout_s", "look_timeout_s", "lost_timeout_s", "approach_speed_m_s", "close_speed_m_s",
            "position_gain_per_s", "rotation_gain_per_s", "max_angular_speed_rad_s", "damping_m", "damping_max_m",
            "singular_value_threshold", "velocity_scale", "acceleration_scale", "pregrasp_tolerance_m",
            "tolerance_m", "orientation_tolerance_deg", "placer_period_s",
            "pregrasp_check_tolerance_m", "pregrasp_check_orientation_deg", "target_check_min_tolerance_m",
            "waypoint_stall_s", "retrace_max_offset_deg", "retrace_settled_deg", "retreat_tolerance_m",
            "hand_waypoint_tolerance_factor", "grasp_tolerance_m",
        )
        non_negative = (
            "rotation_weight_m", "null_gain_per_s", "joint_margin_deg", "pregrasp_back_m",
            "orientation_deadband_deg", "pregrasp_below_m", "settle_s", "settle_speed_deg_s",
            "via_below_m", "via_tolerance_m", "hand_error_allowance_m", "pregrasp_hold_s",
            "refused_again_within_m", "waypoint_progress_m", "side_reached_within_m", "pregrasp_stall_tolerance_m",
            "command_limit_margin_deg", "backing_out_slack_m",
        )
        _check("ReachConfig", self, positive, non_negative)
        if self.velocity_scale > 1 or self.acceleration_scale > 1:
            raise ReachError("ReachConfig.velocity_scale and acceleration_scale: must be <= 1")
        if self.side_y_m is not None and not math.isfinite(self.side_y_m):
            raise ReachError(f"ReachConfig.side_y_m: must be finite or None (got {self.side_y_m!r})")
        if self.steady_frames < 1 or self.guard_every < 1:
            raise ReachError("ReachConfig: steady_frames and guard_every must be >= 1")
        if self.look_again not in LOOK_AGAIN_MODES:
            raise ReachError(f"ReachConfig.look_again: must be one of {', '.join(LOOK_AGAIN_MODES)} "
                             f"(got {self.look_again!r})")
        if self.when_still_uncertain not in STILL_UNCERTAIN_POLICIES:
            raise ReachError(f"ReachConfig.when_still_uncertain: must be one of {', '.join(STILL_UNCERTAIN_POLICIES)} "
                             f"(got {self.when_still_uncertain!r})")
        if not isinstance(self.max_looks, int) or self.max_looks < 1:
            raise ReachError(f"ReachConfig.max_looks: must be an integer >= 1 (got {self.max_looks!r})")
        unknown = set(self.preferred_deg) - set(ARM)
        if unknown:
            raise ReachError(f"ReachConfig.preferred_deg: not left-arm joints: {sorted(unknown)}")
        if not isinstance(self.ik, IKConfig):
            raise ReachError(f"ReachConfig.ik: expected an IKConfig (got {type(self.ik).__name__})")
        self.ik.validate()
        return self


@dataclass(frozen=True)
class VisionConfig:
    """How :class:`controller.reach.vision.VisualTarget` uses the cameras (seconds, metres, pixels, shares)."""

    vision_period_s: float = 0.1  # a new stereo pair this often ...
    far_vision_period_s: float | None = None  # ... or this often while the hand is on its way (None: the same)
    grab_timeout_s: float = 0.2  # wait this long for a pair before trying again next period
    occlusion_ratio: float = 0.6  # a blob below this share of the recent median area is partly hidden
    area_window: int = 9  # the recent blob areas kept for that median ...
    area_min_count: int = 3  # ... and how many are needed before it judges
    abort_share: float = 0.4  # default abort threshold: this share of the reach threshold
    dropout_periods: float = 2.5  # a good estimate stays usable this many vision periods without a new one
    hand_gaze_weight: float = 0.3  # the gaze aims this share of the way from the block toward the hand marker
    touch_gap_px: float = 2.0  # the block and marker blobs meet when closer than this
    joint_history_s: float = 1.0  # encoders kept to read back those of an image's exposure
    hidden_hold_s: float = 8.0  # how long an estimate is held while the hand hides the block
    # a hidden object's measurement is still used when the tracked object moves faster than this,
    # or lands farther than this from the held estimate (it moved, more than the hand pulls) ...
    hidden_speed_m_s: float = 0.005
    hidden_gate_m: float = 0.015
    hidden_area_ratio: float = 0.9  # ... and its blob has not shrunk below this share of the recent median
    # Looking again from another head pose: the k-th look turns the neck by the k-th of these shares of
    # the head turn toward the estimate (from a straight neck; the localiser's training poses use 0.4-1.0,
    # the glance 0.7), the eyes centre and verge on it, all within the joint limits; the head goes there
    # at relook_speed_deg_s and is still for relook_settle_s before the new look's pairs count.
    relook_neck_shares: tuple[float, ...] = (1.0, 0.4, 0.85)
    relook_speed_deg_s: float = 20.0
    relook_settle_s: float = 0.2

    def validate(self) -> VisionConfig:
        if not (math.isfinite(self.vision_period_s) and self.vision_period_s > 0):
            raise ReachError(f"VisualTarget: vision_period_s must be > 0 (got {self.vision_period_s})")
        far = self.far_vision_period_s
        if far is not None and not (math.isfinite(far) and far >= self.vision_period_s):
            raise ReachError("VisualTarget: far_vision_period_s must be >= vision_period_s")
        if not 0.0 <= self.hand_gaze_weight < 1.0:
            raise ReachError("VisualTarget: hand_gaze_weight must lie in [0, 1)")
        _check("VisionConfig", self, ("grab_timeout_s", "dropout_periods", "joint_history_s"),
               ("occlusion_ratio", "abort_share", "touch_gap_px", "hidden_hold_s", "hidden_speed_m_s",
                "hidden_gate_m", "hidden_area_ratio"))
        if self.area_window < 1 or self.area_min_count < 1:
            raise ReachError("VisionConfig: area_window and area_min_count must be >= 1")
        _check("VisionConfig", self, ("relook_speed_deg_s",), ("relook_settle_s",))
        for share in self.relook_neck_shares:
            if not (isinstance(share, int | float) and 0.0 <= share <= 1.0):
                raise ReachError(f"VisionConfig.relook_neck_shares: each must lie in [0, 1] (got {share!r})")
        return self
