"""The arm chain one configuration at a time: forward kinematics and the grasp point's Jacobian, fast.

The control loop's path: the palm frame and its Jacobian come from the URDF model (pinocchio, some
20 microseconds a call); the batched chains of :class:`HumanoidKinematics` compute the DH frames of
many configurations at once for the collision guard.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from drivers.description.chains import chain_frames
from drivers.description.humanoid import NOMINAL_HUMANOID, HumanoidGeometry
from drivers.description.names import ARM_JOINT_NAMES, TORSO_JOINT_NAMES
from drivers.description.urdf_geometry import humanoid_model

_TASK_JOINTS = (*TORSO_JOINT_NAMES, *ARM_JOINT_NAMES)


class GraspPoint(Protocol):
    """Where a hand grasps, in the palm frame: the point (m), the palm's normal and the hand's axis."""

    grasp_point_m: Sequence[float]
    normal: Sequence[float]
    axis: Sequence[float]


class ArmModel:
    """Forward kinematics and palm Jacobian of the arm chain, one configuration at a time.

    The fast path of the control loop: the humanoid's URDF (the nominal file, edited by the geometry's
    zero offsets and link errors) through pinocchio. Pass a robot's true geometry to compute what that
    robot's hand really does. ``frames`` gives the DH frames of the chain (as :func:`link_frames_arm`).
    """

    def __init__(self, geom: HumanoidGeometry = NOMINAL_HUMANOID) -> None:
        self.geom = geom
        self._model = humanoid_model(geom, NOMINAL_HUMANOID)
        self._urdf = self._model.urdf
        self._qi = np.array([self._urdf.q_index[n] for n in _TASK_JOINTS])
        self._palm = self._urdf.frame_id("l_palm")
        self._shoulder = self._urdf.joint_id("l_shoulder_yaw")  # its origin: the shoulder's centre
        self._h0 = geom.h0_matrix()
        self._links = [*geom.torso_links, geom.arm_torso_yaw_link, *geom.left_arm_links]
        self._off = np.radians([geom.offset_deg(n) for n in _TASK_JOINTS])

    def torso_deg(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        return np.array([float(joints_deg.get(n, 0.0)) for n in TORSO_JOINT_NAMES])

    def frames(self, torso_deg: Sequence[float], arm_deg: Sequence[float]) -> list[np.ndarray]:
        """11 root frames: H0, after torso pitch, roll, yaw (shoulder base), after each arm joint (last: palm)."""
        return chain_frames(self._h0, self._links, np.radians([*torso_deg, *arm_deg]) + self._off)

    def _update(self, torso_deg: Sequence[float], arm_deg: Sequence[float], jacobians: bool) -> None:
        q = np.zeros(self._urdf.model.nq)
        q[self._qi] = np.radians([*torso_deg, *arm_deg])
        self._urdf.update(q, jacobians)

    def palm_pose(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        self._update(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM_JOINT_NAMES], False)
        return self._urdf.data.oMf[self._palm].homogeneous

    def shoulder(self, joints_deg: Mapping[str, float]) -> np.ndarray:
        """The shoulder's centre (root, m)."""
        self._update(self.torso_deg(joints_deg), [float(joints_deg[n]) for n in ARM_JOINT_NAMES], False)
        return self._urdf.data.oMi[self._shoulder].translation.copy()

    def task(
        self, torso_deg: Sequence[float], arm_deg: Sequence[float], grasp: GraspPoint
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(grasp point, palm normal, hand axis, Jacobian (6, 7) of the grasp point per rad, shoulder)."""
        self._update(torso_deg, arm_deg, True)
        data = self._urdf.data
        palm = data.oMf[self._palm]
        r, o = palm.rotation, palm.translation
        g = o + r @ np.asarray(grasp.grasp_point_m)
        jac = self._urdf.frame_jacobian("l_palm", ARM_JOINT_NAMES)
        # of the grasp point itself, not the palm's origin: v_g = v_o + w x (g - o) = v_o - [g - o]x w
        dx, dy, dz = g - o
        jac[:3] -= np.array(((0.0, -dz, dy), (dz, 0.0, -dx), (-dy, dx, 0.0))) @ jac[3:]
        shoulder = data.oMi[self._shoulder].translation.copy()
        return g, r @ np.asarray(grasp.normal), r @ np.asarray(grasp.axis), jac, shoulder
