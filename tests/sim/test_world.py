"""The pybullet world: models agree with the kinematics, servos obey their limits, contacts are seen."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers import description as kin
from drivers.base import ManualClock
from sim_devices.instance import RobotInstance
from sim_devices.models import build
from sim_devices.world import ROOT_T_KATANA_BASE_NOMINAL, WorkspaceError, World, WorldError


@pytest.fixture(scope="module")
def world():
    w = World(RobotInstance.sample(11))
    yield w
    w.close()


def random_pose(rng: np.random.Generator) -> dict[str, float]:
    return {n: float(rng.uniform(lo, hi)) for n, (lo, hi) in kin.HUMANOID_JOINT_LIMITS_DEG.items()}


def random_motors(rng: np.random.Generator) -> dict[str, float]:
    return {n: float(rng.uniform(lo, hi)) for n, (lo, hi) in kin.KATANA_MOTOR_LIMITS_DEG.items()}


def test_committed_urdfs_are_the_generated_ones():
    for name, text in (
        ("katana_mount.urdf", build.katana_mount_urdf()),
        ("table.urdf", build.table_urdf()),
    ):
        assert (build.MODELS_DIR / name).read_text(encoding="utf-8") == text, f"{name} is stale: rerun build"


@pytest.mark.parametrize("seed", [None, 11])
def test_pybullet_links_match_true_forward_kinematics(seed):
    instance = RobotInstance.nominal() if seed is None else RobotInstance.sample(seed)
    rng = np.random.default_rng(5)
    with World(instance) as w:
        for _ in range(8):
            w.set_humanoid_pose_deg(random_pose(rng))
            w.set_placer_motors_deg(random_motors(rng))
            for eye in ("left", "right"):
                np.testing.assert_allclose(
                    w.link_pose_root("humanoid", f"{eye}_camera"), w.true_eye_pose_root(eye), atol=1e-6
                )
            np.testing.assert_allclose(w.link_pose_root("humanoid", "l_palm"), w.true_palm_pose_root(), atol=1e-6)
            np.testing.assert_allclose(w.link_pose_root("placer", "red_block"), w.true_block_pose_root(), atol=1e-6)
            # the intermediate arm frames too: URDF link k is DH frame k rotated by its joint angle
            frames = kin.link_frames_arm(w.true_humanoid, w.humanoid_joints_deg())
            np.testing.assert_allclose(
                w.link_pose_root("humanoid", "l_hand")[:3, 3], frames[9][:3, 3], atol=1e-6
            )


def test_true_geometry_differs_from_nominal_by_the_instance():
    inst = RobotInstance.sample(11)
    with World(inst) as w:
        q = {"neck_pitch": -10.0, "eyes_version": 5.0}
        w.set_humanoid_pose_deg(q)
        true_eye = w.true_eye_pose_root("left")
        nominal_eye = kin.eye_pose(kin.NOMINAL_HUMANOID, {**kin.HUMANOID_HOME_DEG, **q}, "left")
        angle = math.degrees(math.acos(np.clip(np.dot(true_eye[:3, 2], nominal_eye[:3, 2]), -1, 1)))
        assert 0.3 < angle < 10.0
        assert 0.0 < np.linalg.norm(true_eye[:3, 3] - nominal_eye[:3, 3]) < 0.02
        base_err = np.linalg.norm(w.root_T_placer_base[:3, 3] - ROOT_T_KATANA_BASE_NOMINAL[:3, 3])
        assert 0.002 < base_err < 0.01


def test_servos_follow_targets_under_limits(world):
    world.set_humanoid_pose_deg({"neck_yaw": 0.0})
    clock = world.clock
    assert isinstance(clock, ManualClock)
    world.humanoid.set_joint_target_deg("neck_yaw", 40.0)
    vmax = kin.HUMANOID_MAX_SPEED_DEG_S["neck_yaw"]
    prev, t_prev = world.humanoid.joint_position_deg("neck_yaw"), clock.now()
    speeds = []
    for _ in range(100):
        clock.advance(0.01)
        pos = world.humanoid.joint_position_deg("neck_yaw")
        speeds.append((pos - prev) / (clock.now() - t_prev))
        prev, t_prev = pos, clock.now()
    assert max(speeds) <= vmax * 1.001
    assert max(speeds) > 0.9 * vmax  # it does cruise at the limit on a long move
    assert world.humanoid.joint_position_deg("neck_yaw") == pytest.approx(40.0)
    assert not world.humanoid.joint_moving("neck_yaw")
    # a target beyond the mechanical limit stops at the limit
    world.humanoid.set_joint_target_deg("neck_yaw", 90.0)
    clock.advance(2.0)
    assert world.humanoid.joint_position_deg("neck_yaw") == pytest.approx(45.0)
    world.set_humanoid_pose_deg({"neck_yaw": 0.0})


def test_sim_clock_is_lockstep_with_carry(world):
    world.set_placer_motors_deg(kin.KATANA_PARK_DEG)
    world.clear_placer_collision()
    ticks = []
    world.clock.add_listener(ticks.append)
    t0 = world.clock.now()
    world.placer.set_joint_target_deg("katana_m1", 10.0)
    for _ in range(7):
        world.clock.sleep(0.0013)  # not a multiple of the substep
    assert world.clock.now() == pytest.approx(t0 + 7 * 0.0013)
    assert len(ticks) == 7
    moved = world.placer.joint_position_deg("katana_m1")
    # servos integrated whole substeps only: 4 substeps of 2 ms in 9.1 ms
    acc = kin.KATANA_MAX_ACCEL_DEG_S2["katana_m1"]
    assert moved == pytest.approx(0.5 * acc * 0.008**2, rel=0.05)
    world.clock._listeners.remove(ticks.append)
    world.clock.advance(3.0)
    assert world.placer.joint_position_deg("katana_m1") == pytest.approx(10.0)
    with pytest.raises(ValueError):
        world.clock.advance(-1.0)
    world.set_placer_motors_deg(kin.KATANA_PARK_DEG)


def test_bad_poses_are_refused(world):
    with pytest.raises(WorldError, match="neck_pitch"):
        world.set_humanoid_pose_deg({"neck_pitch": 50.0})
    with pytest.raises(WorldError, match="unknown joint 'neck'"):
        world.set_humanoid_pose_deg({"neck": 0.0})
    with pytest.raises(WorldError, match="katana_m2"):
        world.set_placer_motors_deg({"katana_m2": 170.0})
    with pytest.raises(ValueError):
        World(renderer="vulkan")


def test_block_placement_and_workspace(world):
    p = np.array([-0.36, -0.08, 0.05])
    world.place_block_root(p)
    np.testing.assert_allclose(world.true_block_position_root(), p, atol=1e-9)
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        world.place_block_root((0.3, 0.0, 0.0))
    with pytest.raises(WorkspaceError, match="out of the placer's reach"):
        world.place_block_root((-0.1, 0.6, 0.4), check_workspace=False)
    rng = np.random.default_rng(2)
    lo, hi = np.array(world.layout.block_workspace_min_m), np.array(world.layout.block_workspace_max_m)
    placed = 0
    for _ in range(40):
        q = rng.uniform(lo, hi)
        try:
            world.place_block_root(q)
        except WorkspaceError:
            continue
        placed += 1
        np.testing.assert_allclose(world.true_block_position_root(), q, atol=1e-9)
        d = world.true_min_distances()
        assert d["placer-table"] > 0.0
    assert placed >= 30  # most of the workspace is reachable
    world.set_placer_motors_deg(kin.KATANA_PARK_DEG)


def test_distances_and_contacts():
    with World(RobotInstance.sample(3)) as w:
        d = w.true_min_distances()
        assert set(d) == {"humanoid-placer", "humanoid-table", "placer-table", "placer-mount", "arm-body"}
        assert all(v > 0.0 for v in d.values()), d
        assert w.true_contacts() == []
        # drive the placer's block down into the table: the world sees the contact and freezes it
        w.place_block_root((-0.40, -0.05, -0.04), check_workspace=False)
        start = dict(w.placer_motors_deg())
        w.placer.set_joint_target_deg("katana_m2", start["katana_m2"] - 40.0)
        w.clock.advance(2.0)
        assert w.placer_collided
        assert any(ct.body_b == "table" for ct in w.contact_events)
        frozen = w.placer.joint_position_deg("katana_m2")
        assert frozen > start["katana_m2"] - 40.0
        w.clock.advance(0.5)
        assert w.placer.joint_position_deg("katana_m2") == frozen
        assert w.true_min_distances()["placer-table"] < 0.01
        w.clear_placer_collision()
        assert not w.placer_collided
        # once cleared, the arm can back out of the contact it is in
        n_events = len(w.contact_events)
        w.placer.set_joint_target_deg("katana_m2", start["katana_m2"])
        w.clock.advance(2.0)
        assert w.placer.joint_position_deg("katana_m2") == pytest.approx(start["katana_m2"])
        assert not w.placer_collided and len(w.contact_events) == n_events
        assert w.true_min_distances()["placer-table"] > 0.0
        # the humanoid's hand pushed into the placer's block is a humanoid-placer contact
        w.set_placer_motors_deg(kin.KATANA_PARK_DEG)
        w.place_block_root(w.true_palm_position_root() + np.array([0.0, 0.0, 0.0]), check_workspace=False)
        assert any({ct.body_a, ct.body_b} == {"humanoid", "placer"} for ct in w.true_contacts())


def test_arm_down_pose_keeps_the_hand_out_of_the_placer_workspace():
    with World(RobotInstance.sample(2), humanoid_pose_deg=kin.HUMANOID_ARM_DOWN_DEG) as w:
        rng = np.random.default_rng(0)
        lo, hi = np.array(w.layout.block_workspace_min_m), np.array(w.layout.block_workspace_max_m)
        assert w.true_min_distances()["arm-body"] > 0.0
        for _ in range(60):
            try:
                w.place_block_root(rng.uniform(lo, hi))
            except WorkspaceError:
                continue
            assert w.true_min_distances()["humanoid-placer"] > 0.0
