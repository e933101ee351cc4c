"""The geometric baseline: linear stereo triangulation through a kinematic + camera model."""

from __future__ import annotations

import numpy as np
import pytest

from calibrationless.features import JOINT_NAMES, feature_vector
from calibrationless.geometry import GeometricLocaliser, se3_inv, triangulate
from drivers import description as kin
from sim_devices.instance import RobotInstance
from tools.sampling import PoseSampler, PoseSpec

INSTANCE_SEED = 3


def _scene(instance: RobotInstance, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, 21) made by projecting workspace points through the instance's true model
    (distortion included, noise free) at poses that look at them, and the points (N, 3)."""
    geom = instance.true_humanoid_geometry()
    cams = instance.true_cameras()
    rng = np.random.default_rng(seed)
    lo = np.asarray(instance.layout.block_workspace_min_m)
    hi = np.asarray(instance.layout.block_workspace_max_m)
    poses = PoseSampler(PoseSpec(), rng)
    feats, pts = [], []
    while len(pts) < n:
        p = rng.uniform(lo, hi)
        q = poses.sample(p)
        uv = [kin.project_root_points(cams[e], kin.eye_pose(geom, q, e), p)[0] for e in ("left", "right")]
        if not all(0 <= u[0] < 640 and 0 <= u[1] < 480 for u in uv):
            continue
        boxes = [(u[0], u[1], u[0] - 10.0, u[1] - 10.0, 20.0, 20.0) for u in uv]
        feats.append(feature_vector(boxes[0], boxes[1], {j: q[j] for j in JOINT_NAMES}))
        pts.append(p)
    return np.asarray(feats), np.asarray(pts)


@pytest.fixture(scope="module")
def instance() -> RobotInstance:
    return RobotInstance.sample(INSTANCE_SEED)


@pytest.fixture(scope="module")
def scene(instance) -> tuple[np.ndarray, np.ndarray]:
    return _scene(instance, 150, seed=1)


def _oracle(instance: RobotInstance) -> GeometricLocaliser:
    cams = instance.true_cameras()
    return GeometricLocaliser(instance.true_humanoid_geometry(), cams["left"], cams["right"], name="oracle")


def test_triangulate_hand_built_pinhole_pair() -> None:
    # Two parallel eyes 68 mm apart in a frame with z forward; a point 0.4 m ahead.
    cam = kin.CameraIntrinsics(450.0, 452.0, 310.0, 235.0)
    t_l, t_r = np.eye(4), np.eye(4)
    t_l[:3, 3] = (-0.034, 0.0, 0.0)
    t_r[:3, 3] = (0.034, 0.0, 0.0)
    p = np.array([[0.05, -0.02, 0.40], [-0.1, 0.08, 0.7]])
    uv_l = kin.project_root_points(cam, t_l, p)
    uv_r = kin.project_root_points(cam, t_r, p)
    est = triangulate(uv_l, uv_r, t_l, t_r, cam, cam)
    np.testing.assert_allclose(est, p, atol=1e-9)
    # One pixel of disparity error moves the depth by about Z^2 / (f B) = 5.2 mm at 0.4 m.
    est2 = triangulate(uv_l[:1] + [1.0, 0.0], uv_r[:1], t_l, t_r, cam, cam)
    assert abs(est2[0, 2] - 0.40) == pytest.approx(0.40**2 / (450 * 0.068), rel=0.05)


def test_se3_inv() -> None:
    t = kin.translation(0.1, -0.2, 0.3) @ kin.rpy_matrix(0.3, -0.5, 1.1)
    np.testing.assert_allclose(se3_inv(t) @ t, np.eye(4), atol=1e-12)


def test_true_model_recovers_the_point_within_1mm(instance, scene) -> None:
    feats, pts = scene
    est = _oracle(instance).predict(feats)
    err = np.linalg.norm(est - pts, axis=1)
    assert err.max() < 1e-3, err.max()


def test_nominal_model_on_nominal_robot_is_exact() -> None:
    nominal = RobotInstance.nominal()
    feats, pts = _scene(nominal, 40, seed=2)
    est = GeometricLocaliser.nominal().predict(feats)
    assert np.abs(est - pts).max() < 1e-6


def test_nominal_and_true_differ_by_the_instance_errors(instance, scene) -> None:
    feats, pts = scene
    cams = instance.true_cameras()
    mae = lambda loc: np.abs(loc.predict(feats) - pts).mean()  # noqa: E731
    nominal = mae(GeometricLocaliser.nominal())
    oracle = mae(_oracle(instance))
    true_kin_nominal_cams = mae(GeometricLocaliser(instance.true_humanoid_geometry()))
    nominal_kin_true_cams = mae(GeometricLocaliser(kin.NOMINAL_HUMANOID, cams["left"], cams["right"]))
    offsets_only = mae(GeometricLocaliser(kin.NOMINAL_HUMANOID.with_joint_offsets(instance.joint_offsets_deg),
                                          cams["left"], cams["right"]))
    assert oracle < 1e-4
    assert nominal > 0.010  # tens of millimetres on a robot that differs as a real one does
    # Each part of the difference matters: kinematics alone, cameras alone, link lengths alone.
    assert true_kin_nominal_cams > 0.003
    assert nominal_kin_true_cams > 0.003
    assert offsets_only > 10 * oracle and offsets_only < nominal_kin_true_cams


def test_undistortion_is_needed_with_a_distorting_lens(instance, scene) -> None:
    feats, pts = scene
    oracle = _oracle(instance)
    t_l = np.stack([oracle.eye_poses(dict(zip(JOINT_NAMES, f[12:], strict=True)))[0] for f in feats])
    t_r = np.stack([oracle.eye_poses(dict(zip(JOINT_NAMES, f[12:], strict=True)))[1] for f in feats])
    raw = triangulate(feats[:, 0:2], feats[:, 6:8], t_l, t_r, oracle.camera_left, oracle.camera_right, undistort=False)
    fixed = triangulate(feats[:, 0:2], feats[:, 6:8], t_l, t_r, oracle.camera_left, oracle.camera_right)
    # The gaze keeps the block near the image centre, where k1 = -0.32 matters least; still the error
    # without undistortion is far above the model's own floor.
    assert np.abs(raw - pts).mean() > 3e-4
    assert np.abs(fixed - pts).mean() < 1e-6


def test_rows_that_are_not_finite_give_nan(instance, scene) -> None:
    feats = scene[0][:3].copy()
    feats[1, 0] = np.nan  # left centre missing
    feats[2, 15] = np.inf  # an encoder missing
    est = _oracle(instance).predict(feats)
    assert np.all(np.isfinite(est[0]))
    assert np.all(np.isnan(est[1])) and np.all(np.isnan(est[2]))


def test_bad_shapes_raise() -> None:
    loc = GeometricLocaliser.nominal()
    with pytest.raises(ValueError, match=r"\(N, 21\)"):
        loc.predict(np.zeros((4, 20)))
    with pytest.raises(ValueError, match="pixel arrays"):
        triangulate(np.zeros((3, 2)), np.zeros((2, 2)), np.eye(4), np.eye(4), kin.NOMINAL_CAMERA, kin.NOMINAL_CAMERA)


def test_same_interface_for_a_single_row(instance, scene) -> None:
    feats, pts = scene
    loc = _oracle(instance)
    est = loc.predict(feats[0])
    assert est.shape == (1, 3)
    np.testing.assert_allclose(est[0], pts[0], atol=1e-6)
    np.testing.assert_allclose(loc.predict_one(feats[0]), pts[0], atol=1e-6)
    bad = feats[:2].copy()
    bad[1, 3] = np.nan
    assert loc.extrapolated(bad).tolist() == [False, True]
    with pytest.raises(ValueError, match="expected shape"):
        loc.predict_one(feats[:2])
