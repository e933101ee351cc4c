"""Operational-space reaching with the humanoid's left arm, driven by the live localiser.

The controller moves the hand so that a fixed point of it, the *grasp point*, ends at the object's
estimated centre, with the palm facing up under the object:

* **Task.** The grasp point's position (3 rows of the palm Jacobian, shifted to that point) and the
  hand's orientation (3 rows): the palm normal toward ``+z`` of the root frame and the hand's axis
  (wrist -> fingertips) horizontal, pointing from the shoulder toward the target. Orientation rows
  are weighted down (``rotation_weight_m``), so that where both cannot be had the position wins.
* **Damped least squares** on the NOMINAL kinematics (``controller.kinematics``), with the damping
  raised near singularities, a null-space pull toward a preferred posture, and joint limits met by
  saturation in the null space (a joint that would pass its braking-distance limit is fixed at
  that limit and the task is re-solved with the others).
* **Smoothing.** The joint velocity asked by the least squares goes through an online ruckig
  instance (velocity interface, one update per tick) under the profile's acceleration and jerk
  limits; the positions it integrates are streamed to the arm's joint bus in position-direct mode,
  at a fixed control rate on the ``Clock``.
* **Target.** Every tick the controller asks a :class:`TargetSource`. :class:`FixedTarget` gives a
  point directly; :class:`VisualTarget` grabs stereo pairs, detects the object, runs the localiser
  on the features and the encoders, filters the estimates (:class:`TargetFilter`: median, outlier
  gate, alpha-beta tracker), asks the reachability classifier and drives the gaze. Nothing in this
  module knows the true position of anything.
* **Hand correction.** The nominal arm model puts the hand a centimetre or so from where the real
  arm has it, and no arm calibration is assumed. With a marker detector and a
  :class:`HandCorrection`, :class:`VisualTarget` also finds the marker on the hand
  (``drivers.kinematics.HandMarker``, a cube of the block's size), places it with the same
  localiser, and measures the offset between that placement and the nominal forward kinematics of
  the marker. The controller steers the nominal grasp point plus the offset onto the block's
  estimate: the arm model's error cancels, and so does the part of the localiser's error that the
  block and the nearby marker share. The offset is measured at the pre-grasp point (the hand is
  held there until it is) and kept up to date while the marker is in view; when the block hides
  it during the final close-in, the last offset is applied feed-forward.
* **Phases.** ``look`` (hold the arm, keep looking, until the estimate is steady, not an
  extrapolation, classified reachable and feasible for the nominal arm, its pre-grasp and final
  poses clear for the guard) -> ``via`` (to a point well behind and below the target) ->
  ``approach`` (to a pre-grasp point behind and below it) -> [``pregrasp``: held there until the
  hand's offset is measured, with a hand correction] -> ``close`` (slowly in to the target) ->
  ``reached`` when the (corrected) grasp point stays within tolerance of the estimate (with a hand
  correction: and the hand has been seen where it settled, unless it stays hidden); or ``timeout``,
  ``guard_stop`` (the collision guard, on the measured and braking-ahead positions),
  ``unreachable``, ``not_seen``, ``extrapolation``.

Palm-to-block distance (how a reach is scored): the distance between the grasp point (a point fixed
in the palm frame, see :class:`GraspGeometry`) and the block's centre. The grasp point lies above
the palm's surface by half the block's size plus a stand-off of 8 mm: a grasp point at the block's
centre leaves the palm just under the block's bottom face, so the palm touches the block as soon as
the hand errs a little upward and enters it only by what it errs beyond that. Touching the block
with the palm is the goal; the guard gives that pair (and the hand against the gripper right behind
the block) margins of their own, sized from the nominal capsules at the grasp, and keeps every other
pair (the arm against the placer's links, base and the table) at its margin.

Where each part lives: ``config`` (every tuned threshold, with units), ``limits``, ``grasp``, ``arm_model``
(forward kinematics and the grasp-point Jacobian), ``ik`` (damped least squares, offline IK), ``target``
(estimates and their filter), ``hand`` (the hand correction), ``vision`` (the visual target), ``stream`` (the
online ruckig smoothing), ``guarded`` (every guard check of a motion), ``phases`` (the phase machine),
``controller`` (the controller and its guarded moves), ``margins`` (the grasp pairs' guard margins).
"""

from controller.reach.arm_model import ArmModel, arm_model
from controller.reach.config import ARM, IKConfig, ReachConfig, ReachError, VisionConfig
from controller.reach.controller import ArmBus, JointReader, ReachController
from controller.reach.grasp import GraspGeometry, desired_axis, grasp_point_root, hand_axes_root
from controller.reach.guarded import BackingOut, ReachGuard
from controller.reach.hand import HandCorrection
from controller.reach.ik import IKResult, adaptive_damping, dls_solve, orientation_error, solve_ik
from controller.reach.limits import ArmLimits
from controller.reach.margins import GRASP_PAIRS, grasp_pair_margins
from controller.reach.phases import ReachRun, ReachState
from controller.reach.result import Phase, ReachOutcome, ReachResult
from controller.reach.stream import VelocityStream
from controller.reach.target import FixedTarget, TargetEstimate, TargetFilter, TargetSource
from controller.reach.vision import Classifier, JointHistory, PointLocaliser, VisionFrame, VisionStats, VisualTarget

__all__ = [
    "ARM", "GRASP_PAIRS", "ArmBus", "ArmLimits", "ArmModel", "BackingOut", "Classifier", "FixedTarget",
    "GraspGeometry", "HandCorrection", "IKConfig", "IKResult", "JointHistory", "JointReader", "Phase",
    "PointLocaliser", "ReachConfig", "ReachController", "ReachError", "ReachGuard", "ReachOutcome", "ReachResult",
    "ReachRun", "ReachState", "TargetEstimate", "TargetFilter", "TargetSource", "VelocityStream", "VisionConfig",
    "VisionFrame", "VisionStats", "VisualTarget", "adaptive_damping", "arm_model", "desired_axis", "dls_solve",
    "grasp_pair_margins", "grasp_point_root", "hand_axes_root", "orientation_error", "solve_ik",
]
