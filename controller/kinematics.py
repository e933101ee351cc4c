"""Control-side kinematics: batched forward kinematics, the arm Jacobian, and collision geometry.

Built on the nominal robot description of :mod:`drivers.kinematics` (iKin's DH tables for the iCub
v2, the Katana 450 URDF chain). Everything here is vectorised over configurations: a collision check
of a whole trajectory computes the frames of every sample in a handful of array operations.

* :class:`HumanoidKinematics` — frames of the left-arm chain and of the head (eye chain up to the
  neck yaw), the palm pose and the palm Jacobian (position and orientation rows; arm joints, and
  optionally the torso) for the reach controller.
* :class:`PlacerKinematics` — the Katana's frames, tool and block poses in the humanoid's root
  frame, through the configured ``root_T_base`` (the placer-to-humanoid base transform of the
  device profile).
* :class:`CollisionModel` — capsules attached to those frames approximating the humanoid (torso,
  shoulders, head, neck, upper arm, forearm, hand) and the Katana (base, links, gripper, block),
  plus the table as a box; :meth:`CollisionModel.capsules` turns measured (or planned) joint
  positions into capsule end points in the root frame.

Joint angles are degrees at the interfaces, in the orders ``HUMANOID_JOINT_NAMES`` and
``KATANA_MOTOR_NAMES`` when given as arrays, or as mappings by name (missing humanoid joints are 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from drivers.kinematics import (
    ARM_JOINT_NAMES,
    HUMANOID_JOINT_NAMES,
    KATANA_GRIPPER_NAME,
    KATANA_MOTOR_NAMES,
    NOMINAL_HAND_MARKER,
    NOMINAL_HUMANOID,
    NOMINAL_KATANA,
    NOMINAL_LAYOUT,
    TORSO_JOINT_NAMES,
    DHLink,
    HumanoidGeometry,
    KatanaGeometry,
    KinematicsError,
    WorkcellLayout,
    katana_joint_origins,
)

_H_INDEX = {n: i for i, n in enumerate(HUMANOID_JOINT_NAMES)}
# The robot models whose nominal geometry this module holds (names as device profiles give them).
SUPPORTED_HUMANOID_MODELS: tuple[str, ...] = ("icub-v2",)
SUPPORTED_PLACER_MODELS: tuple[str, ...] = ("katana-450-6m90a",)
_P_INDEX = {n: i for i, n in enumerate(KATANA_MOTOR_NAMES)}


# --------------------------------------------------------------------------------------------------
# joint vectors


def humanoid_vector(joints_deg: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
    """Humanoid joint angles as a (16,) array (or (N,16) from a 2-D array) in canonical order."""
    if isinstance(joints_deg, Mapping):
        out = np.zeros(len(HUMANOID_JOINT_NAMES))
        for name, v in joints_deg.items():
            i = _H_INDEX.get(name)
            if i is None:
                raise KinematicsError(f"unknown humanoid joint '{name}'")
            out[i] = float(v)
    else:
        out = np.asarray(joints_deg, dtype=float)
        if out.shape[-1] != len(HUMANOID_JOINT_NAMES):
            raise KinematicsError(
                f"expected {len(HUMANOID_JOINT_NAMES)} humanoid joint angles, got shape {out.shape}"
            )
    if not np.all(np.isfinite(out)):
        raise KinematicsError("humanoid joint angles must be finite")
    return out


def placer_vector(motors_deg: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
    """Katana motor angles as a (5,) array (or (N,5)); the gripper entry of a mapping is ignored."""
    if isinstance(motors_deg, Mapping):
        out = np.zeros(len(KATANA_MOTOR_NAMES))
        for name, v in motors_deg.items():
            if name == KATANA_GRIPPER_NAME:
                continue
            i = _P_INDEX.get(name)
            if i is None:
                raise KinematicsError(f"unknown Katana motor '{name}'")
            out[i] = float(v)
    else:
        out = np.asarray(motors_deg, dtype=float)
        if out.shape[-1] != len(KATANA_MOTOR_NAMES):
            raise KinematicsError(f"expected {len(KATANA_MOTOR_NAMES)} Katana motor angles, got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise KinematicsError("Katana motor angles must be finite")
    return out


# --------------------------------------------------------------------------------------------------
# batched chains


class DHChain:
    """A DH chain ``H0 * prod(H_i)`` evaluated for many configurations at once."""

    def __init__(self, h0: np.ndarray, links: Sequence[DHLink]) -> None:
        self.h0 = np.asarray(h0, dtype=float)
        self.n_links = len(links)
        self._a = np.array([lk.a_m for lk in links])
        self._d = np.array([lk.d_m for lk in links])
        self._ca = np.cos([lk.alpha_rad for lk in links])
        self._sa = np.sin([lk.alpha_rad for lk in links])
        self._offset = np.array([lk.offset_rad for lk in links])

    def link_matrices(self, q_rad: np.ndarray) -> np.ndarray:
        """(N, L, 4, 4) link transforms for joint angles (N, L)."""
        th = q_rad + self._offset
        ct, st = np.cos(th), np.sin(th)
        m = np.zeros(th.shape + (4, 4))
        m[..., 0, 0] = ct
        m[..., 0, 1] = -st * self._ca
        m[..., 0, 2] = st * self._sa
        m[..., 0, 3] = self._a * ct
        m[..., 1, 0] = st
        m[..., 1, 1] = ct * self._ca
        m[..., 1, 2] = -ct * self._sa
        m[..., 1, 3] = self._a * st
        m[..., 2, 1] = self._sa
        m[..., 2, 2] = self._ca
        m[..., 2, 3] = self._d
        m[..., 3, 3] = 1.0
        return m

    def frames(self, q_rad: np.ndarray) -> np.ndarray:
        """(N, L+1, 4, 4): ``[H0, H0 H1, ..., H0 H1 .. HL]`` for joint angles (N, L)."""
        q = np.atleast_2d(q_rad)
        links = self.link_matrices(q)
        out = np.empty((q.shape[0], self.n_links + 1, 4, 4))
        out[:, 0] = self.h0
        for k in range(self.n_links):
            out[:, k + 1] = out[:, k] @ links[:, k]
        return out


# --------------------------------------------------------------------------------------------------
# humanoid


class HumanoidKinematics:
    """Batched frames, palm pose and Jacobian of a :class:`HumanoidGeometry` (nominal by default).

    Frame stack (index: meaning), used by the collision model:
    arm chain 0 H0, 1 torso pitch, 2 torso roll, 3 shoulder base (after torso yaw), 4..9 after
    shoulder pitch .. wrist pitch, 10 palm; head chain 11 H0, 12 torso pitch, 13 torso roll,
    14 neck base (after torso yaw), 15 neck pitch, 16 neck roll, 17 head (after neck yaw).
    """

    ARM_FRAMES = slice(0, 11)
    HEAD_FRAMES = slice(11, 18)
    N_FRAMES = 18
    FRAME_SHOULDER_BASE = 3
    FRAME_SHOULDER = 5  # after shoulder roll: the centre of the shoulder
    FRAME_ELBOW = 7
    FRAME_WRIST = 9
    FRAME_PALM = 10
    FRAME_NECK_BASE = 14
    FRAME_HEAD = 17

    def __init__(self, geom: HumanoidGeometry = NOMINAL_HUMANOID) -> None:
        self.geom = geom
        h0 = geom.h0_matrix()
        self.arm_chain = DHChain(h0, [*geom.torso_links, geom.arm_torso_yaw_link, *geom.left_arm_links])
        self.head_chain = DHChain(h0, [*geom.torso_links, geom.eye_torso_yaw_link, *geom.neck_links])
        arm_names = (*TORSO_JOINT_NAMES, *ARM_JOINT_NAMES)
        head_names = (*TORSO_JOINT_NAMES, "neck_pitch", "neck_roll", "neck_yaw")
        self._arm_idx = np.array([_H_INDEX[n] for n in arm_names])
        self._head_idx = np.array([_H_INDEX[n] for n in head_names])
        self._arm_off = np.radians([geom.offset_deg(n) for n in arm_names])
        self._head_off = np.radians([geom.offset_deg(n) for n in head_names])

    def frames(self, joints_deg) -> np.ndarray:
        """(N, 18, 4, 4) root frames of the frame stack for (N,16) joint angles (or one (16,) / mapping)."""
        q = np.radians(np.atleast_2d(humanoid_vector(joints_deg)))
        arm = self.arm_chain.frames(q[:, self._arm_idx] + self._arm_off)
        head = self.head_chain.frames(q[:, self._head_idx] + self._head_off)
        return np.concatenate([arm, head], axis=1)

    def arm_frames(self, joints_deg) -> np.ndarray:
        """(N, 11, 4, 4): the arm chain's frames, as ``drivers.kinematics.link_frames_arm``."""
        q = np.radians(np.atleast_2d(humanoid_vector(joints_deg)))
        return self.arm_chain.frames(q[:, self._arm_idx] + self._arm_off)

    def palm_pose(self, joints_deg) -> np.ndarray:
        """``root_T_palm`` (4,4) for one configuration, or (N,4,4) for (N,16) angles."""
        f = self.arm_frames(joints_deg)[:, -1]
        return f[0] if np.ndim(joints_deg) < 2 else f

    def head_pose(self, joints_deg) -> np.ndarray:
        """``root_T_head`` (4,4): the frame after the neck yaw (as ``head_center_pose``)."""
        q = np.radians(np.atleast_2d(humanoid_vector(joints_deg)))
        f = self.head_chain.frames(q[:, self._head_idx] + self._head_off)[:, -1]
        return f[0] if np.ndim(joints_deg) < 2 else f

    def palm_pose_and_jacobian(self, joints_deg, include_torso: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``root_T_palm`` (4,4) and the geometric Jacobian (6,7), or (6,10) with the torso.

        Rows 0..2: linear velocity of the palm origin in root; rows 3..5: angular velocity in root;
        columns per rad of the arm joints (``ARM_JOINT_NAMES``), preceded by the torso joints
        (``TORSO_JOINT_NAMES``: pitch, roll, yaw) when ``include_torso``.
        """
        frames = self.arm_frames(joints_deg)[0]
        p_e = frames[-1, :3, 3]
        first = 0 if include_torso else 3
        z = frames[first:10, :3, 2]  # joint of link k rotates about z of the frame before it
        o = frames[first:10, :3, 3]
        jac = np.empty((6, 10 - first))
        jac[:3] = np.cross(z, p_e - o).T
        jac[3:] = z.T
        return frames[-1], jac

    def arm_jacobian(self, joints_deg, include_torso: bool = False) -> np.ndarray:
        return self.palm_pose_and_jacobian(joints_deg, include_torso)[1]


# --------------------------------------------------------------------------------------------------
# placer


class PlacerKinematics:
    """Batched frames of the Katana in the humanoid's root frame.

    Frame stack: 0 base, 1..5 after motors 1..5 (URDF link frames), 6 tool, 7 block centre; all as
    ``root_T_base @ base_T_frame`` (see ``drivers.kinematics.katana_link_frames``).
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


# --------------------------------------------------------------------------------------------------
# collision geometry


@dataclass(frozen=True)
class CapsuleSpec:
    """A capsule between two points, each fixed in a frame of its robot's frame stack.

    ``frame_a``/``frame_b`` index the frame stack of ``robot`` ("humanoid" or "placer");
    ``point_a_m``/``point_b_m`` are in those frames. A sphere is a capsule with equal end points.
    ``group`` names the body part for pair rules ("arm", "hand", "head", "torso", "placer_link",
    "placer_base", "gripper", "block").
    """

    name: str
    robot: str
    group: str
    frame_a: int
    point_a_m: tuple[float, float, float]
    frame_b: int
    point_b_m: tuple[float, float, float]
    radius_m: float


@dataclass(frozen=True)
class BoxSpec:
    """A box fixed in the root frame: ``root_T_box`` is its centre pose, ``half_extents_m`` its half sizes."""

    name: str
    root_T_box: np.ndarray
    half_extents_m: tuple[float, float, float]
    group: str = "table"


_O = (0.0, 0.0, 0.0)


def table_box(layout: WorkcellLayout = NOMINAL_LAYOUT, name: str = "table") -> BoxSpec:
    """The table slab of a layout as a box in the root frame."""
    (x0, x1), (y0, y1) = layout.table_x_range_m, layout.table_y_range_m
    t = layout.table_thickness_m
    pose = np.eye(4)
    pose[:3, 3] = (0.5 * (x0 + x1), 0.5 * (y0 + y1), layout.table_top_z_m - 0.5 * t)
    return BoxSpec(name, pose, (0.5 * abs(x1 - x0), 0.5 * abs(y1 - y0), 0.5 * t))


def _attach(frames_zero: np.ndarray, frame: int, point_root) -> tuple[float, float, float]:
    """A root-frame point of the zero pose, expressed in one of the frames of that pose."""
    local = np.linalg.solve(frames_zero[frame], np.append(np.asarray(point_root, dtype=float), 1.0))
    return (float(local[0]), float(local[1]), float(local[2]))


def _capsule(name, robot, group, frames_zero, frame_a, pa_root, frame_b, pb_root, radius_m) -> CapsuleSpec:
    return CapsuleSpec(name, robot, group, frame_a, _attach(frames_zero, frame_a, pa_root), frame_b,
                       _attach(frames_zero, frame_b, pb_root), radius_m)


# Extra radius over the outline of each body, so that the capsules enclose it with some tolerance.
BODY_PADDING_M = 0.004

# The humanoid's outline (m): an iCub-like upper body, the sizes a model of the robot gives.
HUMANOID_OUTLINE = {
    "pelvis_half_m": (0.045, 0.075, 0.035),  # box on the root frame, centre at root z = -0.02
    "pole_radius_m": 0.03,  # the support column below the pelvis, 3 cm behind the root
    "waist_radius_m": 0.045,
    "chest_half_m": (0.05, 0.07, 0.08),  # box on the chest, its top 3 cm above the shoulder base
    "neck_radius_m": 0.02,
    "head_half_m": (0.055, 0.065, 0.065),  # box behind the eyes, centre 2 cm above them
    "eye_radius_m": 0.012,
    "shoulder_radius_m": 0.032,
    "upper_arm_radius_m": 0.028,
    "elbow_radius_m": 0.027,
    "forearm_radius_m": 0.024,
    "hand_half_m": (0.0375, 0.015, 0.03),  # box from the wrist to past the palm frame
}


def humanoid_capsules(
    geom: HumanoidGeometry = NOMINAL_HUMANOID, padding_m: float = BODY_PADDING_M
) -> list[CapsuleSpec]:
    """Capsules enclosing an iCub-like upper body, attached to :class:`HumanoidKinematics` frames.

    Each part of :data:`HUMANOID_OUTLINE` is laid out in the root frame at the zero pose and fixed to
    the frame of the link that carries it: pelvis and support column (root), waist (after torso
    pitch), chest (two capsules, after torso yaw), neck (from the chest to after the neck roll),
    head with the eyes (after the neck yaw), shoulder, upper arm with the elbow, forearm, hand and
    the marker cube on the hand (``drivers.kinematics.HandMarker``, in the hand's group).
    A box is enclosed by a capsule along one of its axes whose radius is the half diagonal of the
    other two.
    """
    o = HUMANOID_OUTLINE
    hk = HumanoidKinematics
    f = HumanoidKinematics(geom.with_joint_offsets({})).frames(np.zeros(len(HUMANOID_JOINT_NAMES)))[0]
    arm = f[hk.ARM_FRAMES]
    pad = padding_m
    out = []

    def cap(name, group, fa, pa, fb, pb, r):
        out.append(_capsule(name, "humanoid", group, f, fa, pa, fb, pb, r + pad))

    px, py, pz = o["pelvis_half_m"]
    cap("pelvis", "torso", 0, (0.0, -py, -0.02), 0, (0.0, py, -0.02), math.hypot(px, pz))
    cap("pole", "torso", 0, (0.03, 0.0, -0.08), 0, (0.03, 0.0, -0.56), o["pole_radius_m"])
    cap("waist", "torso", 1, (0.0, 0.0, 0.0), 1, (0.0, 0.0, 0.04), o["waist_radius_m"])
    cx, cy, cz = o["chest_half_m"]
    top = arm[hk.FRAME_SHOULDER_BASE][2, 3] + 0.03
    for side, y in (("l", -0.5 * cy), ("r", 0.5 * cy)):
        # two vertical capsules, each enclosing one half (in y) of the chest box
        cap(f"chest_{side}", "torso", hk.FRAME_NECK_BASE, (0.0, y, top - 2 * cz), hk.FRAME_NECK_BASE,
            (0.0, y, top), math.hypot(cx, 0.5 * cy))
    neck_base = f[hk.FRAME_NECK_BASE][:3, 3]
    cap("neck", "head", hk.FRAME_NECK_BASE, neck_base - (0, 0, 0.03), hk.HEAD_FRAMES.start + 5,
        neck_base + (0, 0, 0.03), o["neck_radius_m"] + 0.005)
    hx, hy, hz = o["head_half_m"]
    eye_x = f[hk.FRAME_HEAD][0, 3]
    head_c = f[hk.FRAME_HEAD][:3, 3]
    centre = np.array([eye_x + o["eye_radius_m"] + 0.004 + hx, head_c[1], head_c[2] + 0.02])
    # along y; the radius also takes in the eyes in front of the box
    eye_reach = math.hypot(centre[0] - eye_x + o["eye_radius_m"], centre[2] - head_c[2])
    cap("head", "head", hk.FRAME_HEAD, centre - (0, hy, 0), hk.FRAME_HEAD, centre + (0, hy, 0),
        max(math.hypot(hx, hz), eye_reach))
    shoulder, elbow, wrist = arm[4][:3, 3], arm[6][:3, 3], arm[8][:3, 3]
    cap("shoulder", "arm", 4, shoulder, 4, shoulder, o["shoulder_radius_m"])
    # the elbow ball sits on the upper arm's end point (fixed in both the upper arm and elbow frames)
    cap("upper_arm", "arm", 6, shoulder, 6, elbow, max(o["upper_arm_radius_m"], o["elbow_radius_m"]))
    cap("forearm", "arm", 8, elbow, 8, wrist, o["forearm_radius_m"])
    palm = arm[hk.FRAME_PALM]
    ax = palm[:3, 3] - wrist
    ax /= np.linalg.norm(ax)
    mid = 0.5 * (wrist + palm[:3, 3])
    bx, by, bz = o["hand_half_m"]
    cap("hand", "hand", hk.FRAME_PALM, mid - bx * ax, hk.FRAME_PALM, mid + bx * ax, math.hypot(by, bz))
    # the marker cube on the palm (drivers.kinematics.HandMarker), along its x axis
    mk = palm @ NOMINAL_HAND_MARKER.matrix()
    half = 0.5 * NOMINAL_HAND_MARKER.size_m
    cap("hand_marker", "hand", hk.FRAME_PALM, mk[:3, 3] - half * mk[:3, 0], hk.FRAME_PALM, mk[:3, 3] + half * mk[:3, 0],
        math.hypot(half, half))
    return out


# The Katana's outline (m).
KATANA_OUTLINE = {
    "column_radius_m": 0.05,  # the static column, from 5 cm above the plate to under the turret
    "turret_radius_m": 0.048,  # the pan link, the top 7 cm of the base height
    "plate_half_m": (0.08, 0.08, 0.025),  # the foot plate on the table
    "link2_radius_m": 0.033,
    "link3_radius_m": 0.03,
    "link4_radius_m": 0.027,
    "gripper_body_half_m": (0.015, 0.028, 0.006),  # across the gripper's end, before the block
    "finger_reach_m": 0.0394,  # from the block centre to the farthest finger corner
}


def placer_capsules(
    geom: KatanaGeometry = NOMINAL_KATANA, padding_m: float = BODY_PADDING_M
) -> list[CapsuleSpec]:
    """Capsules enclosing the Katana 450 (column, links 2-4, gripper) and the block with the fingers.

    Attached to :class:`PlacerKinematics` frames (the URDF link frames). The block's sphere also
    takes in the finger tips around it, so that a pair rule for the block covers what the hand can
    touch there; the gripper capsule ends just before the block.
    """
    o = KATANA_OUTLINE
    f = PlacerKinematics(geom).frames(np.zeros(len(KATANA_MOTOR_NAMES)))[0]
    p = [fr[:3, 3] for fr in f]
    bh = geom.base_height_m
    pad = padding_m
    tool = f[PlacerKinematics.FRAME_TOOL]
    z = tool[:3, 2]
    block_c = p[PlacerKinematics.FRAME_BLOCK]
    gx, gy, gz = o["gripper_body_half_m"]
    body_end = block_c - z * (0.5 * geom.block_size_m + 0.012)
    block_r = max(0.5 * math.sqrt(3.0) * geom.block_size_m, o["finger_reach_m"])
    out = [
        _capsule("placer_base", "placer", "placer_base", f, 0, (0.0, 0.0, 0.05), 0, (0.0, 0.0, bh),
                 max(o["column_radius_m"], o["turret_radius_m"]) + pad),
        _capsule("placer_link2", "placer", "placer_link", f, 2, p[2], 2, p[3], o["link2_radius_m"] + pad),
        _capsule("placer_link3", "placer", "placer_link", f, 3, p[3], 3, p[4], o["link3_radius_m"] + pad),
        _capsule("placer_link4", "placer", "placer_link", f, 4, p[4], 4, p[5], o["link4_radius_m"] + pad),
        _capsule("placer_gripper", "placer", "gripper", f, 5, p[5], 5, body_end - z * gz,
                 max(math.hypot(gx, gy), 0.024) + pad),
        _capsule("block", "placer", "block", f, 5, block_c, 5, block_c, block_r + pad),
    ]
    return out


def placer_plate_box(root_T_base: np.ndarray, name: str = "placer_plate") -> BoxSpec:
    """The Katana's foot plate (static, on the table) as a box in the root frame."""
    hx, hy, hz = KATANA_OUTLINE["plate_half_m"]
    pose = np.asarray(root_T_base, dtype=float) @ np.array(
        [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, hz], [0, 0, 0, 1.0]]
    )
    return BoxSpec(name, pose, (hx + BODY_PADDING_M, hy + BODY_PADDING_M, hz + BODY_PADDING_M), group="placer_base")


@dataclass
class CollisionModel:
    """The geometric model of both robots and the table: kinematics plus capsules and boxes."""

    humanoid: HumanoidKinematics
    placer: PlacerKinematics
    humanoid_capsules: list[CapsuleSpec]
    placer_capsules: list[CapsuleSpec]
    boxes: list[BoxSpec] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = [c.name for c in self.capsules_specs] + [b.name for b in self.boxes]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise KinematicsError(f"collision model: duplicate body names {sorted(dup)}")
        for c in self.humanoid_capsules:
            if c.robot != "humanoid" or not (0 <= c.frame_a < HumanoidKinematics.N_FRAMES) or not (
                0 <= c.frame_b < HumanoidKinematics.N_FRAMES
            ):
                raise KinematicsError(f"capsule {c.name}: not a humanoid capsule on humanoid frames")
        for c in self.placer_capsules:
            if c.robot != "placer" or not (0 <= c.frame_a < PlacerKinematics.N_FRAMES) or not (
                0 <= c.frame_b < PlacerKinematics.N_FRAMES
            ):
                raise KinematicsError(f"capsule {c.name}: not a placer capsule on placer frames")
        for c in self.capsules_specs:
            if not (math.isfinite(c.radius_m) and c.radius_m >= 0):
                raise KinematicsError(f"capsule {c.name}: radius_m {c.radius_m} must be >= 0")
        for b in self.boxes:
            if np.asarray(b.root_T_box).shape != (4, 4) or min(b.half_extents_m) <= 0:
                raise KinematicsError(f"box {b.name}: needs a (4,4) pose and positive half extents")
        self._compile()

    @classmethod
    def nominal(
        cls,
        root_T_placer_base: np.ndarray,
        table: BoxSpec | None = None,
        humanoid_geom: HumanoidGeometry = NOMINAL_HUMANOID,
        placer_geom: KatanaGeometry = NOMINAL_KATANA,
    ) -> CollisionModel:
        """The model from nominal kinematics, a placer base transform and an optional table box."""
        return cls(
            HumanoidKinematics(humanoid_geom),
            PlacerKinematics(placer_geom, root_T_placer_base),
            humanoid_capsules(humanoid_geom),
            placer_capsules(placer_geom),
            ([] if table is None else [table]) + [placer_plate_box(root_T_placer_base)],
        )

    @classmethod
    def from_layout(
        cls,
        layout: WorkcellLayout = NOMINAL_LAYOUT,
        humanoid_geom: HumanoidGeometry = NOMINAL_HUMANOID,
        placer_geom: KatanaGeometry = NOMINAL_KATANA,
        root_T_placer_base: np.ndarray | None = None,
    ) -> CollisionModel:
        """The nominal model of a workcell layout (its table and placer base; the base may be overridden
        by a measured ``root_T_placer_base``, as a device profile gives it)."""
        base = layout.root_T_katana_base() if root_T_placer_base is None else root_T_placer_base
        return cls.nominal(base, table_box(layout), humanoid_geom, placer_geom)

    @classmethod
    def for_profile(cls, profile, layout: WorkcellLayout = NOMINAL_LAYOUT) -> CollisionModel:
        """The nominal model for a device profile or a ``Workcell`` (anything with ``model``,
        ``placer_model`` and ``root_T_placer_base``): its measured placer base, the layout's table.

        Only the models this module describes are accepted; another robot needs its own geometry.
        """
        model = getattr(profile, "model", None)
        placer_model = getattr(profile, "placer_model", None)
        if model not in SUPPORTED_HUMANOID_MODELS:
            raise KinematicsError(f"collision model: humanoid model {model!r} is not one of "
                                  f"{', '.join(SUPPORTED_HUMANOID_MODELS)}")
        if placer_model not in SUPPORTED_PLACER_MODELS:
            raise KinematicsError(f"collision model: placer model {placer_model!r} is not one of "
                                  f"{', '.join(SUPPORTED_PLACER_MODELS)}")
        return cls.from_layout(layout, root_T_placer_base=np.asarray(profile.root_T_placer_base, dtype=float))

    @property
    def capsules_specs(self) -> list[CapsuleSpec]:
        return [*self.humanoid_capsules, *self.placer_capsules]

    @property
    def capsule_names(self) -> list[str]:
        return [c.name for c in self.capsules_specs]

    def _compile(self) -> None:
        specs = self.capsules_specs
        nh = HumanoidKinematics.N_FRAMES
        # One frame stack per configuration: humanoid frames, then placer frames.
        self._fa = np.array([c.frame_a + (nh if c.robot == "placer" else 0) for c in specs])
        self._fb = np.array([c.frame_b + (nh if c.robot == "placer" else 0) for c in specs])
        self._pa = np.array([[*c.point_a_m, 1.0] for c in specs])
        self._pb = np.array([[*c.point_b_m, 1.0] for c in specs])
        self.radii_m = np.array([c.radius_m for c in specs])
        self.groups = [c.group for c in specs]
        self.robots = [c.robot for c in specs]

    def frames(self, humanoid_deg, placer_deg) -> np.ndarray:
        """(N, 26, 4, 4): the humanoid's 18 frames then the placer's 8, per configuration."""
        fh = self.humanoid.frames(humanoid_deg)
        fp = self.placer.frames(placer_deg)
        if fh.shape[0] != fp.shape[0]:
            if fh.shape[0] == 1:
                fh = np.broadcast_to(fh, (fp.shape[0],) + fh.shape[1:])
            elif fp.shape[0] == 1:
                fp = np.broadcast_to(fp, (fh.shape[0],) + fp.shape[1:])
            else:
                raise KinematicsError(f"{fh.shape[0]} humanoid configurations for {fp.shape[0]} placer ones")
        return np.concatenate([fh, fp], axis=1)

    def capsules(self, humanoid_deg, placer_deg) -> tuple[np.ndarray, np.ndarray]:
        """Capsule end points in the root frame: (p0, p1), each (N, C, 3), in ``capsule_names`` order."""
        p0, p1 = self.capsules_soa(humanoid_deg, placer_deg)
        return np.moveaxis(p0, 0, -1), np.moveaxis(p1, 0, -1)

    def capsules_soa(self, humanoid_deg, placer_deg) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`capsules`, coordinates first: (p0, p1), each (3, N, C)."""
        f = self.frames(humanoid_deg, placer_deg)
        p0 = np.einsum("ncij,cj->inc", f[:, self._fa, :3, :], self._pa)
        p1 = np.einsum("ncij,cj->inc", f[:, self._fb, :3, :], self._pb)
        return p0, p1
