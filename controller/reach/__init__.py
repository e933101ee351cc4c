"""Operational-space reaching with the humanoid's left arm, driven by the live localiser.

The grasp point of the hand goes to the object's estimated centre, the palm up under it, through look, side,
via, approach, [pre-grasp hold], close phases, under the collision guard; how it works: ``docs/reach.md``.

Where each part lives: ``config`` (every tuned threshold, with units), ``limits``, ``grasp``, ``arm_model``
(forward kinematics and the grasp-point Jacobian), ``ik`` (damped least squares, offline IK), ``target``
(estimates and their filter), ``hand`` (the hand correction), ``vision`` (the visual target), ``stream`` (the
online ruckig smoothing), ``guarded`` (every guard check of a motion), ``phases`` (the phase machine),
``controller`` (the controller and its guarded moves), ``margins`` (the grasp pairs' guard margins), ``looks``
(looking again while the target is too uncertain, and fusing the looks).
"""

from controller.reach.arm_model import ArmModel, arm_model
from controller.reach.config import (
    ARM,
    LOOK_AGAIN_MODES,
    STILL_UNCERTAIN_POLICIES,
    IKConfig,
    ReachConfig,
    ReachError,
    VisionConfig,
)
from controller.reach.controller import ArmBus, JointReader, ReachController
from controller.reach.grasp import GraspGeometry, desired_axis, grasp_point_root, hand_axes_root
from controller.reach.guarded import ReachGuard
from controller.reach.hand import HandCorrection
from controller.reach.ik import IKResult, adaptive_damping, dls_solve, orientation_error, solve_ik
from controller.reach.limits import ArmLimits
from controller.reach.looks import FusedLooks, Look, fuse_looks
from controller.reach.margins import GRASP_PAIRS, grasp_pair_margins
from controller.reach.phases import ReachRun, ReachState
from controller.reach.result import Phase, ReachOutcome, ReachResult
from controller.reach.stream import VelocityStream
from controller.reach.target import FixedTarget, TargetEstimate, TargetFilter, TargetSource
from controller.reach.vision import Classifier, JointHistory, PointLocaliser, VisionFrame, VisionStats, VisualTarget

__all__ = [
    "ARM", "GRASP_PAIRS", "LOOK_AGAIN_MODES", "STILL_UNCERTAIN_POLICIES",
    "ArmBus", "ArmLimits", "ArmModel", "Classifier", "FixedTarget",
    "FusedLooks", "Look", "fuse_looks",
    "GraspGeometry", "HandCorrection", "IKConfig", "IKResult", "JointHistory", "JointReader", "Phase",
    "PointLocaliser", "ReachConfig", "ReachController", "ReachError", "ReachGuard", "ReachOutcome", "ReachResult",
    "ReachRun", "ReachState", "TargetEstimate", "TargetFilter", "TargetSource", "VelocityStream", "VisionConfig",
    "VisionFrame", "VisionStats", "VisualTarget", "adaptive_damping", "arm_model", "desired_axis", "dls_solve",
    "grasp_pair_margins", "grasp_point_root", "hand_axes_root", "orientation_error", "solve_ik",
]
