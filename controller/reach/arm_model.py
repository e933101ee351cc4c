"""The arm's forward kinematics and grasp-point Jacobian, one configuration at a time (the control loop's fast path).

``ArmModel`` is the reach's whole view of the arm chain (torso and left arm, nominal or a robot's true
geometry); everything else in the reach asks it for frames, the palm pose, the shoulder and the task Jacobian.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from controller.reach.config import ARM, ReachError
from controller.reach.grasp import GraspGeometry
from controller.reach.vectors import cross3
from drivers.kinematics import HUMANOID_JOINT_NAMES, NOMINAL_HUMANOID, TORSO_JOINT_NAMES, HumanoidGeometry


class ArmModel:
    """Forward kinematics and palm Jacobian of the arm chain, one configuration at a time.

    The fast path of the control loop (a few tens of microseconds); the same chain as
    ``controller.kinematics.HumanoidKinematics`` (iKin's torso and left-arm DH rows, joint zero
    offsets of the geometry added), checked against it in the tests. Pass a robot's true geometry
    to compute what that robot's hand really does.
    """

    def __init__(self, geom: HumanoidGeometry = NOMINAL_HUMANOID) -> None:
        self.geom = geom
        links = [*geom.torso_links, geom.arm_torso_yaw_link, *geom.left_arm_links]
        names = (*TORSO_JOINT_NAMES, *ARM)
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
        return self.frames(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM])[-1]

    def shoulder(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The shoulder's centre (root, m)."""
        return self.frames(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM])[5][:3, 3]

    def task(
        self, torso_deg: Sequence[float], arm_deg: Sequence[float], grasp: GraspGeometry
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(grasp point, palm normal, hand axis, Jacobian (6, 7) of the grasp point per rad, shoulder)."""
        f = self.frames(torso_deg, arm_deg)
        palm = f[-1]
        r = palm[:3, :3]
        g = palm[:3, 3] + r @ np.asarray(grasp.grasp_point_m)
        z = np.array([f[k][:3, 2] for k in range(3, 10)])
        o = np.array([f[k][:3, 3] for k in range(3, 10)])
        jac = np.empty((6, 7))
        jac[:3] = cross3(z, g - o).T  # linear velocity of the grasp point itself
        jac[3:] = z.T
        return g, r @ np.asarray(grasp.normal), r @ np.asarray(grasp.axis), jac, f[5][:3, 3]


def arm_model(kinematics: ArmModel | HumanoidGeometry | None) -> ArmModel:
    """The model for ``kinematics``: itself, one of a robot's geometry, or the nominal one (None)."""
    if kinematics is None:
        return ArmModel()
    if isinstance(kinematics, ArmModel):
        return kinematics
    if isinstance(kinematics, HumanoidGeometry):
        return ArmModel(kinematics)
    raise ReachError(f"kinematics: expected an ArmModel or a HumanoidGeometry, got {type(kinematics).__name__}")

