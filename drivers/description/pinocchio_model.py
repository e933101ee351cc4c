"""Forward kinematics and frame Jacobians of a URDF description, computed by pinocchio.

One configuration at a time: joint angles by URDF joint name (rad), frames by URDF link name, poses as
(4, 4) arrays in the URDF's base frame, Jacobians with rows (linear; angular) in that frame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin

from drivers.description.urdf import UrdfDocument, UrdfError

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class UrdfModel:
    """A URDF loaded by pinocchio: ``update(q)`` then frame poses and Jacobians of that configuration.

    Every revolute joint has one coordinate; ``q_index`` gives its place in pinocchio's configuration
    vector (and, the model having no other kind of joint, in its velocity vector).
    """

    def __init__(self, doc: UrdfDocument) -> None:
        self.source = doc.source
        try:
            self.model = pin.buildModelFromXML(doc.kinematics_text())
        except (RuntimeError, ValueError) as e:
            raise UrdfError(f"{doc.source}: pinocchio cannot build a model from it ({e})") from None
        self.data = self.model.createData()
        self.q_index: dict[str, int] = {}
        for jid in range(1, self.model.njoints):
            joint = self.model.joints[jid]
            if joint.nq != 1 or joint.nv != 1:
                raise UrdfError(f"{doc.source}: joint '{self.model.names[jid]}' is not a one-axis joint")
            self.q_index[self.model.names[jid]] = joint.idx_q
        self._frame_ids: dict[str, int] = {}
        self._joint_ids = {self.model.names[j]: j for j in range(1, self.model.njoints)}
        self.q = pin.neutral(self.model)
        self._jacobians = False  # whether the last update computed the joint Jacobians

    def frame_id(self, link: str) -> int:
        fid = self._frame_ids.get(link)
        if fid is None:
            if not self.model.existBodyName(link):
                raise UrdfError(f"{self.source}: no link '{link}'")
            fid = self._frame_ids[link] = self.model.getBodyId(link)
        return fid

    def joint_id(self, joint: str) -> int:
        try:
            return self._joint_ids[joint]
        except KeyError:
            raise UrdfError(f"{self.source}: no moving joint '{joint}'") from None

    def configuration(self, angles_rad: Mapping[str, float]) -> np.ndarray:
        """Pinocchio's configuration vector from angles by joint name (joints not named stay 0)."""
        q = np.zeros(self.model.nq)
        for name, v in angles_rad.items():
            q[self.q_index[name]] = v
        return q

    def update(self, q: np.ndarray, jacobians: bool = False) -> None:
        """Forward kinematics of configuration ``q``: every joint and frame placement (and, with
        ``jacobians``, every joint's Jacobian, for ``frame_jacobian``)."""
        self.q = q
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)
            pin.updateFramePlacements(self.model, self.data)
        else:
            pin.framesForwardKinematics(self.model, self.data, q)
        self._jacobians = jacobians

    def frame_pose(self, link: str) -> np.ndarray:
        """``base_T_link`` (4, 4) of the last ``update``."""
        return self.data.oMf[self.frame_id(link)].homogeneous

    def joint_pose(self, joint: str) -> np.ndarray:
        """The frame of a moving joint (its origin after its own motion) of the last ``update``."""
        return self.data.oMi[self.joint_id(joint)].homogeneous

    def frame_jacobian(self, link: str, joints: Sequence[str]) -> np.ndarray:
        """The geometric Jacobian (6, n) of the link frame's origin at the last ``update``: rows 0..2
        its linear velocity, 3..5 the angular velocity, in the base frame, per rad of each named joint."""
        if not self._jacobians:
            self.update(self.q, jacobians=True)
        jac = pin.getFrameJacobian(self.model, self.data, self.frame_id(link), _WORLD_ALIGNED)
        return jac[:, [self.q_index[n] for n in joints]]
