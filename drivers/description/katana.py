"""The placer: the Katana 450's URDF chain holding the red block (``robots/katana_450.urdf``), its
forward kinematics (one configuration by pinocchio, many at once in numpy over the file's joint origins)
and the closed-form inverse kinematics that puts the block at a point.

Motor angles (``katana_m1`` .. ``katana_m5``) are the joint angles of the Katana 450 URDF
(``katana_motor1_pan_joint`` .. ``katana_motor5_wrist_roll_joint``) in degrees, i.e. the ROS
driver's angle (KNI encoder -> radians, minus pi for motors 1, 3, 4, 5, wrapped), converted to
degrees. Zero: the upper arm (link 2) horizontal along the base's +x, links 3 and 4 straight on
along it (the wrist 0.4763 m out along +x, 0.2015 m up), and the angle gripper pointing up
(+z of the base), its tool frame at (0.4763, 0, 0.352) with the base's orientation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from drivers.description.errors import KinematicsError, UnreachableError
from drivers.description.limits import KATANA_MOTOR_LIMITS_DEG
from drivers.description.names import KATANA_GRIPPER_NAME, KATANA_MOTOR_NAMES, joint_vector
from drivers.description.urdf import PLACER_CHAIN_JOINTS, PLACER_CHAIN_LINKS
from drivers.description.urdf_geometry import placer_document, placer_model


@dataclass(frozen=True)
class KatanaGeometry:
    """The Katana 450 URDF chain (lengths in m) plus the red block held in its angle gripper.

    ``base_T_tool`` = Tz(base_height) Rz(m1) Rx(pi/2) Rz(m2) Tx(link2) Rz(m3) Tx(link3) Rx(pi) Rz(m4)
    Tx(link4) RPY(pi/2, 0, -pi/2) Rz(m5) Tx(link5) Ry(pi/2). The tool frame's z axis points out of
    the gripper. The block (a cube of ``block_size_m``) is held between the fingers with its centre
    at ``block_offset_m`` along the tool z (negative: inside the fingers).
    """

    base_height_m: float = 0.2015
    link2_m: float = 0.19
    link3_m: float = 0.139
    link4_m: float = 0.1473
    link5_m: float = 0.1505
    block_size_m: float = 0.04
    block_offset_m: float = -0.01
    joint_offsets_deg: dict[str, float] = field(default_factory=dict)


NOMINAL_KATANA = KatanaGeometry()


def placer_vector(motors_deg: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
    """Katana motor angles as a (5,) array (or (N,5)); the gripper entry of a mapping is ignored."""
    return joint_vector(motors_deg, KATANA_MOTOR_NAMES, "Katana motor", ignore=(KATANA_GRIPPER_NAME,))


def katana_joint_origins(geom: KatanaGeometry) -> list[np.ndarray]:
    """Fixed transforms of the chain: parent frame -> joint k frame (before its rotation), k = 1..5,
    then wrist -> tool and tool -> block (7 transforms): the joint origins of the placer's URDF."""
    doc = placer_document(replace(geom, joint_offsets_deg={}), NOMINAL_KATANA)
    return [doc.joints[j].origin.copy() for j in PLACER_CHAIN_JOINTS]


def katana_link_frames(
    geom: KatanaGeometry, motors_deg: Mapping[str, float] | Sequence[float]
) -> list[np.ndarray]:
    """Base frames ``[base, m1 (pan), m2, m3, m4, m5 (wrist roll), tool, block]`` (8 frames).

    Frames 1..5 are the joint frames after their rotations (the URDF link frames), from pinocchio.
    """
    m = placer_model(geom, NOMINAL_KATANA)
    m.update(motors_deg)
    return [np.eye(4), *(m.pose(link) for link in PLACER_CHAIN_LINKS)]


def katana_tool_pose(geom: KatanaGeometry, motors_deg: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """``base_T_tool`` (4,4)."""
    return katana_link_frames(geom, motors_deg)[6]


def katana_block_pose(geom: KatanaGeometry, motors_deg: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """``base_T_block`` (4,4): the pose of the red block's centre in the Katana base frame."""
    return katana_link_frames(geom, motors_deg)[7]


KATANA_GRIPPER_PITCH_PREFERENCE_DEG: tuple[float, ...] = (
    0.0, -15.0, 15.0, -30.0, 30.0, -45.0, 45.0, -60.0, 60.0, -75.0, 75.0, -90.0, 90.0,
)


def katana_ik(
    geom: KatanaGeometry,
    base_p_block: Sequence[float] | np.ndarray,
    gripper_pitch_deg: float | Sequence[float] | None = None,
    limits_deg: Mapping[str, tuple[float, float]] | None = None,
    margin_deg: float = 1.0,
) -> dict[str, float]:
    """Motor angles (deg) that put the block centre at ``base_p_block`` (m, Katana base frame).

    The wrist roll stays at 0, so the angle gripper lies in the arm's vertical plane; its pitch
    (direction of the gripper: 0 = horizontal pointing away from the base, -90 = down, +90 = up)
    is tried in ``gripper_pitch_deg`` order (default: near horizontal first, which keeps the
    wrist behind the block as seen from the humanoid). Elbow-up solutions come first. Raises
    ``UnreachableError`` when no solution is at least ``margin_deg`` inside the limits.
    """
    lim = KATANA_MOTOR_LIMITS_DEG if limits_deg is None else limits_deg
    p = np.asarray(base_p_block, dtype=float).reshape(3)
    if gripper_pitch_deg is None:
        pitches = KATANA_GRIPPER_PITCH_PREFERENCE_DEG
    elif isinstance(gripper_pitch_deg, int | float):
        pitches = (float(gripper_pitch_deg),)
    else:
        pitches = tuple(float(v) for v in gripper_pitch_deg)
    off = {n: float(geom.joint_offsets_deg.get(n, 0.0)) for n in KATANA_MOTOR_NAMES}
    m1 = math.atan2(p[1], p[0])
    r = math.hypot(p[0], p[1])
    h = p[2] - geom.base_height_m
    l2, l3, l4 = geom.link2_m, geom.link3_m, geom.link4_m
    l5 = geom.link5_m + geom.block_offset_m

    def inside(name: str, deg: float) -> bool:
        lo, hi = lim[name]
        return lo + margin_deg <= deg <= hi - margin_deg

    for psi_deg in pitches:
        psi = math.radians(psi_deg)
        a4 = psi - math.pi / 2
        wr = r - l5 * math.cos(psi) - l4 * math.cos(a4)
        wh = h - l5 * math.sin(psi) - l4 * math.sin(a4)
        c3 = (wr * wr + wh * wh - l2 * l2 - l3 * l3) / (2 * l2 * l3)
        if abs(c3) > 1.0:
            continue
        for sign in (-1.0, 1.0):  # elbow up first
            m3 = sign * math.acos(c3)
            a2 = math.atan2(wh, wr) - math.atan2(l3 * math.sin(m3), l2 + l3 * math.cos(m3))
            m4 = a2 + m3 - a4
            sol_rad = (m1, a2, m3, m4, 0.0)
            sol = {}
            for name, q in zip(KATANA_MOTOR_NAMES, sol_rad, strict=True):
                deg = math.degrees(math.remainder(q, 2 * math.pi)) - off[name]
                sol[name] = deg
            if all(inside(n, v) for n, v in sol.items()):
                return sol
    raise UnreachableError(
        f"block position ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m (Katana base frame) is out of the placer's reach"
    )


class PlacerKinematics:
    """Batched frames of the Katana in the humanoid's root frame.

    Frame stack: 0 base, 1..5 after motors 1..5 (URDF link frames), 6 tool, 7 block centre; all as
    ``root_T_base @ base_T_frame`` (see :func:`katana_link_frames`).
    """

    N_FRAMES = 8
    FRAME_BASE = 0
    FRAME_TOOL = 6
    FRAME_BLOCK = 7

    def __init__(self, geom: KatanaGeometry = NOMINAL_KATANA, root_T_base: np.ndarray | None = None) -> None:
        self.geom = geom
        self.root_T_base = np.eye(4) if root_T_base is None else np.asarray(root_T_base, dtype=float)
        if self.root_T_base.shape != (4, 4) or not np.all(np.isfinite(self.root_T_base)):
            raise KinematicsError("root_T_base must be a finite (4,4) transform")
        r = self.root_T_base[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise KinematicsError("root_T_base must be a rigid transform (its rotation is not orthonormal)")
        self._origins = np.array(katana_joint_origins(geom))
        self._offsets = np.radians([float(geom.joint_offsets_deg.get(n, 0.0)) for n in KATANA_MOTOR_NAMES])

    def frames(self, motors_deg) -> np.ndarray:
        """(N, 8, 4, 4) root frames for (N,5) motor angles (or one (5,) / mapping)."""
        q = np.radians(np.atleast_2d(placer_vector(motors_deg))) + self._offsets
        n = q.shape[0]
        c, s = np.cos(q), np.sin(q)
        rz = np.zeros((n, 5, 4, 4))
        rz[..., 0, 0] = c
        rz[..., 0, 1] = -s
        rz[..., 1, 0] = s
        rz[..., 1, 1] = c
        rz[..., 2, 2] = 1.0
        rz[..., 3, 3] = 1.0
        out = np.empty((n, 8, 4, 4))
        t = np.broadcast_to(self.root_T_base, (n, 4, 4))
        out[:, 0] = t
        for k in range(5):
            t = (t @ self._origins[k]) @ rz[:, k]
            out[:, k + 1] = t
        out[:, 6] = t @ self._origins[5]
        out[:, 7] = out[:, 6] @ self._origins[6]
        return out

    def tool_pose(self, motors_deg) -> np.ndarray:
        f = self.frames(motors_deg)[:, self.FRAME_TOOL]
        return f[0] if np.ndim(motors_deg) < 2 else f

    def block_pose(self, motors_deg) -> np.ndarray:
        """``root_T_block`` (4,4): where the red block's centre is in the humanoid's root frame."""
        f = self.frames(motors_deg)[:, self.FRAME_BLOCK]
        return f[0] if np.ndim(motors_deg) < 2 else f
