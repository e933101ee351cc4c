"""A reach workcell: the humanoid's reach controller, its collision guards and the placer that shows the block.

It readies both robots, places the block with guarded placer moves (:class:`controller.motion.GuardedMotion`),
glances at it and retreats the arm; scoring against a ground truth is the caller's (``tools/reach_demo``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.gaze import GAZE_JOINTS, GazeConfig, look_at
from controller.motion import DeviceSet, GuardedMotion
from controller.reach import (
    ARM,
    ArmLimits,
    Phase,
    ReachConfig,
    ReachController,
    ReachError,
    grasp_pair_margins,
)
from controller.safety import DEFAULT_SAFE_POSES, CollisionGuard
from controller.trajectory import MotionLimits, TrajectoryError
from drivers import description as kin
from drivers.base import DeviceState
from drivers.can_joints import ControlMode
from drivers.description import CollisionModel, PlacerKinematics

log = logging.getLogger(__name__)

# The reach posture: the torso leant 15 deg forward (inside the sampler's torso range, so the
# learned localiser sees familiar poses), the rest of the body upright.
REACH_TORSO_DEG = {"torso_pitch": 15.0, "torso_roll": 0.0, "torso_yaw": 0.0}

# The gaze during a reach keeps the block and the hand in view rather than centred: the eyes move
# only when the aim point strays this far from the image centre, and the neck stays where the
# glance put it. A still head keeps the localiser's input, and so its error, the same while the
# hand comes in (the learned localiser's error changes with the head's pose by a few mm).
REACH_GAZE = GazeConfig(deadband_px=40.0, neck_share=0.0)


@dataclass(frozen=True)
class ReachGuardMargins:
    """The collision margins of a reach (m; negative: that far inside the model's bodies is allowed)."""

    margin_m: float = 0.03  # every pair not named here
    hand_table_m: float = 0.005  # the hand is 3 cm thick, its capsule 7.5 cm
    forearm_table_m: float = 0.015  # its capsule is 4 mm fatter than the forearm
    # the pelvis' capsule is 1.2 cm fatter than its box front and back: the forearm may pass
    # closer to it than the body margin when the hand reaches low and near
    forearm_pelvis_m: float = -0.01
    # the approach: the hand may not come nearer the block and the gripper than 3 cm inside the
    # model's bodies (each over 2 cm fatter than the real ones face-on; the hand passes behind and
    # below them); closing in: as near as a grasp needs
    approach_hand_m: float = -0.03
    approach_forearm_m: float = 0.0
    placer_margin_m: float = 0.03  # the placer's own moves: every pair at this margin ...
    placer_low_margin_m: float = 0.01  # ... but the block and the gripper may come this near the table
    placer_speed_share: float = 0.6  # placer moves at this share of its speed limit on the longest motor
    placer_timeout_s: float = 60.0


class ReachSession:
    """One workcell (opened and activated by the caller), its reach controller, and the moves between reaches."""

    def __init__(
        self,
        wc: Any,
        seed: int,
        *,
        config: ReachConfig | None = None,
        vision_period_s: float = 0.1,
        hand_correction: bool = True,
        margins: ReachGuardMargins | None = None,
    ) -> None:
        self.wc = wc
        self.seed = int(seed)
        self.config = config or ReachConfig()
        self.vision_period_s = float(vision_period_s)
        self.hand_correction = bool(hand_correction)
        self.margins = m = margins or ReachGuardMargins()
        self._obs: Callable[[float, Phase, dict], None] | None = None
        if wc.placer is None:
            raise ReachError("the profile has no placer")
        self.clock = wc.clock
        self.joints = wc.joints
        self.arm_bus = self.joints.bus_for("l_elbow")
        self.head_bus = self.joints.bus_for("eyes_version")
        self._direct_mode = ControlMode.DIRECT
        self._position_mode = ControlMode.POSITION
        self.limits = ArmLimits.from_profile(wc.limits)
        self.model = CollisionModel.for_profile(wc)
        base = {n: r.value for n, r in self.joints.positions().items()}
        base.update(REACH_TORSO_DEG)
        margins_m = grasp_pair_margins(self.model, base, config=self.config, seed=self.seed)
        if self.hand_correction:
            # the nominal hand may end up to the allowance deeper in the model's block than a
            # nominal grasp puts it (the model's hand is where it is off); the gripper keeps its margin
            for pair in (("hand", "block"), ("hand_marker", "block")):
                if pair in margins_m:
                    margins_m[pair] -= self.config.hand_error_allowance_m
        margins_m[("hand", "table")] = m.hand_table_m
        margins_m[("forearm", "table")] = m.forearm_table_m
        margins_m[("forearm", "pelvis")] = m.forearm_pelvis_m
        approach = {**margins_m, ("hand", "block"): m.approach_hand_m, ("hand", "placer_gripper"): m.approach_hand_m,
                    ("forearm", "block"): m.approach_forearm_m, ("forearm", "placer_gripper"): m.approach_forearm_m}
        self.guard = CollisionGuard(self.model, margin_m=m.margin_m, pair_margins=margins_m, self_margin_m=0.0)
        self.placer_guard = CollisionGuard(self.model, margin_m=m.placer_margin_m, pair_margins={
            ("block", "table"): m.placer_low_margin_m, ("placer_gripper", "table"): m.placer_low_margin_m})
        self.approach_guard = CollisionGuard(self.model, margin_m=m.margin_m, pair_margins=approach,
                                             self_margin_m=0.0)
        self.pair_margins = {f"{a}-{b}": round(v, 4) for (a, b), v in margins_m.items()}
        try:
            # the session's guarded motion over the whole workcell: the placer's moves under the
            # placer guard (a check may name another guard, e.g. the reach's for an arm move)
            self.motion = GuardedMotion(
                DeviceSet(clock=wc.clock, joints=wc.joints, buses=dict(wc.humanoid.buses), placer=wc.placer),
                self.placer_guard,
                MotionLimits.from_profile(wc.limits, tuple(self.joints.joint_names)),
                MotionLimits.from_profile(wc.limits, kin.KATANA_MOTOR_NAMES),
                rate_hz=self.config.rate_hz,
            )
        except TrajectoryError as exc:
            raise ReachError(str(exc)) from None
        self.controller = ReachController(
            self.joints, self.arm_bus, self.clock, limits=self.limits, config=self.config,
            guards=(self.approach_guard, self.guard), placer=self.placer_deg, observer=self._observe,
        )
        self.grasp = self.controller.grasp
        # between reaches the arm waits lifted out to the side (the guard's safe pose)
        self.ready_deg = {n: float(DEFAULT_SAFE_POSES.humanoid_deg[n]) for n in ARM}
        wc.placer.move_to(kin.KATANA_PARK_DEG)
        wc.placer.wait_arrived(timeout_s=30.0)
        if not self.controller.move_arm(self.ready_deg, guard=self.guard, allow_start_violation=True):
            raise ReachError("the guard refused the move to the ready pose")
        # the torso to the reach posture, the head straight
        self.joints.move_to({**REACH_TORSO_DEG, **dict.fromkeys(kin.NECK_JOINT_NAMES, 0.0)})
        self.joints.wait_until_done(timeout_s=10.0)
        self.base = {n: r.value for n, r in self.joints.positions().items()}

    def close(self) -> None:
        self.wc.close()

    # devices -------------------------------------------------------------------------------------

    def placer_deg(self) -> dict[str, float]:
        return dict(self.wc.placer.read_positions_deg().value)

    def _observe(self, t_s: float, phase: Phase, joints: dict) -> None:
        if self._obs is not None:
            self._obs(t_s, phase, joints)

    def nominal_block_root(self) -> np.ndarray:
        """Where the placer's encoders and the nominal placer model say the block is (root, m)."""
        return self._block_of(self.placer_deg())

    def place(self, p_root: Sequence[float], speed_deg_s: float | None = None, wait: bool = True) -> None:
        """Command the placer (nominal IK through the profile's base transform) to put the block at ``p_root``.

        The move is checked with the collision guard first (as a synchronised joint move, the
        nearest model of the controller's own profile); when it would come near the humanoid, the
        placer goes through its park pose (upright over its base) instead.
        """
        base_T_root = kin.invert_transform(self.wc.root_T_placer_base)
        p = np.asarray(p_root, dtype=float)
        motors = kin.katana_ik(kin.NOMINAL_KATANA, base_T_root[:3, :3] @ p + base_T_root[:3, 3])
        self._recover_placer()
        legs = self.motion.placer_route(motors, via_deg=(dict(kin.KATANA_PARK_DEG),))
        if legs is None:
            raise ReachError(f"the placer cannot bring the block to {_fmt(self._block_of(motors))} without coming "
                             "near the humanoid")
        m = self.margins
        self.motion.move_placer_profiled(legs, speed_deg_s=speed_deg_s, speed_share=m.placer_speed_share,
                                                wait=wait, timeout_s=m.placer_timeout_s)

    def _block_of(self, motors: dict[str, float]) -> np.ndarray:
        return PlacerKinematics(kin.NOMINAL_KATANA, self.wc.root_T_placer_base).block_pose(motors)[:3, 3]

    def _recover_placer(self) -> None:
        pl = self.wc.placer
        if pl.state is DeviceState.FAULT or pl.crashed():
            pl.clear_crash()
            pl.activate()

    def glance(self) -> None:
        """Point the head at where the placer says the block is (position moves), then hand it to the servo."""
        self.head_bus.set_control_mode(self._position_mode, list(GAZE_JOINTS))
        joints = {n: r.value for n, r in self.joints.positions().items()}
        self.joints.move_to(look_at(self.nominal_block_root(), joints))
        self.joints.wait_until_done(list(GAZE_JOINTS), timeout_s=5.0)
        self.head_bus.set_control_mode(self._direct_mode, list(GAZE_JOINTS))

    def to_ready(self) -> bool:
        ok = self.controller.retreat(self.ready_deg, guard=self.guard)
        if not ok:
            log.warning("the retreat to the ready pose was stopped by the guard")
        return ok


def _fmt(p: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"
