"""Whether the placer may carry the block to a point: its move from park, judged by the collision guard.

Nominal models only (the layout's placer base, the nominal Katana): what the workcell would check before moving,
used to draw placements the placer can serve while the humanoid waits at its ready pose.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from drivers import description as kin


class PlacerClearance:
    """Whether the placer can bring the block to a point from its park pose while the humanoid waits
    at its ready pose, as the collision guard judges a synchronised joint move (nominal models)."""

    def __init__(self, root_T_placer_base: np.ndarray, humanoid_deg: dict[str, float]) -> None:
        from controller.safety import CollisionGuard
        from drivers.description import CollisionModel

        model = CollisionModel.from_layout(root_T_placer_base=np.asarray(root_T_placer_base, dtype=float))
        self.guard = placer_move_guard(CollisionGuard, model)
        self.base_T_root = kin.invert_transform(np.asarray(root_T_placer_base, dtype=float))
        self.humanoid = {n: float(v) for n, v in humanoid_deg.items() if n in kin.HUMANOID_JOINT_NAMES}

    def motors(self, p_root: Sequence[float]) -> dict[str, float]:
        p = np.asarray(p_root, dtype=float)
        return kin.katana_ik(kin.NOMINAL_KATANA, self.base_T_root[:3, :3] @ p + self.base_T_root[:3, 3])

    def clear(self, a: dict[str, float], b: dict[str, float]) -> bool:
        from controller.trajectory import MotionLimits, plan

        names = list(kin.KATANA_MOTOR_NAMES)
        lim = MotionLimits.from_tables(names, kin.KATANA_MOTOR_LIMITS_DEG, kin.KATANA_MAX_SPEED_DEG_S,
                                       kin.KATANA_MAX_ACCEL_DEG_S2, {n: 10.0 * v for n, v in
                                                                    kin.KATANA_MAX_ACCEL_DEG_S2.items()})
        move = plan(lim, [a[n] for n in names], [b[n] for n in names], label="placer")
        return self.guard.check_plan(self.humanoid, move, humanoid_pose=self.humanoid, placer_pose=a).ok

    def __call__(self, p_root: Sequence[float]) -> bool:
        try:
            m = self.motors(p_root)
        except kin.UnreachableError:
            return False
        return self.clear(dict(kin.KATANA_PARK_DEG), m)


def placer_move_guard(guard_cls: Any, model: Any) -> Any:
    """The guard for the placer's own moves: every pair at the full margin (the block and the gripper
    may come nearer the table, which they must to reach the lowest points)."""
    return guard_cls(model, margin_m=0.03, pair_margins={("block", "table"): 0.01, ("placer_gripper", "table"): 0.01})
