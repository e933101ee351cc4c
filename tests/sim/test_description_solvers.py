"""The robot description's solvers against independent formulas and recorded values: the palm
Jacobian against finite differences of the palm pose, both gaze solutions against each other and
against the projection (the point lands on both optical axes), the gaze against values recorded
before the solvers were gathered in one place, and the joint-name tables against each other."""

from __future__ import annotations

import numpy as np
import pytest

from calibrationless.features import JOINT_NAMES
from controller.gaze import look_at as gaze_look_at
from drivers import description as desc
from drivers.description.gaze import GazeSolver, eye_normalised, look_at

GEOM = desc.NOMINAL_HUMANOID


def _random_arm_pose(rng: np.random.Generator) -> dict[str, float]:
    lim = desc.HUMANOID_JOINT_LIMITS_DEG
    names = (*desc.TORSO_JOINT_NAMES, *desc.ARM_JOINT_NAMES)
    return {n: float(rng.uniform(lim[n][0] + 2.0, lim[n][1] - 2.0)) for n in names}


def _numeric_jacobian(joints: dict[str, float], names: tuple[str, ...], h_deg: float = 1e-4) -> np.ndarray:
    """Central differences of the palm pose: linear rows from the origin, angular rows from
    ``dR R^T`` (its skew part is the angular velocity), per radian."""
    jac = np.empty((6, len(names)))
    r0 = desc.palm_pose(GEOM, joints)[:3, :3]
    h = np.radians(h_deg)
    for c, n in enumerate(names):
        plus, minus = dict(joints), dict(joints)
        plus[n] += h_deg
        minus[n] -= h_deg
        tp, tm = desc.palm_pose(GEOM, plus), desc.palm_pose(GEOM, minus)
        jac[:3, c] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        w = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ r0.T
        jac[3:, c] = 0.5 * np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]])
    return jac


def test_palm_jacobian_matches_finite_differences_of_the_palm_pose() -> None:
    rng = np.random.default_rng(11)
    hk = desc.HumanoidKinematics(GEOM)
    for _ in range(40):
        q = _random_arm_pose(rng)
        np.testing.assert_allclose(desc.arm_jacobian(GEOM, q), _numeric_jacobian(q, desc.ARM_JOINT_NAMES), atol=1e-7)
        _, jac = hk.palm_pose_and_jacobian(q, include_torso=True)
        np.testing.assert_allclose(jac, _numeric_jacobian(q, (*desc.TORSO_JOINT_NAMES, *desc.ARM_JOINT_NAMES)),
                                   atol=1e-7)


def _draw(rng: np.random.Generator) -> tuple[dict[str, float], np.ndarray]:
    base = {"torso_pitch": rng.uniform(0, 30), "torso_roll": rng.uniform(-10, 10), "torso_yaw": rng.uniform(-20, 20)}
    p = rng.uniform((-0.45, -0.25, 0.0), (-0.28, 0.12, 0.2))
    return base, p


def test_both_gaze_solutions_fixate_the_point_and_agree() -> None:
    """The Gauss-Newton solution and the closed-form one put the point on both optical axes, and
    with the neck taking the whole turn (no neck roll, no joint at a limit) they are the same."""
    rng = np.random.default_rng(5)
    solver = GazeSolver()
    checked = 0
    for _ in range(60):
        base, p = _draw(rng)
        a = look_at(GEOM, base, p, neck_share=1.0, limit_margin_deg=0.0, iterations=30)
        b = solver.look_at(base, p, neck_share=1.0, iterations=30)
        lim = desc.HUMANOID_JOINT_LIMITS_DEG
        if any(min(abs(s[n] - lim[n][0]), abs(s[n] - lim[n][1])) < 0.1 for s in (a, b) for n in desc.GAZE_JOINTS):
            continue  # a clamped joint: the two neck criteria differ there
        checked += 1
        np.testing.assert_allclose(eye_normalised(GEOM, a, p), 0.0, atol=2e-5)
        np.testing.assert_allclose(eye_normalised(GEOM, b, p), 0.0, atol=2e-5)
        # the closed-form eye angles from the Gauss-Newton head agree with its eyes
        eyes = solver.eye_angles(solver.head_frame(a), p)
        for n in desc.EYE_JOINT_NAMES:
            assert eyes[n] == pytest.approx(a[n], abs=2e-3), n
        for n in desc.GAZE_JOINTS:
            assert a[n] == pytest.approx(b[n], abs=5e-3), n
    assert checked >= 30


def test_controller_gaze_keeps_the_given_torso_and_fixates() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        base, p = _draw(rng)
        joints = {**base, "neck_pitch": 5.0, "neck_yaw": -3.0, "l_elbow": 40.0}
        head = gaze_look_at(p, joints, neck_share=0.7)
        assert set(head) == set(desc.GAZE_JOINTS)
        np.testing.assert_allclose(eye_normalised(GEOM, {**joints, **head}, p), 0.0, atol=2e-5)


# (base joints, point, neck share, neck jitter) -> the five gaze joints of the Gauss-Newton
# solution (``look_at``, the direct sampler's) and of the closed-form one (``GazeSolver``), recorded to
# 6 decimals from the solvers as they were before they moved here.
RECORDED = [
    ({"torso_pitch": 18.75, "torso_roll": 7.94, "torso_yaw": 11.03, "neck_roll": -1.65}, (-0.399, 0.073, 0.001),
     0.89, (-0.98, -1.24), (-27.6355, -3.217291, -5.929526, -1.330933, 11.004599),
     (-27.68, -3.212472, -5.879853, -1.323938, 11.00695)),
    ({"torso_pitch": 9.09, "torso_roll": -4.43, "torso_yaw": -9.81, "neck_roll": -0.33}, (-0.364, -0.045, 0.199),
     0.88, (-3.8, -2.58), (-18.873898, -1.670704, 2.095318, -3.17377, 14.77473),
     (-18.873871, -1.670705, 2.095286, -3.173771, 14.774728)),
    ({"torso_pitch": 6.46, "torso_roll": -6.8, "torso_yaw": 4.5, "neck_roll": -2.74}, (-0.444, -0.059, 0.093),
     0.95, (-0.1, 0.23), (-26.294775, 12.88099, -1.402132, -0.492307, 9.976309),
     (-26.294748, 12.880992, -1.402161, -0.492305, 9.976308)),
    ({"torso_pitch": 14.91, "torso_roll": -5.05, "torso_yaw": -19.53, "neck_roll": -1.85}, (-0.332, -0.176, 0.074),
     0.4, (1.77, -1.17), (-10.21, 3.608922, -24.484524, -9.240501, 11.115438),
     (-10.23, 3.633504, -24.462557, -9.214867, 11.117496)),
]


@pytest.mark.parametrize("base, point, share, jitter, gauss_newton, closed_form", RECORDED)
def test_gaze_solutions_equal_the_recorded_ones(base, point, share, jitter, gauss_newton, closed_form) -> None:
    a = look_at(GEOM, base, np.asarray(point), share, jitter)
    b = GazeSolver().look_at(base, point, share, jitter)
    np.testing.assert_allclose([a[n] for n in desc.GAZE_JOINTS], gauss_newton, atol=2e-6)
    np.testing.assert_allclose([b[n] for n in desc.GAZE_JOINTS], closed_form, atol=2e-6)


def test_joint_name_tables_agree() -> None:
    assert set(desc.HUMANOID_JOINT_NAMES) == set(desc.HUMANOID_JOINT_LIMITS_DEG)
    assert set(desc.KATANA_MOTOR_NAMES) == set(desc.KATANA_MOTOR_LIMITS_DEG)
    assert desc.HUMANOID_JOINT_NAMES == (*desc.TORSO_JOINT_NAMES, *desc.HEAD_JOINT_NAMES, *desc.ARM_JOINT_NAMES)
    assert desc.HEAD_JOINT_NAMES == (*desc.NECK_JOINT_NAMES, *desc.EYE_JOINT_NAMES)
    assert sorted(desc.TORSO_PART_ORDER) == sorted(desc.TORSO_JOINT_NAMES)
    # the paper's 9 encoders: the head part's six, then the torso board's yaw, roll, pitch
    assert JOINT_NAMES == ("neck_pitch", "neck_roll", "neck_yaw", "eyes_tilt", "eyes_version", "eyes_vergence",
                           "torso_yaw", "torso_roll", "torso_pitch")
    assert set(desc.GAZE_JOINTS) <= set(desc.HEAD_JOINT_NAMES)


def test_joint_vectors_refuse_unknown_names_and_bad_shapes() -> None:
    with pytest.raises(desc.UnknownJointError, match="unknown humanoid joint 'elbow'"):
        desc.humanoid_vector({"elbow": 1.0})
    with pytest.raises(desc.KinematicsError, match="expected 5 Katana motor angles"):
        desc.placer_vector([0.0, 1.0])
    v = desc.placer_vector({"katana_m2": 3.0, desc.KATANA_GRIPPER_NAME: 9.0})
    np.testing.assert_array_equal(v, [0.0, 3.0, 0.0, 0.0, 0.0])
