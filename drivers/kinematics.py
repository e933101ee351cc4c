"""Nominal kinematics of the workcell: the iCub v2 upper body, the Katana arm and the stereo cameras.

This is the robot description a controller, a collision guard or a geometric localiser may use: the
numbers a robot's documentation gives (iKin's DH tables for an iCub v2, the Katana 450 geometry, a
pinhole camera with OpenCV-style lens distortion). A real robot differs from it by joint zero
offsets, link length errors and camera calibration; a ``HumanoidGeometry`` can carry such
differences (``joint_offsets_deg`` and perturbed link rows) so the same code computes the true
kinematics of a particular robot.

Conventions
-----------
* Lengths in metres, angles in degrees at the interfaces (radians inside the DH maths).
* DH links follow iKin: one link is ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` with
  ``theta = q + offset``; a chain is ``H0 * prod(H_i)``. ``H0`` is the v1/v2 root-to-first-frame
  rotation.
* Root frame (the paper's CSWorld): x backward, y to the robot's right, z up.
* Joint angles are passed by canonical name (``HUMANOID_JOINT_NAMES``); missing joints are 0 and
  unknown names raise ``UnknownJointError``. The iKin chains list the torso pitch -> roll -> yaw,
  while the torso motor board reports yaw, roll, pitch (``TORSO_PART_ORDER``); naming the joints
  makes that reversal explicit wherever raw part vectors are converted.
* The true angle of a joint is the commanded (encoder) angle plus ``joint_offsets_deg[name]``.
  Besides the canonical names, the offsets may hold ``left_eye_pan``, ``right_eye_pan``,
  ``left_eye_tilt`` and ``right_eye_tilt``: per-eye misalignments added on top of the shared eye
  joints (a camera mounted slightly crooked in its eyeball).
* Eye pans: ``left = version + vergence / 2``, ``right = version - vergence / 2``.
* Eye frames are optical frames: z forward along the optical axis, x image-right, y image-down.
* Katana motor angles (``katana_m1`` .. ``katana_m5``) are the joint angles of the Katana 450 URDF
  (``katana_motor1_pan_joint`` .. ``katana_motor5_wrist_roll_joint``) in degrees, i.e. the ROS
  driver's angle (KNI encoder -> radians, minus pi for motors 1, 3, 4, 5, wrapped), converted to
  degrees. Zero: the upper arm (link 2) horizontal along the base's +x, links 3 and 4 straight on
  along it (the wrist 0.4763 m out along +x, 0.2015 m up), and the angle gripper pointing up
  (+z of the base), its tool frame at (0.4763, 0, 0.352) with the base's orientation.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

# --------------------------------------------------------------------------------------------------
# names and limits

HUMANOID_JOINT_NAMES: tuple[str, ...] = (
    "torso_pitch",
    "torso_roll",
    "torso_yaw",
    "neck_pitch",
    "neck_roll",
    "neck_yaw",
    "eyes_tilt",
    "eyes_version",
    "eyes_vergence",
    "l_shoulder_pitch",
    "l_shoulder_roll",
    "l_shoulder_yaw",
    "l_elbow",
    "l_wrist_prosup",
    "l_wrist_pitch",
    "l_wrist_yaw",
)
TORSO_JOINT_NAMES: tuple[str, ...] = ("torso_pitch", "torso_roll", "torso_yaw")  # iKin chain order
HEAD_JOINT_NAMES: tuple[str, ...] = HUMANOID_JOINT_NAMES[3:9]  # head part order (board joints 0..5)
ARM_JOINT_NAMES: tuple[str, ...] = HUMANOID_JOINT_NAMES[9:]  # left arm part order (board joints 0..6)
TORSO_PART_ORDER: tuple[str, ...] = ("torso_yaw", "torso_roll", "torso_pitch")  # torso board joints 0..2
HEAD_PART_ORDER: tuple[str, ...] = HEAD_JOINT_NAMES
LEFT_ARM_PART_ORDER: tuple[str, ...] = ARM_JOINT_NAMES
EYE_OFFSET_NAMES: tuple[str, ...] = ("left_eye_pan", "right_eye_pan", "left_eye_tilt", "right_eye_tilt")

# Real-robot limits (robots-configuration iCubGenova02 jntPosMin/Max).
HUMANOID_JOINT_LIMITS_DEG: dict[str, tuple[float, float]] = {
    "torso_pitch": (-20.0, 70.0),
    "torso_roll": (-30.0, 30.0),
    "torso_yaw": (-50.0, 50.0),
    "neck_pitch": (-30.0, 22.0),
    "neck_roll": (-20.0, 20.0),
    "neck_yaw": (-45.0, 45.0),
    "eyes_tilt": (-30.0, 30.0),
    "eyes_version": (-30.0, 30.0),
    "eyes_vergence": (0.0, 45.0),
    "l_shoulder_pitch": (-95.5, 8.0),
    "l_shoulder_roll": (9.0, 160.0),
    "l_shoulder_yaw": (-32.0, 80.0),
    "l_elbow": (15.0, 106.0),
    "l_wrist_prosup": (-60.0, 60.0),
    "l_wrist_pitch": (-80.0, 25.0),
    "l_wrist_yaw": (-20.0, 25.0),
}

# Nominal servo limits used by the simulated joints (and a sensible default for trajectory limits).
HUMANOID_MAX_SPEED_DEG_S: dict[str, float] = {
    **{n: 30.0 for n in TORSO_JOINT_NAMES},
    **{n: 100.0 for n in ("neck_pitch", "neck_roll", "neck_yaw")},
    **{n: 150.0 for n in ("eyes_tilt", "eyes_version", "eyes_vergence")},
    **{n: 60.0 for n in ARM_JOINT_NAMES},
}
HUMANOID_MAX_ACCEL_DEG_S2: dict[str, float] = {
    **{n: 150.0 for n in TORSO_JOINT_NAMES},
    **{n: 600.0 for n in ("neck_pitch", "neck_roll", "neck_yaw")},
    **{n: 1500.0 for n in ("eyes_tilt", "eyes_version", "eyes_vergence")},
    **{n: 300.0 for n in ARM_JOINT_NAMES},
}

# A safe resting pose: head straight, left arm at the iCub "home" (palm about 30 cm in front of the waist).
HUMANOID_HOME_DEG: dict[str, float] = {
    **dict.fromkeys(HUMANOID_JOINT_NAMES, 0.0),
    "l_shoulder_pitch": -30.0,
    "l_shoulder_roll": 30.0,
    "l_elbow": 45.0,
}

# The left arm hanging beside the body, out of the reference-point workspace (the hand at HOME is
# inside it, where the placer would touch it).
HUMANOID_ARM_DOWN_DEG: dict[str, float] = {
    **dict.fromkeys(HUMANOID_JOINT_NAMES, 0.0),
    "l_shoulder_roll": 12.0,
    "l_elbow": 15.0,
}

KATANA_MOTOR_NAMES: tuple[str, ...] = ("katana_m1", "katana_m2", "katana_m3", "katana_m4", "katana_m5")
KATANA_GRIPPER_NAME = "katana_gripper"

# Katana 450 URDF limits (derived by its authors from KNI GetEncoderMin/MaxPos), in degrees.
KATANA_GRIPPER_LIMITS_DEG: tuple[float, float] = (math.degrees(-0.44), math.degrees(0.30))  # finger joint
# Upper arm straight up, forearm and wrist on in line, gripper pointing backward: clear of the humanoid.
KATANA_PARK_DEG: dict[str, float] = {"katana_m1": 0.0, "katana_m2": 90.0, "katana_m3": 0.0, "katana_m4": 0.0,
                                     "katana_m5": 0.0}
KATANA_MOTOR_LIMITS_DEG: dict[str, tuple[float, float]] = {
    "katana_m1": (math.degrees(-3.025528), math.degrees(2.891097)),
    "katana_m2": (math.degrees(-0.135228), math.degrees(2.168572)),
    "katana_m3": (math.degrees(-2.221804), math.degrees(2.054223)),
    "katana_m4": (math.degrees(-2.033309), math.degrees(1.876133)),
    "katana_m5": (math.degrees(-2.993240), math.degrees(2.870985)),
}
# Encoder resolution (KNI encodersPerCycle / 360) and the firmware limits of 180 enc / 10 ms
# (speed) and 2 enc / (10 ms)^2 (acceleration, the ROS driver's setting), in joint degrees.
KATANA_TICKS_PER_DEG: dict[str, float] = {
    "katana_m1": 51200 / 360.0,
    "katana_m2": 94976 / 360.0,
    "katana_m3": 47488 / 360.0,
    "katana_m4": 51200 / 360.0,
    "katana_m5": 51200 / 360.0,
}
KATANA_MAX_SPEED_DEG_S: dict[str, float] = {n: 18000.0 / t for n, t in KATANA_TICKS_PER_DEG.items()}
KATANA_MAX_ACCEL_DEG_S2: dict[str, float] = {n: 20000.0 / t for n, t in KATANA_TICKS_PER_DEG.items()}


class KinematicsError(ValueError):
    """Base of the errors of this module (bad joint names, angles outside limits)."""


class UnknownJointError(KinematicsError):
    pass


class JointLimitError(KinematicsError):
    pass


def check_joint_limits(
    joints_deg: Mapping[str, float],
    limits_deg: Mapping[str, tuple[float, float]] | None = None,
    tolerance_deg: float = 1e-9,
) -> None:
    """Raise ``JointLimitError`` naming the first joint outside its limits (or an unknown name)."""
    limits = HUMANOID_JOINT_LIMITS_DEG if limits_deg is None else limits_deg
    for name, value in joints_deg.items():
        if name not in limits:
            raise UnknownJointError(f"unknown joint '{name}' (known: {', '.join(limits)})")
        lo, hi = limits[name]
        v = float(value)
        if not math.isfinite(v) or v < lo - tolerance_deg or v > hi + tolerance_deg:
            raise JointLimitError(f"joint '{name}' = {v:.3f} deg is outside its limits [{lo:g}, {hi:g}] deg")


# --------------------------------------------------------------------------------------------------
# DH maths


@dataclass(frozen=True)
class DHLink:
    """One iKin link: ``Rz(q + offset) Tz(d) Tx(a) Rx(alpha)``; limits are of q in degrees."""

    a_m: float
    d_m: float
    alpha_rad: float
    offset_rad: float
    min_deg: float = -180.0
    max_deg: float = 180.0


def dh_transform(link: DHLink, q_rad: float) -> np.ndarray:
    """The (4,4) transform of one link at joint angle ``q_rad`` (iKin's matrix)."""
    th = q_rad + link.offset_rad
    ct, st = math.cos(th), math.sin(th)
    ca, sa = math.cos(link.alpha_rad), math.sin(link.alpha_rad)
    return np.array(
        [
            [ct, -st * ca, st * sa, link.a_m * ct],
            [st, ct * ca, -ct * sa, link.a_m * st],
            [0.0, sa, ca, link.d_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_fixed_part(link: DHLink) -> np.ndarray:
    """``Tz(d) Tx(a) Rx(alpha)``: the part of a link after its joint rotation (for URDF authoring)."""
    ca, sa = math.cos(link.alpha_rad), math.sin(link.alpha_rad)
    return np.array(
        [
            [1.0, 0.0, 0.0, link.a_m],
            [0.0, ca, -sa, 0.0],
            [0.0, sa, ca, link.d_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def rot_z(theta_rad: float) -> np.ndarray:
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def rot_x(theta_rad: float) -> np.ndarray:
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_y(theta_rad: float) -> np.ndarray:
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def translation(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def matrix_to_rpy(t: np.ndarray) -> tuple[float, float, float]:
    """Inverse of ``rpy_matrix`` (URDF convention)."""
    r = np.asarray(t)[:3, :3]
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if abs(math.cos(pitch)) < 1e-12:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    else:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def invert_transform(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4,4) transform."""
    out = np.eye(4)
    r = t[:3, :3]
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t[:3, 3]
    return out


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rigid transform T (4, 4) minimising sum |T src - dst|^2 over point pairs (N, 3): Kabsch,
    no scale, with the reflection guard."""
    src, dst = np.asarray(src, dtype=float), np.asarray(dst, dtype=float)
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = cd - r @ cs
    return t


def chain_frames(h0: np.ndarray, links: Sequence[DHLink], q_rad: Sequence[float]) -> list[np.ndarray]:
    """Frames ``[H0, H0 H1, ..., H0 H1 .. Hn]`` of a DH chain (n + 1 frames)."""
    frames = [np.array(h0, dtype=float)]
    t = frames[0]
    for link, q in zip(links, q_rad, strict=True):
        t = t @ dh_transform(link, q)
        frames.append(t)
    return frames


# --------------------------------------------------------------------------------------------------
# iCub v2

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
        q += [j[n] + o(n) for n in ("neck_pitch", "neck_roll", "neck_yaw")]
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


def eye_pose(geom: HumanoidGeometry, joints_deg: Mapping[str, float], eye: str) -> np.ndarray:
    """``root_T_eye`` (4,4): the optical frame of one eye (z forward, x image-right, y image-down)."""
    return link_frames_eye(geom, joints_deg, eye)[-1]


def head_center_pose(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> np.ndarray:
    """``root_T_head``: the frame after the neck yaw link (the cyclopean base of both eyes)."""
    return link_frames_eye(geom, joints_deg, "left")[6]


def link_frames_arm(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> list[np.ndarray]:
    """Root frames of the left arm chain: ``[H0, after torso pitch, ..., palm]`` (11 frames).

    Frame 3 is the shoulder base (after torso yaw), 4..9 the successive arm frames, 10 the palm.
    """
    links, q_deg = geom.arm_chain(joints_deg)
    return chain_frames(geom.h0_matrix(), links, np.radians(q_deg))


def palm_pose(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> np.ndarray:
    """``root_T_palm`` (4,4) of the left hand."""
    return link_frames_arm(geom, joints_deg)[-1]


def arm_jacobian(geom: HumanoidGeometry, joints_deg: Mapping[str, float]) -> np.ndarray:
    """Geometric Jacobian (6,7) of the palm w.r.t. the 7 left-arm joints in rad.

    Rows 0..2: linear velocity of the palm origin in root; rows 3..5: angular velocity in root.
    """
    frames = link_frames_arm(geom, joints_deg)
    p_e = frames[-1][:3, 3]
    jac = np.zeros((6, 7))
    for k in range(7):
        f = frames[3 + k]  # joint of link 3 + k rotates about z of the frame before it
        z = f[:3, 2]
        jac[:3, k] = np.cross(z, p_e - f[:3, 3])
        jac[3:, k] = z
    return jac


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


# --------------------------------------------------------------------------------------------------
# Katana 450 (URDF geometry)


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


def _motors(motors_deg: Mapping[str, float] | Sequence[float], geom: KatanaGeometry) -> list[float]:
    if isinstance(motors_deg, Mapping):
        vals = dict.fromkeys(KATANA_MOTOR_NAMES, 0.0)
        for name, v in motors_deg.items():
            if name == KATANA_GRIPPER_NAME:
                continue
            if name not in vals:
                raise UnknownJointError(f"unknown Katana motor '{name}'")
            vals[name] = float(v)
        m = [vals[n] for n in KATANA_MOTOR_NAMES]
    else:
        m = [float(v) for v in motors_deg]
        if len(m) != 5:
            raise KinematicsError(f"expected 5 Katana motor angles, got {len(m)}")
    offsets = [float(geom.joint_offsets_deg.get(n, 0.0)) for n in KATANA_MOTOR_NAMES]
    return [math.radians(v + o) for v, o in zip(m, offsets, strict=True)]


def katana_joint_origins(geom: KatanaGeometry) -> list[np.ndarray]:
    """Fixed transforms of the chain: parent frame -> joint k frame (before its rotation), k = 1..5,
    then wrist -> tool and tool -> block (7 transforms)."""
    return [
        translation(0.0, 0.0, geom.base_height_m),
        rot_x(math.pi / 2),
        translation(geom.link2_m, 0.0, 0.0),
        translation(geom.link3_m, 0.0, 0.0) @ rot_x(math.pi),
        translation(geom.link4_m, 0.0, 0.0) @ rpy_matrix(math.pi / 2, 0.0, -math.pi / 2),
        translation(geom.link5_m, 0.0, 0.0) @ rot_y(math.pi / 2),
        translation(0.0, 0.0, geom.block_offset_m),
    ]


def katana_link_frames(
    geom: KatanaGeometry, motors_deg: Mapping[str, float] | Sequence[float]
) -> list[np.ndarray]:
    """Base frames ``[base, m1 (pan), m2, m3, m4, m5 (wrist roll), tool, block]`` (8 frames).

    Frames 1..5 are the joint frames after their rotations (the URDF link frames).
    """
    q = _motors(motors_deg, geom)
    origins = katana_joint_origins(geom)
    frames = [np.eye(4)]
    t = frames[0]
    for k in range(5):
        t = t @ origins[k] @ rot_z(q[k])
        frames.append(t)
    t = t @ origins[5]
    frames.append(t)
    frames.append(t @ origins[6])
    return frames


def katana_tool_pose(geom: KatanaGeometry, motors_deg: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """``base_T_tool`` (4,4)."""
    return katana_link_frames(geom, motors_deg)[6]


def katana_block_pose(geom: KatanaGeometry, motors_deg: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """``base_T_block`` (4,4): the pose of the red block's centre in the Katana base frame."""
    return katana_link_frames(geom, motors_deg)[7]


# --------------------------------------------------------------------------------------------------
# cameras


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole camera with OpenCV's radial-tangential distortion (k1, k2, p1, p2, k3).

    Pixel (u, v): u to the right, v down, (0, 0) the centre of the top-left pixel (OpenCV).
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    width_px: int = 640
    height_px: int = 480

    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    def dist_coeffs(self) -> np.ndarray:
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def has_distortion(self) -> bool:
        return any(v != 0.0 for v in (self.k1, self.k2, self.p1, self.p2, self.k3))

    def without_distortion(self) -> CameraIntrinsics:
        return replace(self, k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0)

    # normalised coordinates ------------------------------------------------------------------------

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Ideal normalised coordinates (N,2) -> distorted normalised coordinates (N,2)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return np.stack([xd, yd], axis=1)

    def undistort_normalized(self, xy_d: np.ndarray, iterations: int = 30) -> np.ndarray:
        """Distorted normalised coordinates (N,2) -> ideal ones, by Newton's method (to ~1e-12)."""
        xy_d = np.asarray(xy_d, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return xy_d.copy()
        k1, k2, k3, p1, p2 = self.k1, self.k2, self.k3, self.p1, self.p2
        x, y = xy_d[:, 0].copy(), xy_d[:, 1].copy()
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
            fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xy_d[:, 0]
            fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - xy_d[:, 1]
            j11 = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
            j12 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
            j21 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
            j22 = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
            det = j11 * j22 - j12 * j21
            dx = (j22 * fx - j12 * fy) / det
            dy = (-j21 * fx + j11 * fy) / det
            x -= dx
            y -= dy
            if np.all(np.abs(dx) + np.abs(dy) < 1e-14):
                break
        return np.stack([x, y], axis=1)

    # pixels -------------------------------------------------------------------------------------

    def project(self, points_eye: np.ndarray) -> np.ndarray:
        """Points in the eye (optical) frame (N,3) -> distorted pixels (N,2); NaN behind the camera."""
        pts = np.asarray(points_eye, dtype=float).reshape(-1, 3)
        z = pts[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pts[:, :2] / z[:, None]
        xy[z <= 0] = np.nan
        xy_d = self.distort_normalized(xy)
        return np.stack([self.fx_px * xy_d[:, 0] + self.cx_px, self.fy_px * xy_d[:, 1] + self.cy_px], axis=1)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N,2) -> the pixels an ideal pinhole camera with the same K would see."""
        xy = self.pixels_to_normalized(uv)
        return np.stack([self.fx_px * xy[:, 0] + self.cx_px, self.fy_px * xy[:, 1] + self.cy_px], axis=1)

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N,2) -> ideal normalised coordinates (x/z, y/z) (N,2)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        xy_d = np.stack([(uv[:, 0] - self.cx_px) / self.fx_px, (uv[:, 1] - self.cy_px) / self.fy_px], axis=1)
        return self.undistort_normalized(xy_d)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing rays (N,3) in the eye frame through distorted pixels."""
        xy = self.pixels_to_normalized(uv)
        r = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    def to_dict(self) -> dict[str, float | int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


NOMINAL_CAMERA = CameraIntrinsics(445.0, 445.0, 320.0, 240.0)


def project_root_points(
    cam: CameraIntrinsics, root_T_eye: np.ndarray, points_root: Iterable[Sequence[float]] | np.ndarray
) -> np.ndarray:
    """Project root-frame points (N,3) through an eye pose and intrinsics to distorted pixels (N,2)."""
    pts = np.asarray(points_root, dtype=float).reshape(-1, 3)
    eye_T_root = invert_transform(np.asarray(root_T_eye, dtype=float))
    pe = pts @ eye_T_root[:3, :3].T + eye_T_root[:3, 3]
    return cam.project(pe)


# --------------------------------------------------------------------------------------------------
# Katana inverse kinematics (block position)


class UnreachableError(KinematicsError):
    """No joint solution within the limits places the block there."""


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


# --------------------------------------------------------------------------------------------------
# workcell layout (nominal; a hardware profile measures its own)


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
