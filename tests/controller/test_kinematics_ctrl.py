"""Control-side kinematics: batched FK against the reference FK, the Jacobian, collision geometry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from drivers import description as kin
from drivers.description import (
    BoxSpec,
    CapsuleSpec,
    CollisionModel,
    HumanoidKinematics,
    PlacerKinematics,
    humanoid_vector,
    placer_vector,
    table_box,
)

H_LO = np.array([kin.HUMANOID_JOINT_LIMITS_DEG[n][0] for n in kin.HUMANOID_JOINT_NAMES])
H_HI = np.array([kin.HUMANOID_JOINT_LIMITS_DEG[n][1] for n in kin.HUMANOID_JOINT_NAMES])
P_LO = np.array([kin.KATANA_MOTOR_LIMITS_DEG[n][0] for n in kin.KATANA_MOTOR_NAMES])
P_HI = np.array([kin.KATANA_MOTOR_LIMITS_DEG[n][1] for n in kin.KATANA_MOTOR_NAMES])


@dataclass(frozen=True)
class _Grasp:
    grasp_point_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)


_PALM_ORIGIN = _Grasp()


def perturbed_humanoid() -> kin.HumanoidGeometry:
    rng = np.random.default_rng(11)
    offsets = {n: float(rng.normal(0, 2.0)) for n in kin.HUMANOID_JOINT_NAMES}
    return kin.NOMINAL_HUMANOID.with_joint_offsets(offsets)


@pytest.mark.parametrize("geom", [kin.NOMINAL_HUMANOID, perturbed_humanoid()], ids=["nominal", "offsets"])
def test_humanoid_frames_match_reference_fk(geom):
    hk = HumanoidKinematics(geom)
    q = np.random.default_rng(0).uniform(H_LO, H_HI, (25, 16))
    frames = hk.frames(q)
    assert frames.shape == (25, HumanoidKinematics.N_FRAMES, 4, 4)
    for i in range(len(q)):
        joints = dict(zip(kin.HUMANOID_JOINT_NAMES, q[i], strict=True))
        np.testing.assert_allclose(frames[i, hk.ARM_FRAMES], np.array(kin.link_frames_arm(geom, joints)), atol=1e-12)
        eye = np.array(kin.link_frames_eye(geom, joints, "left"))
        np.testing.assert_allclose(frames[i, hk.HEAD_FRAMES], eye[:7], atol=1e-12)
        np.testing.assert_allclose(hk.palm_pose(q[i]), kin.palm_pose(geom, joints), atol=1e-12)
        np.testing.assert_allclose(hk.head_pose(joints), kin.head_center_pose(geom, joints), atol=1e-12)
        # the control loop's one-configuration FK (another DH path) gives the same palm Jacobian
        fast = kin.ArmModel(geom).task([joints[n] for n in kin.TORSO_JOINT_NAMES],
                                       [joints[n] for n in kin.ARM_JOINT_NAMES], _PALM_ORIGIN)[3]
        np.testing.assert_allclose(hk.arm_jacobian(joints), fast, atol=1e-12)
    np.testing.assert_allclose(hk.palm_pose(q), frames[:, hk.FRAME_PALM])


def _rotation_log(r: np.ndarray) -> np.ndarray:
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    if angle < 1e-12:
        return np.zeros(3)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w * angle / (2 * np.sin(angle))


@pytest.mark.parametrize("include_torso", [False, True])
def test_jacobian_matches_finite_differences(include_torso):
    hk = HumanoidKinematics()
    rng = np.random.default_rng(4)
    names = (*kin.TORSO_JOINT_NAMES, *kin.ARM_JOINT_NAMES) if include_torso else kin.ARM_JOINT_NAMES
    idx = [kin.HUMANOID_JOINT_NAMES.index(n) for n in names]
    for _ in range(5):
        q = rng.uniform(H_LO, H_HI)
        pose, jac = hk.palm_pose_and_jacobian(q, include_torso=include_torso)
        assert jac.shape == (6, len(names))
        h_deg = 1e-5
        for col, j in enumerate(idx):
            dq = q.copy()
            dq[j] += h_deg
            pose2 = hk.palm_pose(dq)
            h_rad = np.radians(h_deg)
            lin = (pose2[:3, 3] - pose[:3, 3]) / h_rad
            ang = _rotation_log(pose2[:3, :3] @ pose[:3, :3].T) / h_rad
            np.testing.assert_allclose(jac[:3, col], lin, atol=1e-5)
            np.testing.assert_allclose(jac[3:, col], ang, atol=1e-5)


def test_placer_frames_match_reference_fk_through_base_transform():
    base = kin.translation(-0.6, 0.05, -0.1) @ kin.rot_z(0.3)
    pk = PlacerKinematics(kin.NOMINAL_KATANA, base)
    q = np.random.default_rng(1).uniform(P_LO, P_HI, (20, 5))
    frames = pk.frames(q)
    for i in range(len(q)):
        ref = np.array(kin.katana_link_frames(kin.NOMINAL_KATANA, q[i]))
        np.testing.assert_allclose(frames[i], base @ ref, atol=1e-12)
        np.testing.assert_allclose(pk.block_pose(q[i]), base @ kin.katana_block_pose(kin.NOMINAL_KATANA, q[i]))
        np.testing.assert_allclose(pk.tool_pose(q[i]), base @ kin.katana_tool_pose(kin.NOMINAL_KATANA, q[i]))
    motors = dict(zip(kin.KATANA_MOTOR_NAMES, q[0], strict=True)) | {kin.KATANA_GRIPPER_NAME: 10.0}
    np.testing.assert_allclose(pk.block_pose(motors), frames[0, PlacerKinematics.FRAME_BLOCK])


def test_block_pose_round_trips_katana_ik():
    layout = kin.NOMINAL_LAYOUT
    pk = PlacerKinematics(root_T_base=layout.root_T_katana_base())
    target_root = np.array([-0.35, -0.05, 0.08])
    base_p = np.linalg.solve(layout.root_T_katana_base(), np.append(target_root, 1.0))[:3]
    sol = kin.katana_ik(kin.NOMINAL_KATANA, base_p)
    np.testing.assert_allclose(pk.block_pose(sol)[:3, 3], target_root, atol=1e-9)


def test_joint_vectors_and_their_errors():
    v = humanoid_vector({"l_elbow": 40.0, "torso_yaw": -5.0})
    assert v[kin.HUMANOID_JOINT_NAMES.index("l_elbow")] == 40.0 and v.sum() == 35.0
    assert placer_vector({"katana_m2": 3.0, kin.KATANA_GRIPPER_NAME: 9.0}).tolist() == [0, 3.0, 0, 0, 0]
    with pytest.raises(kin.KinematicsError, match="unknown humanoid joint 'elbow'"):
        humanoid_vector({"elbow": 1.0})
    with pytest.raises(kin.KinematicsError, match="unknown Katana motor"):
        placer_vector({"katana_m9": 1.0})
    with pytest.raises(kin.KinematicsError, match="expected 16 humanoid joint angles"):
        humanoid_vector(np.zeros(7))
    with pytest.raises(kin.KinematicsError, match="finite"):
        placer_vector([0, 0, np.nan, 0, 0])


def test_placer_base_transform_is_validated():
    with pytest.raises(kin.KinematicsError, match="rigid"):
        PlacerKinematics(root_T_base=np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(kin.KinematicsError, match=r"\(4,4\)"):
        PlacerKinematics(root_T_base=np.eye(3))


def test_capsules_are_rigid_with_their_links():
    model = CollisionModel.from_layout()
    rng = np.random.default_rng(2)
    qh = rng.uniform(H_LO, H_HI, (30, 16))
    qp = rng.uniform(P_LO, P_HI, (30, 5))
    p0, p1 = model.capsules(qh, qp)
    n_caps = len(model.capsule_names)
    assert p0.shape == p1.shape == (30, n_caps, 3)
    rigid = [i for i, c in enumerate(model.capsules_specs) if c.frame_a == c.frame_b]
    assert len(rigid) == n_caps - 1  # all but the neck, which spans the neck joints
    lengths = np.linalg.norm(p1 - p0, axis=-1)[:, rigid]
    # A capsule on one body keeps its length in every configuration.
    np.testing.assert_allclose(lengths, np.broadcast_to(lengths[0], lengths.shape), atol=1e-12)
    names = model.capsule_names
    # Static parts stay put; the block capsule is centred on the block.
    for static in ("pelvis", "pole", "placer_base"):
        k = names.index(static)
        np.testing.assert_allclose(p0[:, k], np.broadcast_to(p0[0, k], p0[:, k].shape), atol=1e-12)
    kb = names.index("block")
    np.testing.assert_allclose(p0[:, kb], model.placer.block_pose(qp)[:, :3, 3], atol=1e-12)
    # The hand capsule spans the palm frame's origin region: the palm lies within its radius.
    kh = names.index("hand")
    palm = model.humanoid.palm_pose(qh)[:, :3, 3]
    seg = p1[:, kh] - p0[:, kh]
    t = np.clip(np.einsum("ni,ni->n", palm - p0[:, kh], seg) / np.einsum("ni,ni->n", seg, seg), 0, 1)
    closest = p0[:, kh] + t[:, None] * seg
    assert np.all(np.linalg.norm(palm - closest, axis=1) < model.radii_m[kh])


def test_broadcast_of_one_robot_pose_and_mismatched_counts():
    model = CollisionModel.from_layout()
    qp = np.random.default_rng(3).uniform(P_LO, P_HI, (4, 5))
    p0, _ = model.capsules(kin.HUMANOID_HOME_DEG, qp)
    assert p0.shape[0] == 4
    with pytest.raises(kin.KinematicsError, match="3 humanoid configurations for 4 placer"):
        model.capsules(np.zeros((3, 16)), qp)


def test_table_box_from_layout():
    box = table_box(kin.NOMINAL_LAYOUT)
    top = box.root_T_box[2, 3] + box.half_extents_m[2]
    assert top == pytest.approx(kin.NOMINAL_LAYOUT.table_top_z_m)
    assert box.root_T_box[0, 3] - box.half_extents_m[0] == pytest.approx(kin.NOMINAL_LAYOUT.table_x_range_m[0])


def test_model_validation():
    good = CollisionModel.from_layout()
    with pytest.raises(kin.KinematicsError, match="duplicate body names"):
        CollisionModel(good.humanoid, good.placer, good.humanoid_capsules, good.placer_capsules,
                       [*good.boxes, BoxSpec("table", np.eye(4), (1.0, 1.0, 1.0))])
    bad_cap = CapsuleSpec("x", "humanoid", "arm", 40, (0, 0, 0), 1, (0, 0, 0), 0.1)
    with pytest.raises(kin.KinematicsError, match="capsule x"):
        CollisionModel(good.humanoid, good.placer, [*good.humanoid_capsules, bad_cap], good.placer_capsules)
    neg = CapsuleSpec("y", "placer", "placer_link", 1, (0, 0, 0), 2, (0, 0, 0), -0.1)
    with pytest.raises(kin.KinematicsError, match="radius_m"):
        CollisionModel(good.humanoid, good.placer, good.humanoid_capsules, [*good.placer_capsules, neg])


def test_model_for_a_device_profile():
    from drivers.profile import load_profile

    profile = load_profile("sim")
    model = CollisionModel.for_profile(profile)
    np.testing.assert_allclose(model.placer.root_T_base, profile.root_T_placer_base)
    assert [b.name for b in model.boxes] == ["table", "placer_plate"]

    class Other:
        model = "nao"
        placer_model = "katana-450-6m90a"
        root_T_placer_base = np.eye(4)

    with pytest.raises(kin.KinematicsError, match="humanoid model 'nao' is not one of icub-v2"):
        CollisionModel.for_profile(Other())
