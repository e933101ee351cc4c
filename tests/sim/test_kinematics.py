"""Nominal kinematics against the published iCub/Katana numbers; Jacobian; camera projection."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from drivers import description as k
from drivers.description import (
    HUMANOID_JOINT_LIMITS_DEG,
    NOMINAL_CAMERA,
    NOMINAL_HUMANOID,
    NOMINAL_KATANA,
    CameraIntrinsics,
    arm_jacobian,
    eye_pose,
    katana_block_pose,
    katana_tool_pose,
    palm_pose,
)

HOME = {"l_shoulder_pitch": -30.0, "l_shoulder_roll": 30.0, "l_shoulder_yaw": 0.0, "l_elbow": 45.0}


def random_pose(rng: np.random.Generator) -> dict[str, float]:
    return {n: float(rng.uniform(lo, hi)) for n, (lo, hi) in HUMANOID_JOINT_LIMITS_DEG.items()}


def test_eyes_at_zero_pose_match_facts():
    left = eye_pose(NOMINAL_HUMANOID, {}, "left")
    right = eye_pose(NOMINAL_HUMANOID, {}, "right")
    np.testing.assert_allclose(left[:3, 3], [-0.0564, -0.034, 0.3468], atol=1e-4)
    np.testing.assert_allclose(right[:3, 3], [-0.0564, 0.034, 0.3468], atol=1e-4)
    assert np.linalg.norm(left[:3, 3] - right[:3, 3]) == pytest.approx(0.068, abs=1e-9)


def test_eye_frame_at_rest_is_an_optical_frame():
    for eye in ("left", "right"):
        r = eye_pose(NOMINAL_HUMANOID, {}, eye)[:3, :3]
        np.testing.assert_allclose(r[:, 2], [-1, 0, 0], atol=1e-12)  # z = -x_root (forward)
        np.testing.assert_allclose(r[:, 0], [0, 1, 0], atol=1e-12)  # x = +y_root (image right)
        np.testing.assert_allclose(r[:, 1], [0, 0, -1], atol=1e-12)  # y = -z_root (image down)


def test_baseline_is_constant_over_head_poses():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = random_pose(rng)
        q["eyes_vergence"] = 0.0
        d = eye_pose(NOMINAL_HUMANOID, q, "left")[:3, 3] - eye_pose(NOMINAL_HUMANOID, q, "right")[:3, 3]
        assert np.linalg.norm(d) == pytest.approx(0.068, abs=1e-9)


def test_vergence_converges_and_version_turns_both_eyes():
    q = {"eyes_vergence": 20.0}
    zl = eye_pose(NOMINAL_HUMANOID, q, "left")[:3, 2]
    zr = eye_pose(NOMINAL_HUMANOID, q, "right")[:3, 2]
    assert zl[1] > 0 > zr[1]  # left eye turns to the robot's right, right eye to its left
    assert math.degrees(math.acos(np.dot(zl, zr))) == pytest.approx(20.0, abs=1e-9)
    zv = eye_pose(NOMINAL_HUMANOID, {"eyes_version": 10.0}, "right")[:3, 2]
    assert math.degrees(math.atan2(zv[1], -zv[0])) == pytest.approx(10.0, abs=1e-9)


def test_left_palm_matches_facts():
    # the facts quote 3 decimals (about 1 mm)
    np.testing.assert_allclose(palm_pose(NOMINAL_HUMANOID, {})[:3, 3], [-0.011, -0.084, -0.181], atol=1e-3)
    np.testing.assert_allclose(palm_pose(NOMINAL_HUMANOID, HOME)[:3, 3], [-0.304, -0.202, 0.026], atol=1e-3)


def test_joint_offsets_are_added_to_commands():
    geom = NOMINAL_HUMANOID.with_joint_offsets({"neck_yaw": 2.0, "left_eye_pan": -1.0})
    a = eye_pose(geom, {"neck_yaw": 5.0, "eyes_version": 3.0}, "left")
    b = eye_pose(NOMINAL_HUMANOID, {"neck_yaw": 7.0, "eyes_version": 2.0}, "left")
    np.testing.assert_allclose(a, b, atol=1e-12)
    # the per-eye pan offset does not touch the other eye
    np.testing.assert_allclose(
        eye_pose(geom, {"neck_yaw": 5.0}, "right"), eye_pose(NOMINAL_HUMANOID, {"neck_yaw": 7.0}, "right"), atol=1e-12
    )


def test_unknown_joint_and_limits_are_clear_errors():
    with pytest.raises(k.UnknownJointError, match="neck_pich"):
        eye_pose(NOMINAL_HUMANOID, {"neck_pich": 1.0}, "left")
    with pytest.raises(k.JointLimitError, match="neck_pitch"):
        k.check_joint_limits({"neck_pitch": 40.0})
    k.check_joint_limits({"neck_pitch": 22.0, "eyes_vergence": 0.0})
    with pytest.raises(ValueError, match="eye"):
        eye_pose(NOMINAL_HUMANOID, {}, "middle")
    with pytest.raises(k.UnknownJointError):
        NOMINAL_HUMANOID.with_joint_offsets({"elbow": 1.0})


def test_arm_jacobian_matches_finite_differences():
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(5):
        q = random_pose(rng)
        jac = arm_jacobian(NOMINAL_HUMANOID, q)
        t0 = palm_pose(NOMINAL_HUMANOID, q)
        for i, name in enumerate(k.ARM_JOINT_NAMES):
            q2 = dict(q)
            q2[name] += math.degrees(h)
            t1 = palm_pose(NOMINAL_HUMANOID, q2)
            np.testing.assert_allclose((t1[:3, 3] - t0[:3, 3]) / h, jac[:3, i], atol=1e-5)
            dr = t1[:3, :3] @ t0[:3, :3].T  # small rotation = I + [w]x h
            w = np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]]) / (2 * h)
            np.testing.assert_allclose(w, jac[3:, i], atol=1e-5)


def test_link_frames_end_at_palm_and_eye():
    q = {"torso_yaw": 10.0, "l_elbow": 50.0, "neck_pitch": -10.0}
    frames = k.link_frames_arm(NOMINAL_HUMANOID, q)
    assert len(frames) == 11
    np.testing.assert_allclose(frames[-1], palm_pose(NOMINAL_HUMANOID, q), atol=1e-12)
    np.testing.assert_allclose(frames[0], NOMINAL_HUMANOID.h0_matrix())
    eye_frames = k.link_frames_eye(NOMINAL_HUMANOID, q, "left")
    assert len(eye_frames) == 9
    np.testing.assert_allclose(eye_frames[-1], eye_pose(NOMINAL_HUMANOID, q, "left"), atol=1e-12)


def test_katana_geometry():
    tool = katana_tool_pose(NOMINAL_KATANA, [0, 0, 0, 0, 0])
    np.testing.assert_allclose(tool[:3, 3], [0.19 + 0.139 + 0.1473, 0.0, 0.2015 + 0.1505], atol=1e-12)
    np.testing.assert_allclose(tool[:3, :3], np.eye(3), atol=1e-12)
    # link 2 straight up: the shoulder axis sits at base_height, the wrist 0.4763 m above it
    frames = k.katana_link_frames(NOMINAL_KATANA, {"katana_m2": 90.0})
    np.testing.assert_allclose(frames[5][:3, 3], [0.0, 0.0, 0.2015 + 0.4763], atol=1e-12)
    # the pan turns everything about the base z
    a = katana_block_pose(NOMINAL_KATANA, {"katana_m1": 30.0, "katana_m2": 40.0})
    b = katana_block_pose(NOMINAL_KATANA, {"katana_m2": 40.0})
    np.testing.assert_allclose(a[:3, 3], k.rot_z(math.radians(30))[:3, :3] @ b[:3, 3], atol=1e-12)
    assert np.linalg.norm(a[:3, 3] - katana_tool_pose(NOMINAL_KATANA, {"katana_m1": 30.0, "katana_m2": 40.0})[
        :3, 3
    ]) == pytest.approx(abs(NOMINAL_KATANA.block_offset_m))
    lo, hi = k.KATANA_MOTOR_LIMITS_DEG["katana_m2"]
    assert lo == pytest.approx(-7.748, abs=1e-3) and hi == pytest.approx(124.25, abs=1e-2)
    assert k.KATANA_MAX_SPEED_DEG_S["katana_m1"] == pytest.approx(126.5625)
    with pytest.raises(k.UnknownJointError):
        katana_tool_pose(NOMINAL_KATANA, {"katana_m7": 1.0})


def test_projection_of_a_known_point_without_distortion():
    cam = CameraIntrinsics(450.0, 452.0, 330.5, 230.25)
    # a point 0.5 m ahead, 0.1 m right, 0.05 m down of the optical axis
    uv = cam.project(np.array([[0.1, 0.05, 0.5]]))[0]
    assert abs(uv[0] - (330.5 + 450.0 * 0.2)) < 0.5 and abs(uv[1] - (230.25 + 452.0 * 0.1)) < 0.5
    np.testing.assert_allclose(uv, [420.5, 275.45], atol=1e-9)
    # through the whole chain: the point straight ahead of the left eye at rest hits the centre
    root_T_eye = eye_pose(NOMINAL_HUMANOID, {}, "left")
    p_root = root_T_eye[:3, 3] + 0.4 * root_T_eye[:3, 2] + 0.02 * root_T_eye[:3, 0]
    uv = k.project_root_points(NOMINAL_CAMERA, root_T_eye, p_root)[0]
    np.testing.assert_allclose(uv, [320.0 + 445.0 * 0.05, 240.0], atol=1e-9)
    assert np.isnan(cam.project(np.array([[0.0, 0.0, -1.0]]))).all()


def test_projection_with_distortion_agrees_with_opencv_and_round_trips():
    cam = CameraIntrinsics(443.6, 444.75, 344.9, 207.7, k1=-0.321, k2=0.081, p1=0.001, p2=-0.0015)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.25, 0.25, 200), rng.uniform(-0.2, 0.2, 200), rng.uniform(0.3, 0.8, 200)])
    ours = cam.project(pts)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.camera_matrix(), cam.dist_coeffs())
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-6)
    ideal = NOMINAL_CAMERA.__class__(cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px).project(pts)
    np.testing.assert_allclose(cam.undistort_pixels(ours), ideal, atol=1e-6)
    # over the whole image, including the corners where the distortion is strongest
    grid = np.array([[u, v] for u in (0.0, 100.0, 320.0, 639.0) for v in (0.0, 240.0, 479.0)])
    back = cam.project(np.column_stack([cam.pixels_to_normalized(grid), np.ones(len(grid))]))
    np.testing.assert_allclose(back, grid, atol=1e-6)
    rays = cam.rays(grid)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0)
