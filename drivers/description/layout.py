"""The nominal workcell layout: where the table, the placer's base and the reference-point workspace
stand in the humanoid's root frame (x backward, y to the robot's right, z up; metres).

A hardware profile measures its own placer base; this is the default and the simulator's plan.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.description.spatial import rot_z, translation


@dataclass(frozen=True)
class WorkcellLayout:
    """Where things stand, in the humanoid's root frame (m).

    The table is an axis-aligned slab whose top is at ``table_top_z_m``; the Katana stands on it,
    facing the humanoid (its base +x is the root +x). ``block_workspace_*`` bound the region where
    reference points go: in front of the humanoid, visible, partly within its left arm's reach
    and within the placer's reach.
    """

    root_height_m: float = 0.60
    table_top_z_m: float = -0.10
    table_thickness_m: float = 0.04
    table_x_range_m: tuple[float, float] = (-1.00, -0.20)
    table_y_range_m: tuple[float, float] = (-0.50, 0.45)
    katana_base_xyz_m: tuple[float, float, float] = (-0.66, -0.06, -0.10)
    katana_base_yaw_deg: float = 0.0
    block_workspace_min_m: tuple[float, float, float] = (-0.50, -0.30, -0.03)
    block_workspace_max_m: tuple[float, float, float] = (-0.24, 0.16, 0.22)

    def root_T_katana_base(self) -> np.ndarray:
        return translation(*self.katana_base_xyz_m) @ rot_z(math.radians(self.katana_base_yaw_deg))

    def in_block_workspace(self, p_root: Sequence[float] | np.ndarray) -> bool:
        p = np.asarray(p_root, dtype=float).reshape(3)
        return bool(np.all(p >= self.block_workspace_min_m) and np.all(p <= self.block_workspace_max_m))


NOMINAL_LAYOUT = WorkcellLayout()
