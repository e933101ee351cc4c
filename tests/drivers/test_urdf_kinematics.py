"""Pinocchio on the URDF files against the DH tables: poses and Jacobians of the humanoid and the placer,
nominal and perturbed (zero offsets, link errors), over random configurations, to 1e-9 m / rad."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from drivers import description as desc
from drivers.description.errors import KinematicsError
from drivers.description.urdf import NOMINAL_FILES
from drivers.description.urdf_geometry import humanoid_edits, placer_document
from sim_devices.instance import RobotInstance

TOL = 1e-9
INSTANCES = (None, 3, 11)


def _humanoid(seed):
    inst = RobotInstance.nominal() if seed is None else RobotInstance.sample(seed)
    return inst.true_humanoid_geometry()


def _katana(seed):
    inst = RobotInstance.nominal() if seed is None else RobotInstance.sample(seed)
    return inst.true_katana_geometry()


def _random_humanoid(rng) -> dict[str, float]:
    return {n: float(rng.uniform(*desc.HUMANOID_JOINT_LIMITS_DEG[n])) for n in desc.HUMANOID_JOINT_NAMES}


def _dh_jacobian(frames: list[np.ndarray], point: np.ndarray, first: int, last: int) -> np.ndarray:
    """The geometric Jacobian from DH frames: joint k+1 turns about z of frame k through its origin."""
    z = np.array([f[:3, 2] for f in frames[first:last]])
    o = np.array([f[:3, 3] for f in frames[first:last]])
    return np.vstack([np.cross(z, point - o).T, z.T])


@pytest.mark.parametrize("seed", INSTANCES)
def test_humanoid_poses_match_the_dh_chains(seed):
    geom = _humanoid(seed)
    rng = np.random.default_rng(0 if seed is None else seed)
    hk = desc.HumanoidKinematics(geom)
    for _ in range(25):
        j = _random_humanoid(rng)
        for eye in ("left", "right"):
            dh = desc.link_frames_eye(geom, j, eye)
            np.testing.assert_allclose(desc.eye_pose(geom, j, eye), dh[-1], atol=TOL)
        np.testing.assert_allclose(desc.head_center_pose(geom, j), desc.link_frames_eye(geom, j, "left")[6], atol=TOL)
        arm = desc.link_frames_arm(geom, j)
        np.testing.assert_allclose(desc.palm_pose(geom, j), arm[-1], atol=TOL)
        np.testing.assert_allclose(desc.palm_pose(geom, j), hk.frames(j)[0, hk.FRAME_PALM], atol=TOL)
        np.testing.assert_allclose(desc.arm_jacobian(geom, j), _dh_jacobian(arm, arm[-1][:3, 3], 3, 10), atol=TOL)
        pose, jac = hk.palm_pose_and_jacobian(j, include_torso=True)
        np.testing.assert_allclose(jac, _dh_jacobian(arm, arm[-1][:3, 3], 0, 10), atol=TOL)


class _Grasp:
    grasp_point_m = (0.03, -0.02, 0.05)
    normal = (0.0, -1.0, 0.0)
    axis = (1.0, 0.0, 0.0)


@pytest.mark.parametrize("seed", INSTANCES)
def test_arm_model_task_matches_the_dh_chain(seed):
    geom = _humanoid(seed)
    model = desc.ArmModel(geom)
    rng = np.random.default_rng(5)
    for _ in range(25):
        j = _random_humanoid(rng)
        torso = [j[n] for n in desc.TORSO_JOINT_NAMES]
        arm_q = [j[n] for n in desc.ARM_JOINT_NAMES]
        frames = desc.link_frames_arm(geom, j)
        palm = frames[-1]
        g_want = palm[:3, 3] + palm[:3, :3] @ np.asarray(_Grasp.grasp_point_m)
        g, normal, axis, jac, shoulder = model.task(torso, arm_q, _Grasp)
        np.testing.assert_allclose(g, g_want, atol=TOL)
        np.testing.assert_allclose(normal, palm[:3, :3] @ _Grasp.normal, atol=TOL)
        np.testing.assert_allclose(axis, palm[:3, :3] @ _Grasp.axis, atol=TOL)
        np.testing.assert_allclose(jac, _dh_jacobian(frames, g_want, 3, 10), atol=TOL)
        np.testing.assert_allclose(shoulder, frames[5][:3, 3], atol=TOL)
        np.testing.assert_allclose(model.palm_pose(j), palm, atol=TOL)
        np.testing.assert_allclose(model.shoulder(j), frames[5][:3, 3], atol=TOL)


def _katana_reference(geom: desc.KatanaGeometry, motors_deg: dict[str, float]) -> list[np.ndarray]:
    """The Katana 450 chain as its geometry documents it (``KatanaGeometry``), written out here."""
    q = [math.radians(motors_deg.get(n, 0.0) + geom.joint_offsets_deg.get(n, 0.0)) for n in desc.KATANA_MOTOR_NAMES]
    t = desc.translation
    origins = [
        t(0.0, 0.0, geom.base_height_m), desc.rot_x(math.pi / 2), t(geom.link2_m, 0.0, 0.0),
        t(geom.link3_m, 0.0, 0.0) @ desc.rot_x(math.pi),
        t(geom.link4_m, 0.0, 0.0) @ desc.rpy_matrix(math.pi / 2, 0.0, -math.pi / 2),
    ]
    frames = [np.eye(4)]
    for origin, angle in zip(origins, q, strict=True):
        frames.append(frames[-1] @ origin @ desc.rot_z(angle))
    frames.append(frames[-1] @ t(geom.link5_m, 0.0, 0.0) @ desc.rot_y(math.pi / 2))
    frames.append(frames[-1] @ t(0.0, 0.0, geom.block_offset_m))
    return frames


@pytest.mark.parametrize("seed", INSTANCES)
def test_placer_frames_match_the_documented_chain(seed):
    geom = _katana(seed)
    rng = np.random.default_rng(7)
    pk = desc.PlacerKinematics(geom)
    for _ in range(25):
        m = {n: float(rng.uniform(*desc.KATANA_MOTOR_LIMITS_DEG[n])) for n in desc.KATANA_MOTOR_NAMES}
        ref = _katana_reference(geom, m)
        np.testing.assert_allclose(np.array(desc.katana_link_frames(geom, m)), np.array(ref), atol=TOL)
        np.testing.assert_allclose(pk.frames(m)[0], np.array(ref), atol=TOL)
        np.testing.assert_allclose(desc.katana_block_pose(geom, m), ref[7], atol=TOL)


def test_katana_ik_lands_on_the_urdf_block():
    geom = _katana(3)
    target = np.array([0.3, 0.1, 0.15])
    motors = desc.katana_ik(geom, target)
    np.testing.assert_allclose(desc.katana_block_pose(geom, motors)[:3, 3], target, atol=1e-9)


def test_block_seat_is_an_edit_of_the_block_joint():
    seat = desc.translation(0.001, -0.002, 0.0005) @ desc.rot_x(0.03)
    doc = placer_document(desc.NOMINAL_KATANA, desc.NOMINAL_KATANA, seat)
    nominal = placer_document(desc.NOMINAL_KATANA, desc.NOMINAL_KATANA)
    np.testing.assert_allclose(doc.joints["red_block_joint"].origin, nominal.joints["red_block_joint"].origin @ seat,
                               atol=1e-12)


def test_geometries_beyond_origin_edits_are_refused():
    g = desc.NOMINAL_HUMANOID
    bad = replace(g, left_arm_links=(replace(g.left_arm_links[0], alpha_rad=0.1), *g.left_arm_links[1:]))
    with pytest.raises(KinematicsError, match="left_arm_links: only the a and d"):
        humanoid_edits(bad, g)
    assert humanoid_edits(g, g) == {}


def test_unknown_joints_are_named():
    with pytest.raises(desc.UnknownJointError, match="unknown humanoid joint 'elbow'"):
        desc.palm_pose(desc.NOMINAL_HUMANOID, {"elbow": 1.0})
    with pytest.raises(KinematicsError, match="eye must be"):
        desc.eye_pose(desc.NOMINAL_HUMANOID, {}, "middle")


@pytest.mark.parametrize("seed", (3, 11))
def test_instance_urdfs_are_the_true_robot(seed):
    """The simulator's per-robot files (nominal URDF, origins edited) against the DH tables of the true
    geometry, and the block seat of the grasp."""
    from drivers.description.pinocchio_model import UrdfModel
    from drivers.description.urdf_geometry import HumanoidUrdf, PlacerUrdf

    inst = RobotInstance.sample(seed).regrasped(4).in_session(2)
    geom, katana, seat = inst.true_humanoid_geometry(), inst.true_katana_geometry(), inst.block_seat()
    humanoid, placer = HumanoidUrdf(UrdfModel(inst.humanoid_urdf())), PlacerUrdf(UrdfModel(inst.placer_urdf()))
    rng = np.random.default_rng(seed)
    for _ in range(10):
        j = _random_humanoid(rng)
        humanoid.update(j)
        for eye in ("left", "right"):
            np.testing.assert_allclose(humanoid.pose(f"{eye}_camera"), desc.link_frames_eye(geom, j, eye)[-1], atol=TOL)
        np.testing.assert_allclose(humanoid.pose("l_palm"), desc.link_frames_arm(geom, j)[-1], atol=TOL)
        m = {n: float(rng.uniform(*desc.KATANA_MOTOR_LIMITS_DEG[n])) for n in desc.KATANA_MOTOR_NAMES}
        placer.update(m)
        np.testing.assert_allclose(placer.pose("red_block"), _katana_reference(katana, m)[7] @ seat, atol=TOL)
    assert "(robot" in inst.humanoid_urdf().source
    assert RobotInstance.nominal().humanoid_urdf().text == NOMINAL_FILES.humanoid().text


def test_world_loads_the_profiles_files(tmp_path):
    """A profile's own URDF (here a copy with a longer forearm) is what the simulator builds and scores."""
    from drivers.description.urdf import NOMINAL_HUMANOID_URDF, DescriptionFiles, OriginEdit, UrdfDocument
    from sim_devices.world import World

    longer = UrdfDocument.read(NOMINAL_HUMANOID_URDF).edited({"l_wrist_prosup": OriginEdit.shift((0.0, 0.0, 0.02))})
    own = tmp_path / "long_forearm.urdf"
    own.write_text(longer.text, encoding="utf-8")
    pose = {"l_shoulder_pitch": -30.0, "l_shoulder_roll": 30.0, "l_elbow": 45.0}
    with World(humanoid_pose_deg=pose) as nominal, World(humanoid_pose_deg=pose,
                                                         description_files=DescriptionFiles(humanoid_urdf=own)) as w:
        moved = np.linalg.norm(w.true_palm_position_root() - nominal.true_palm_position_root())
        assert moved == pytest.approx(0.02, abs=1e-6)
        np.testing.assert_allclose(w.link_pose_root("humanoid", "l_palm"), w.true_palm_pose_root(), atol=1e-5)
