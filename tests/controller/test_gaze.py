"""The gaze servo centres a point in both eyes (nominal model as the plant), stays within limits,
and holds still without detections; look_at fixates a point."""

from __future__ import annotations

import numpy as np
import pytest

from controller.gaze import GAZE_JOINTS, GazeConfig, GazeServo, look_at
from drivers import description as kin


def _pixels(joints: dict[str, float], p_root: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for eye in ("left", "right"):
        t = kin.eye_pose(kin.NOMINAL_HUMANOID, joints, eye)
        out.append(kin.project_root_points(kin.NOMINAL_CAMERA, t, p_root[None, :])[0])
    return out[0], out[1]


def _servo_until(servo: GazeServo, joints: dict[str, float], p: np.ndarray, seconds: float, dt: float = 0.02):
    t = 0.0
    frame_every = 5  # a new detection every 0.1 s, set points every 20 ms
    k = 0
    while t < seconds:
        if k % frame_every == 0:
            left, right = _pixels(joints, p)
            servo.update(left, right, joints, t)
        cmd = servo.step(joints, t, dt)
        if cmd is not None:
            joints.update(cmd)  # an ideal head: it is where it was told
        t += dt
        k += 1
    return _pixels(joints, p)


@pytest.mark.parametrize("p", [(-0.35, -0.20, 0.05), (-0.30, 0.10, 0.15), (-0.45, -0.05, -0.02)])
def test_servo_centres_the_point_in_both_eyes(p):
    p = np.array(p)
    joints = {n: 0.0 for n in kin.HUMANOID_JOINT_NAMES}
    joints["torso_pitch"] = 15.0
    joints["eyes_vergence"] = 10.0
    left0, right0 = _pixels(joints, p)
    servo = GazeServo()
    left, right = _servo_until(servo, joints, p, seconds=4.0)
    c = np.array([kin.NOMINAL_CAMERA.cx_px, kin.NOMINAL_CAMERA.cy_px])
    assert np.linalg.norm(left0 - c) > 20.0  # it had somewhere to go
    assert np.linalg.norm(left - c) < 6.0
    assert np.linalg.norm(right - c) < 6.0
    # the neck took over part of the turn from the eyes
    assert abs(joints["neck_pitch"]) + abs(joints["neck_yaw"]) > 1.0
    for n in GAZE_JOINTS:
        lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[n]
        assert lo <= joints[n] <= hi


def test_servo_respects_limits_for_a_point_it_cannot_centre():
    p = np.array([-0.30, -0.90, -0.40])  # far to the left and low: beyond what the head can turn to
    joints = {n: 0.0 for n in kin.HUMANOID_JOINT_NAMES}
    servo = GazeServo(GazeConfig(limit_margin_deg=1.0))
    _servo_until(servo, joints, p, seconds=6.0)
    for n in GAZE_JOINTS:
        lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[n]
        assert lo + 1.0 - 1e-9 <= joints[n] <= hi - 1.0 + 1e-9, n


def test_no_detection_no_motion_and_old_detections_expire():
    servo = GazeServo(GazeConfig(hold_s=0.2))
    joints = {n: 0.0 for n in kin.HUMANOID_JOINT_NAMES}
    assert servo.step(joints, 0.0, 0.02) is None
    servo.update(None, None, joints, 0.0)
    assert servo.step(joints, 0.0, 0.02) is None
    servo.update((400.0, 240.0), (380.0, 240.0), joints, 0.0)
    cmd = servo.step(joints, 0.05, 0.02)
    assert cmd is not None and cmd["eyes_version"] > 0  # right of centre: turn right
    assert servo.step(joints, 0.5, 0.02) is None  # the detection is too old now


def test_dead_band_leaves_a_centred_head_still():
    servo = GazeServo(GazeConfig(deadband_px=3.0))
    joints = {n: 0.0 for n in kin.HUMANOID_JOINT_NAMES}
    c = (kin.NOMINAL_CAMERA.cx_px + 1.0, kin.NOMINAL_CAMERA.cy_px - 1.0)
    servo.update(c, c, joints, 0.0)
    assert servo.step(joints, 0.01, 0.02) is None


def test_look_at_fixates_with_both_eyes():
    p = np.array([-0.38, -0.12, 0.06])
    joints = {n: 0.0 for n in kin.HUMANOID_JOINT_NAMES}
    joints["torso_pitch"] = 15.0
    head = look_at(p, joints)
    assert set(head) == set(GAZE_JOINTS)
    joints.update(head)
    left, right = _pixels(joints, p)
    c = np.array([kin.NOMINAL_CAMERA.cx_px, kin.NOMINAL_CAMERA.cy_px])
    assert np.linalg.norm(left - c) < 1.0 and np.linalg.norm(right - c) < 1.0
    assert head["neck_pitch"] < 0  # the block is below the eyes: the head bends down


@pytest.mark.parametrize("field,value", [("eye_gain_per_s", 0.0), ("hold_s", -1.0), ("neck_share", 1.5),
                                         ("deadband_px", float("nan"))])
def test_bad_config_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        GazeServo(GazeConfig(**{field: value}))
