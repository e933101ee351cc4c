"""Joint limits, speeds, accelerations and resting poses of the humanoid and the placer (degrees).

The humanoid's numbers are the real robot's configuration (iCubGenova02 jntPosMin/Max); the
Katana's come from its URDF and firmware (KNI encoder limits, encoders per cycle, speed limits).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from drivers.description.errors import JointLimitError, UnknownJointError
from drivers.description.names import (
    ARM_JOINT_NAMES,
    EYE_JOINT_NAMES,
    HUMANOID_JOINT_NAMES,
    NECK_JOINT_NAMES,
    TORSO_JOINT_NAMES,
)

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
    **{n: 100.0 for n in NECK_JOINT_NAMES},
    **{n: 150.0 for n in EYE_JOINT_NAMES},
    **{n: 60.0 for n in ARM_JOINT_NAMES},
}
HUMANOID_MAX_ACCEL_DEG_S2: dict[str, float] = {
    **{n: 150.0 for n in TORSO_JOINT_NAMES},
    **{n: 600.0 for n in NECK_JOINT_NAMES},
    **{n: 1500.0 for n in EYE_JOINT_NAMES},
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
