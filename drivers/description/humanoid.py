"""The humanoid: an iCub v2 upper body as iKin's DH tables describe it (torso, neck, eyes, left arm),
its eye, head and palm poses and the palm Jacobian (pinocchio on its URDF, ``robots/icub_v2.urdf``),
the DH frames of many configurations at once, and the marker cube on its hand.

Root frame (the paper's CSWorld): x backward, y to the robot's right, z up. The true angle of a
joint is the commanded (encoder) angle plus ``joint_offsets_deg[name]``; besides the canonical
names the offsets may hold ``left_eye_pan``, ``right_eye_pan``, ``left_eye_tilt`` and
``right_eye_tilt``: per-eye misalignments on top of the shared eye joints (a camera mounted
slightly crooked in its eyeball). Eye pans: ``left = version + vergence / 2``,
``right = version - vergence / 2``. Eye frames are optical frames (z forward, x image-right,
y image-down). :class:`HumanoidKinematics` evaluates the chains for many configurations at once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from drivers.description.chains import DHChain, DHLink, chain_frames
from drivers.description.errors import KinematicsError, UnknownJointError
from drivers.description.limits import HUMANOID_JOINT_LIMITS_DEG
from drivers.description.names import (
    ARM_JOINT_NAMES,
    EYE_OFFSET_NAMES,
    HUMANOID_JOINT_NAMES,
    NECK_JOINT_NAMES,
    TORSO_JOINT_NAMES,
    joint_vector,
)
from drivers.description.urdf_geometry import HumanoidUrdf, humanoid_model

_H_INDEX = {n: i for i, n in enumerate(HUMANOID_JOINT_NAMES)}

_H0_V2 = ((0.0, -1.0, 0.0, 0.0), (0.0, 0.0, -1.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def _lim(name: str) -> tuple[float, float]:
    return HUMANOID_JOINT_LIMITS_DEG[name]


_PI2 = math.pi / 2


@dataclass(frozen=True)
class HumanoidGeometry:
    """An iCub v2 upper body as iKin describes it, plus per-joint zero offsets.

    ``torso_links`` are chain links 0 and 1 (pitch, roll), shared by every chain. Link 2 (torso
    yaw) ends where the chain continues, so it has a variant per chain: ``eye_torso_yaw_link`` (eye
    v2.x) and ``arm_torso_yaw_link`` (left arm v2). ``neck_links`` are pitch, roll, yaw (v2.x);
    ``left_eye_links`` / ``right_eye_links`` are (tilt, pan) with tilt d = -0.034 / +0.034 m;
    ``left_arm_links`` are the 7 arm links ending in the palm frame.
    """

    h0: tuple[tuple[float, ...], ...] = _H0_V2
    torso_links: tuple[DHLink, DHLink] = (
        DHLink(0.032, 0.0, _PI2, 0.0, *_lim("torso_pitch")),
        DHLink(0.0, -0.0055, _PI2, -_PI2, *_lim("torso_roll")),
    )
    eye_torso_yaw_link: DHLink = DHLink(0.0, -0.2233, -_PI2, -_PI2, *_lim("torso_yaw"))
    arm_torso_yaw_link: DHLink = DHLink(0.0233647, -0.1433, -_PI2, math.radians(105.0), *_lim("torso_yaw"))
    neck_links: tuple[DHLink, DHLink, DHLink] = (
        DHLink(0.0095, 0.0, _PI2, _PI2, *_lim("neck_pitch")),
        DHLink(0.0, 0.0, -_PI2, -_PI2, *_lim("neck_roll")),
        DHLink(-0.0509, 0.08205, -_PI2, _PI2, *_lim("neck_yaw")),
    )
    left_eye_links: tuple[DHLink, DHLink] = (
        DHLink(0.0, -0.034, -_PI2, 0.0, *_lim("eyes_tilt")),
        DHLink(0.0, 0.0, _PI2, -_PI2, -50.0, 50.0),
    )
    right_eye_links: tuple[DHLink, DHLink] = (
        DHLink(0.0, 0.034, -_PI2, 0.0, *_lim("eyes_tilt")),
        DHLink(0.0, 0.0, _PI2, -_PI2, -50.0, 50.0),
    )
    left_arm_links: tuple[DHLink, ...] = (
        DHLink(0.0, 0.10774, -_PI2, _PI2, *_lim("l_shoulder_pitch")),
        DHLink(0.0, 0.0, _PI2, -_PI2, *_lim("l_shoulder_roll")),
        DHLink(0.015, 0.15228, -_PI2, math.radians(75.0), *_lim("l_shoulder_yaw")),
        DHLink(-0.015, 0.0, _PI2, 0.0, *_lim("l_elbow")),
        DHLink(0.0, 0.1413, _PI2, -_PI2, *_lim("l_wrist_prosup")),
        DHLink(0.0, 0.0, _PI2, _PI2, *_lim("l_wrist_pitch")),
        DHLink(0.0625, -0.02598, 0.0, 0.0, *_lim("l_wrist_yaw")),
    )
    joint_offsets_deg: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        known = set(HUMANOID_JOINT_NAMES) | set(EYE_OFFSET_NAMES)
        for name in self.joint_offsets_deg:
            if name not in known:
                raise UnknownJointError(f"joint offset for unknown joint '{name}'")

    def h0_matrix(self) -> np.ndarray:
        return np.array(self.h0, dtype=float)

    def offset_deg(self, name: str) -> float:
        return float(self.joint_offsets_deg.get(name, 0.0))

    def with_joint_offsets(self, offsets_deg: Mapping[str, float]) -> HumanoidGeometry:
        return replace(self, joint_offsets_deg=dict(offsets_deg))

    # chain descriptions: (links, true joint angles in deg) ---------------------------------------

    def eye_chain(self, joints_deg: Mapping[str, float], eye: str) -> tuple[list[DHLink], list[float]]:
        """The 8 links of an eye chain and the true angle (deg) of each link's joint."""
        j = _joints(joints_deg)
        if eye == "left":
            pan = j["eyes_version"] + j["eyes_vergence"] / 2.0
            eye_links = self.left_eye_links
        elif eye == "right":
            pan = j["eyes_version"] - j["eyes_vergence"] / 2.0
            eye_links = self.right_eye_links
        else:
            raise KinematicsError(f"eye must be 'left' or 'right', not {eye!r}")
        o = self.offset_deg
        q = [j[n] + o(n) for n in TORSO_JOINT_NAMES]
        q += [j[n] + o(n) for n in NECK_JOINT_NAMES]
        q.append(j["eyes_tilt"] + o("eyes_tilt") + o(f"{eye}_eye_tilt"))
        # a vergence offset is split between the eyes like the command itself
        half_verg = 0.5 * o("eyes_vergence") if eye == "left" else -0.5 * o("eyes_vergence")
        q.append(pan + o("eyes_version") + half_verg + o(f"{eye}_eye_pan"))
        links = [*self.torso_links, self.eye_torso_yaw_link, *self.neck_links, *eye_links]
        return links, q

    def arm_chain(self, joints_deg: Mapping[str, float]) -> tuple[list[DHLink], list[float]]:
        """The 10 links of the left arm chain (3 torso + 7 arm) and the true joint angles (deg)."""
        j = _joints(joints_deg)
        q = [j[n] + self.offset_deg(n) for n in (*TORSO_JOINT_NAMES, *ARM_JOINT_NAMES)]
        links = [*self.torso_links, self.arm_torso_yaw_link, *self.left_arm_links]
        return links, q


NOMINAL_HUMANOID = HumanoidGeometry()

def _joints(joints_deg: Mapping[str, float]) -> dict[str, float]:
    out = dict.fromkeys(HUMANOID_JOINT_NAMES, 0.0)
    for name, value in joints_deg.items():
        if name not in out:
            raise UnknownJointError(f"unknown humanoid joint '{name}'")
        out[name] = float(value)
    return out


def link_frames_eye(geom: HumanoidGeometry, joints_deg: Mapping[str, float], eye: str) -> list[np.ndarray]:
    """Root frames of the eye chain: ``[H0, after torso pitch, ..., after eye pan]`` (9 frames)."""
    links, q_deg = geom.eye_chain(joints_deg, eye)
    return chain_frames(geom.h0_matrix(), links, np.radians(q_deg))


def _urdf(geom: HumanoidGeometry) -> HumanoidUrdf:
    return humanoid_model(geom, NOMINAL_HUMANOID)


def eye_pose(geom: HumanoidGeometry, joints_deg: Mapping[str, float], eye: str) -> np.ndarray:
    """``root_T_eye`` (4,4): the optical frame of one eye (z forward, x image-right, y image-down), the
    URDF's ``left_camera`` / ``right_camera``."""
    if eye not in ("left", "right"):
        raise KinematicsError(f"eye must be 'left' or 'right', not {eye!r}")
    m = _urdf(geom)
    m.update(joints_deg)
    return m.pose(f"{eye}_camera")


def head_center_pose(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> np.ndarray:
    """``root_T_head``: the frame after the neck yaw link (the cyclopean base of both eyes), the URDF's
    ``head_center``."""
    m = _urdf(geom)
    m.update(joints_deg)
    return m.pose("head_center")


def link_frames_arm(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> list[np.ndarray]:
    """Root frames of the left arm chain: ``[H0, after torso pitch, ..., palm]`` (11 frames).

    Frame 3 is the shoulder base (after torso yaw), 4..9 the successive arm frames, 10 the palm.
    """
    links, q_deg = geom.arm_chain(joints_deg)
    return chain_frames(geom.h0_matrix(), links, np.radians(q_deg))


def palm_pose(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> np.ndarray:
    """``root_T_palm`` (4,4) of the left hand (the URDF's ``l_palm``)."""
    m = _urdf(geom)
    m.update(joints_deg)
    return m.pose("l_palm")


def arm_jacobian(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> np.ndarray:
    """Geometric Jacobian (6,7) of the palm w.r.t. the 7 left-arm joints in rad.

    Rows 0..2: linear velocity of the palm origin in root; rows 3..5: angular velocity in root.
    """
    m = _urdf(geom)
    m.update(joints_deg, jacobians=True)
    return m.jacobian("l_palm", ARM_JOINT_NAMES)


def humanoid_vector(joints_deg: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
    """Humanoid joint angles as a (16,) array (or (N,16) from a 2-D array) in canonical order."""
    return joint_vector(joints_deg, HUMANOID_JOINT_NAMES, "humanoid joint")


@dataclass(frozen=True)
class HandMarker:
    """A coloured cube fixed on the palm side of the left hand, for the cameras to find the hand.

    It is the block's size, so that a localiser trained on block detections locates it as well;
    it sits on the palm's surface toward the wrist, clear of where a held block goes.
    ``palm_T_marker`` (4,4) is the cube's pose in the palm frame (the last arm DH frame): its x
    along the hand (wrist -> fingertips), its y along the palm frame's y (the palm faces -y).
    ``centre_palm_m`` is the point a localiser's estimate stands for.
    """

    palm_T_marker: tuple[tuple[float, ...], ...]
    size_m: float

    @property
    def centre_palm_m(self) -> tuple[float, float, float]:
        return (self.palm_T_marker[0][3], self.palm_T_marker[1][3], self.palm_T_marker[2][3])

    def matrix(self) -> np.ndarray:
        return np.array(self.palm_T_marker, dtype=float)

    @classmethod
    def on_palm(
        cls,
        geom: HumanoidGeometry | None = None,
        size_m: float = 0.04,
        along_m: float = -0.0175,
        hand_half_length_m: float = 0.0375,
        hand_half_thickness_m: float = 0.015,
    ) -> HandMarker:
        """The cube on the palm's surface, its centre ``along_m`` from the middle of the hand (a box
        ``2 * hand_half_length_m`` long from the wrist to just past the palm frame) toward the
        fingertips: the default puts its back face flush with the hand's back end."""
        geom = geom or HumanoidGeometry()
        last = geom.left_arm_links[-1]
        wrist = np.array([-last.a_m, 0.0, -last.d_m])  # wrist centre in the palm frame
        x = -wrist / np.linalg.norm(wrist)
        y = np.array([0.0, 1.0, 0.0])
        z = np.cross(x, y)
        centre = 0.5 * wrist + along_m * x - (hand_half_thickness_m + 0.5 * size_m) * y
        if along_m - 0.5 * size_m < -hand_half_length_m - 1e-9:
            raise KinematicsError("HandMarker.on_palm: the cube would stick out behind the hand")
        t = np.eye(4)
        t[:3, :3] = np.column_stack([x, y, z])
        t[:3, 3] = centre
        return cls(tuple(tuple(float(v) for v in row) for row in t), float(size_m))


NOMINAL_HAND_MARKER = HandMarker.on_palm()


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
        head_names = (*TORSO_JOINT_NAMES, *NECK_JOINT_NAMES)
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
        """(N, 11, 4, 4): the arm chain's frames, as :func:`link_frames_arm`."""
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
        m = _urdf(self.geom)
        m.update(joints_deg, jacobians=True)
        names = (*TORSO_JOINT_NAMES, *ARM_JOINT_NAMES) if include_torso else ARM_JOINT_NAMES
        return m.pose("l_palm").copy(), m.jacobian("l_palm", names)

    def arm_jacobian(self, joints_deg, include_torso: bool = False) -> np.ndarray:
        return self.palm_pose_and_jacobian(joints_deg, include_torso)[1]
