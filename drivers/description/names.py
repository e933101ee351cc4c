"""Every joint name of the workcell, once: the humanoid's canonical joints and their groupings, the
placer's motors, and the orders the motor boards and the localiser's features use.

Joint angles are passed by these names everywhere (mappings name -> degrees); arrays follow the
order of the tuple that names them. The iKin chains list the torso pitch -> roll -> yaw, while the
torso motor board reports yaw, roll, pitch (``TORSO_PART_ORDER``); naming the joints makes that
reversal explicit wherever raw part vectors are converted.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from drivers.description.errors import KinematicsError, UnknownJointError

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


KATANA_MOTOR_NAMES: tuple[str, ...] = ("katana_m1", "katana_m2", "katana_m3", "katana_m4", "katana_m5")
KATANA_GRIPPER_NAME = "katana_gripper"

NECK_JOINT_NAMES: tuple[str, ...] = ("neck_pitch", "neck_roll", "neck_yaw")
EYE_JOINT_NAMES: tuple[str, ...] = ("eyes_tilt", "eyes_version", "eyes_vergence")
# The joints a gaze moves (the neck roll stays as it is).
GAZE_JOINTS: tuple[str, ...] = ("neck_pitch", "neck_yaw", "eyes_tilt", "eyes_version", "eyes_vergence")
# The paper's 9 encoder features, in its Table I order: the head part, then the torso part (board order).
FEATURE_JOINT_NAMES: tuple[str, ...] = (*HEAD_JOINT_NAMES, *TORSO_PART_ORDER)


def joint_vector(
    values_deg: Mapping[str, float] | Sequence[float] | np.ndarray,
    names: Sequence[str],
    what: str,
    ignore: tuple[str, ...] = (),
) -> np.ndarray:
    """Joint angles as an array in the order of ``names`` (shape (..., len(names))).

    A mapping gives angles by name (missing ones are 0; names in ``ignore`` are skipped); an array
    must already be in that order. ``what`` names the robot in the error messages.
    """
    if isinstance(values_deg, Mapping):
        index = {n: i for i, n in enumerate(names)}
        out = np.zeros(len(names))
        for name, v in values_deg.items():
            if name in ignore:
                continue
            i = index.get(name)
            if i is None:
                raise UnknownJointError(f"unknown {what} '{name}'")
            out[i] = float(v)
    else:
        out = np.asarray(values_deg, dtype=float)
        if out.shape[-1:] != (len(names),):
            raise KinematicsError(f"expected {len(names)} {what} angles, got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise KinematicsError(f"{what} angles must be finite")
    return out
