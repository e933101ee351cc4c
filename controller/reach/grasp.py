"""Where the object should sit in the hand: the grasp point and the palm's axes, in the palm frame.

The grasp geometry of an iCub-like hand holding a block, the grasp point and hand axes in the root frame
for a palm pose, and the hand axis wanted at a target (horizontal, from the shoulder toward it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.description import HUMANOID_OUTLINE, NOMINAL_HUMANOID, NOMINAL_KATANA, HumanoidGeometry


@dataclass(frozen=True)
class GraspGeometry:
    """Where the object should end up relative to the hand, in the palm frame (metres, unit vectors).

    ``grasp_point_m``: the point that should coincide with the object's centre; ``normal``: the
    palm's normal (the side of the hand that meets the object); ``axis``: the hand's long axis from
    the wrist toward the fingertips.
    """

    grasp_point_m: tuple[float, float, float]
    normal: tuple[float, float, float]
    axis: tuple[float, float, float]

    @classmethod
    def for_block(
        cls,
        geom: HumanoidGeometry = NOMINAL_HUMANOID,
        block_size_m: float = NOMINAL_KATANA.block_size_m,
        along_m: float = 0.045,
        standoff_m: float = 0.008,
        hand_half_thickness_m: float = HUMANOID_OUTLINE["hand_half_m"][1],
    ) -> GraspGeometry:
        """The hand of an iCub-like model (a box from the wrist to just past the palm frame, 3 cm
        thick along the palm frame's y) holding a cube of ``block_size_m`` on the side facing -y of
        the palm frame (up when the hand is flat and forward, as at the home posture).

        The object's centre sits ``along_m`` from the middle of the hand toward the fingertips
        (so the hand does not reach under whatever holds the object from behind), half the block
        plus ``standoff_m`` above the palm's surface: a hand placed exactly leaves the palm that far
        under the block, and one that errs upward touches it before anything else.
        """
        last = geom.left_arm_links[-1]
        wrist = np.array([-last.a_m, 0.0, -last.d_m])  # wrist centre in the palm frame (last DH link)
        axis = -wrist / np.linalg.norm(wrist)
        normal = np.array([0.0, -1.0, 0.0])
        centre = 0.5 * wrist
        g = centre + along_m * axis + (hand_half_thickness_m + 0.5 * block_size_m + standoff_m) * normal
        return cls(tuple(float(v) for v in g), tuple(float(v) for v in normal), tuple(float(v) for v in axis))


def grasp_point_root(root_T_palm: np.ndarray, grasp: GraspGeometry) -> np.ndarray:
    """The grasp point in the root frame for a palm pose (4,4)."""
    return root_T_palm[:3, :3] @ np.asarray(grasp.grasp_point_m) + root_T_palm[:3, 3]


def hand_axes_root(root_T_palm: np.ndarray, grasp: GraspGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(palm normal, hand axis) in the root frame."""
    r = root_T_palm[:3, :3]
    return r @ np.asarray(grasp.normal), r @ np.asarray(grasp.axis)


def desired_axis(shoulder_root_m: np.ndarray, target_root_m: np.ndarray) -> np.ndarray:
    """The hand axis wanted at a target: horizontal, from the shoulder toward the target."""
    d = np.asarray(target_root_m, dtype=float) - np.asarray(shoulder_root_m, dtype=float)
    d[2] = 0.0
    n = float(np.linalg.norm(d))
    if n < 1e-6:
        return np.array([-1.0, 0.0, 0.0])  # straight ahead (root x points backward)
    return d / n

