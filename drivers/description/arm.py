"""The arm chain one configuration at a time: forward kinematics and the grasp point's Jacobian, fast.

The control loop's path (tens of microseconds a call); the batched chains of :class:`HumanoidKinematics`
compute the same frames for many configurations, and both take their Jacobian from ``point_jacobian``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from drivers.description.humanoid import NOMINAL_HUMANOID, HumanoidGeometry
from drivers.description.names import ARM_JOINT_NAMES, HUMANOID_JOINT_NAMES, TORSO_JOINT_NAMES
from drivers.description.spatial import point_jacobian


class GraspPoint(Protocol):
    """Where a hand grasps, in the palm frame: the point (m), the palm's normal and the hand's axis."""

    grasp_point_m: Sequence[float]
    normal: Sequence[float]
    axis: Sequence[float]


class ArmModel:
    """Forward kinematics and palm Jacobian of the arm chain, one configuration at a time.

    The fast path of the control loop (a few tens of microseconds); the same chain as
    :class:`HumanoidKinematics` (iKin's torso and left-arm DH rows, joint zero
    offsets of the geometry added), checked against it in the tests. Pass a robot's true geometry
    to compute what that robot's hand really does.
    """

    def __init__(self, geom: HumanoidGeometry = NOMINAL_HUMANOID) -> None:
        self.geom = geom
        links = [*geom.torso_links, geom.arm_torso_yaw_link, *geom.left_arm_links]
        names = (*TORSO_JOINT_NAMES, *ARM_JOINT_NAMES)
        self._h0 = geom.h0_matrix()
        self._a = [lk.a_m for lk in links]
        self._d = [lk.d_m for lk in links]
        self._ca = [math.cos(lk.alpha_rad) for lk in links]
        self._sa = [math.sin(lk.alpha_rad) for lk in links]
        self._off = [lk.offset_rad + math.radians(geom.offset_deg(n)) for lk, n in zip(links, names, strict=True)]
        self._torso_idx = [HUMANOID_JOINT_NAMES.index(n) for n in TORSO_JOINT_NAMES]

    def torso_deg(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        return np.array([float(joints_deg.get(n, 0.0)) for n in TORSO_JOINT_NAMES])

    def frames(self, torso_deg: Sequence[float], arm_deg: Sequence[float]) -> list[np.ndarray]:
        """11 root frames: H0, after torso pitch, roll, yaw (shoulder base), after each arm joint (last: palm)."""
        q = [*torso_deg, *arm_deg]
        t = self._h0
        out = [t]
        for k in range(10):
            th = math.radians(q[k]) + self._off[k]
            ct, st = math.cos(th), math.sin(th)
            ca, sa, a = self._ca[k], self._sa[k], self._a[k]
            m = np.array(((ct, -st * ca, st * sa, a * ct), (st, ct * ca, -ct * sa, a * st), (0.0, sa, ca, self._d[k]),
                          (0.0, 0.0, 0.0, 1.0)))
            t = t @ m
            out.append(t)
        return out

    def palm_pose(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        return self.frames(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM_JOINT_NAMES])[-1]

    def shoulder(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The shoulder's centre (root, m)."""
        return self.frames(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM_JOINT_NAMES])[5][:3, 3]

    def task(
        self, torso_deg: Sequence[float], arm_deg: Sequence[float], grasp: GraspPoint
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(grasp point, palm normal, hand axis, Jacobian (6, 7) of the grasp point per rad, shoulder)."""
        f = self.frames(torso_deg, arm_deg)
        palm = f[-1]
        r = palm[:3, :3]
        g = palm[:3, 3] + r @ np.asarray(grasp.grasp_point_m)
        z = np.array([f[k][:3, 2] for k in range(3, 10)])
        o = np.array([f[k][:3, 3] for k in range(3, 10)])
        jac = point_jacobian(z, o, g)  # of the grasp point itself, not the palm's origin
        return g, r @ np.asarray(grasp.normal), r @ np.asarray(grasp.axis), jac, f[5][:3, 3]
