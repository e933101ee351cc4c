"""Reference-point placement and gaze poses for the collection loop (no simulation needed)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.placement import (
    GazeSolver,
    PlacementError,
    PoseSampler,
    PoseSpec,
    ReferencePoint,
    ReferencePointPlanner,
    Workspace,
    scrambled_halton,
)
from controller.safety import DEFAULT_SAFE_POSES, CollisionGuard
from drivers import description as kin
from drivers.description import CollisionModel

ARM = {n: DEFAULT_SAFE_POSES.humanoid_deg[n] for n in kin.ARM_JOINT_NAMES}
BUS_JOINTS = kin.HUMANOID_JOINT_NAMES  # every joint on a bus, as in the sim profile
LIMITS = {n: kin.HUMANOID_JOINT_LIMITS_DEG[n] for n in BUS_JOINTS}


def _star_discrepancy_proxy(u: np.ndarray, boxes: int = 400, seed: int = 0) -> float:
    """Largest |fraction of points in [0, b) - volume of [0, b)| over random anchored boxes."""
    b = np.random.default_rng(seed).random((boxes, u.shape[1]))
    inside = np.all(u[None, :, :] < b[:, None, :], axis=2).mean(axis=1)
    return float(np.max(np.abs(inside - np.prod(b, axis=1))))


def test_scrambled_halton_is_deterministic_in_the_unit_cube_and_more_even_than_random():
    u = scrambled_halton(256, 3, seed=5)
    assert u.shape == (256, 3) and np.all((u >= 0) & (u < 1))
    assert np.array_equal(u, scrambled_halton(256, 3, seed=5))
    assert not np.array_equal(u, scrambled_halton(256, 3, seed=6))
    # a later start continues the same sequence
    assert np.allclose(scrambled_halton(10, 3, seed=5, start=100), u[100:110])
    rnd = np.random.default_rng(1).random((256, 3))
    assert _star_discrepancy_proxy(u) < 0.6 * _star_discrepancy_proxy(rnd)


def test_scrambled_halton_refuses_bad_dimensions():
    with pytest.raises(PlacementError):
        scrambled_halton(4, 0, seed=0)
    with pytest.raises(PlacementError):
        scrambled_halton(4, 11, seed=0)


def test_workspace_refuses_an_empty_box():
    with pytest.raises(PlacementError, match="empty"):
        Workspace((0.0, 0.0, 0.0), (0.0, 1.0, 1.0))


def test_gaze_fixates_the_point_with_both_nominal_eyes():
    g = GazeSolver()
    p = np.array([-0.38, -0.12, 0.06])
    pose = g.look_at({"torso_pitch": 12.0, "torso_yaw": -8.0, **ARM}, p, neck_share=0.7)
    for eye in ("left", "right"):
        t = kin.eye_pose(kin.NOMINAL_HUMANOID, pose, eye)
        pe = t[:3, :3].T @ (p - t[:3, 3])
        assert pe[2] > 0.1
        assert abs(pe[0] / pe[2]) < 1e-6 and abs(pe[1] / pe[2]) < 1e-6
    # the eye poses of the solver are the drivers' nominal kinematics
    head = g.head_frame(pose)
    for eye, t in g.eye_poses(head, pose).items():
        assert np.allclose(t, kin.eye_pose(kin.NOMINAL_HUMANOID, pose, eye), atol=1e-12)
    uv = g.project(pose, p[None])
    assert np.allclose(uv["left"], [[320.0, 240.0]], atol=1e-4)


def test_pose_sampler_is_counter_based_within_limits_and_sees_the_block():
    g = GazeSolver()
    ps = PoseSampler(PoseSpec(), BUS_JOINTS, LIMITS, g, ARM, seed=3)
    p = np.array([-0.35, -0.05, 0.08])
    poses = [ps.propose(p, rp_id=7, attempt=k) for k in range(12)]
    assert all(q is not None for q in poses)
    for q in poses:
        for n, v in q.items():
            lo, hi = LIMITS[n]
            assert lo <= v <= hi, n
        assert g.block_in_view(q, p, 40.0)
        assert all(q[n] == ARM[n] for n in ARM)  # the arm keeps its configured pose
    # the same (seed, rp, attempt) always gives the same pose, whatever was drawn before
    again = PoseSampler(PoseSpec(), BUS_JOINTS, LIMITS, g, ARM, seed=3)
    assert again.propose(p, 7, 5) == poses[5]
    assert PoseSampler(PoseSpec(), BUS_JOINTS, LIMITS, g, ARM, seed=4).propose(p, 7, 5) != poses[5]
    # torso draws are shared by torso_hold consecutive attempts
    assert poses[0]["torso_yaw"] == poses[1]["torso_yaw"]
    assert poses[1]["torso_yaw"] != poses[2]["torso_yaw"]


def test_pose_tour_starts_with_pose_zero_and_shortens_the_moves():
    ps = PoseSampler(PoseSpec(torso_hold=1), BUS_JOINTS, LIMITS, GazeSolver(), ARM, seed=1)
    p = np.array([-0.33, 0.02, 0.10])
    speeds = {n: 100.0 for n in BUS_JOINTS}
    order = ps.tour(p, 3, 10, speeds)
    assert order[0] == 0 and sorted(order) == list(range(10))
    assert ps.tour(p, 3, 10, speeds) == order
    q = [np.array([ps.propose(p, 3, k)[n] for n in BUS_JOINTS]) for k in range(10)]

    def length(seq):
        return sum(np.max(np.abs(q[b] - q[a])) for a, b in zip(seq, seq[1:], strict=False))

    assert length(order) < length(list(range(10)))


def test_pose_spec_refuses_ranges_outside_the_limits():
    with pytest.raises(PlacementError, match="torso_pitch"):
        PoseSampler(PoseSpec(torso_pitch_deg=(0.0, 80.0)), BUS_JOINTS, LIMITS, GazeSolver(), ARM)
    with pytest.raises(PlacementError, match="neck_share"):
        PoseSampler(PoseSpec(neck_share=(0.5, 1.5)), BUS_JOINTS, LIMITS, GazeSolver(), ARM)


@pytest.fixture(scope="module")
def planner() -> ReferencePointPlanner:
    base = kin.NOMINAL_LAYOUT.root_T_katana_base()
    guard = CollisionGuard(CollisionModel.from_layout(), fixed_humanoid_deg=ARM,
                           pair_margins={("block", "table"): 0.01, ("placer_gripper", "table"): 0.01})
    neutral = {**ARM, **{n: 0.0 for n in kin.HUMANOID_JOINT_NAMES[:9]}}
    return ReferencePointPlanner(base, guard, Workspace.from_layout(), GazeSolver(), neutral)


@pytest.mark.parametrize("placement", ["coverage", "random"])
def test_planned_reference_points_are_reachable_visible_and_guard_safe(planner, placement):
    rps, report = planner.plan(24, placement, seed=2)
    assert [rp.rp_id for rp in rps] == list(range(24))
    assert report.candidates >= 24
    base_T_root = kin.invert_transform(planner.root_T_base)
    for rp in rps:
        p = np.asarray(rp.position_root_m)
        assert planner.workspace.contains(p)
        # the stored motors put the nominal block exactly there
        block = planner.root_T_base @ kin.katana_block_pose(kin.NOMINAL_KATANA, rp.motors_deg)
        assert np.allclose(block[:3, 3], p, atol=1e-9)
        assert base_T_root.shape == (4, 4)
        assert ReferencePoint.from_dict(rp.to_dict()) == rp
    again, _ = planner.plan(24, placement, seed=2)
    assert again == rps


def test_coverage_spreads_reference_points_more_evenly_than_random(planner):
    def min_gap(rps):
        p = np.array([rp.position_root_m for rp in rps])
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 9
        return float(d.min(axis=1).mean())

    cov, _ = planner.plan(30, "coverage", seed=0)
    rnd = [planner.plan(30, "random", seed=s)[0] for s in range(3)]
    assert min_gap(cov) > max(min_gap(r) for r in rnd)


def test_planner_refuses_points_by_reason(planner):
    assert planner.check((0.5, 0.0, 0.0)) == (None, "outside")
    # right above the Katana base, lowest in the workspace: the gripper folds onto its own column
    motors, reason = planner.check((-0.50, -0.06, -0.03))
    assert motors is None and reason in ("ik", "guard")
    motors, reason = planner.check((-0.34, -0.05, 0.08))
    assert reason is None and set(motors) == set(kin.KATANA_MOTOR_NAMES)
    with pytest.raises(PlacementError, match="placement"):
        planner.plan(3, "grid")
