"""The collision guard: distance primitives, enclosure of the true bodies, planted near-collisions,
the runtime watchdog, pair rules, and the stop -> brake -> retreat sequence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.braking import BrakingWatch
from controller.distances import (
    capsule_box_distance,
    point_segment_distance,
    segment_aabb_distance,
    segment_segment_closest,
)
from controller.guard_verdicts import GuardError
from controller.safety import DEFAULT_SAFE_POSES, CollisionGuard, SafePoses
from controller.trajectory import MotionLimits, TrajectoryRunner, plan, plan_stops
from drivers import description as kin
from drivers.base import ManualClock
from drivers.description import CollisionModel
from sim_devices.instance import RobotInstance
from sim_devices.world import World

H_LIMITS = np.array([kin.HUMANOID_JOINT_LIMITS_DEG[n] for n in kin.HUMANOID_JOINT_NAMES])
P_LIMITS = np.array([kin.KATANA_MOTOR_LIMITS_DEG[n] for n in kin.KATANA_MOTOR_NAMES])
LAYOUT = kin.NOMINAL_LAYOUT
ROOT_T_BASE = LAYOUT.root_T_katana_base()

# World link -> the guard's bodies that must enclose it.
COVER = {
    "root": ("pelvis", "pole"),
    "torso_pitch_link": ("waist",),
    "chest": ("chest_l", "chest_r", "neck"),
    "neck_roll_link": ("neck",),
    "head": ("head",),
    "l_shoulder_pitch_link": ("shoulder",),
    "l_upper_arm": ("upper_arm",),
    "l_forearm_link": ("upper_arm",),
    "l_forearm": ("forearm",),
    "l_hand": ("hand", "hand_marker"),
    "katana_pan_link": ("placer_base",),
    "katana_upper_arm": ("placer_link2",),
    "katana_forearm": ("placer_link3",),
    "katana_wrist_link": ("placer_link4",),
    "katana_gripper": ("placer_gripper", "block"),
    "red_block": ("block",),
    "katana_mount": ("placer_base", "placer_plate"),
    "table": ("table",),
}


def _limits(names, position_deg, speed_deg_s, accel_deg_s2, jerk_per_s: float) -> MotionLimits:
    """Limits from the tables, the jerk limit ``jerk_per_s`` times the acceleration limit."""
    jerk = {n: jerk_per_s * v for n, v in accel_deg_s2.items()}
    return MotionLimits.from_tables(names, position_deg, speed_deg_s, accel_deg_s2, jerk)


def humanoid_limits() -> MotionLimits:
    return _limits(kin.HUMANOID_JOINT_NAMES, kin.HUMANOID_JOINT_LIMITS_DEG, kin.HUMANOID_MAX_SPEED_DEG_S,
                   kin.HUMANOID_MAX_ACCEL_DEG_S2, 10)


def placer_limits() -> MotionLimits:
    return _limits(kin.KATANA_MOTOR_NAMES, kin.KATANA_MOTOR_LIMITS_DEG, kin.KATANA_MAX_SPEED_DEG_S,
                   kin.KATANA_MAX_ACCEL_DEG_S2, 5)


def block_at(p_root) -> dict[str, float]:
    base_p = np.linalg.solve(ROOT_T_BASE, np.append(np.asarray(p_root, float), 1.0))[:3]
    return kin.katana_ik(kin.NOMINAL_KATANA, base_p)


def polar_block(radius_m: float, angle_deg: float, z_root: float) -> dict[str, float]:
    a = math.radians(angle_deg)
    return block_at((ROOT_T_BASE[0, 3] + radius_m * math.cos(a), ROOT_T_BASE[1, 3] + radius_m * math.sin(a), z_root))


@pytest.fixture(scope="module")
def model() -> CollisionModel:
    return CollisionModel.from_layout(LAYOUT)


@pytest.fixture(scope="module")
def world():
    w = World()
    yield w
    w.close()


@pytest.fixture(scope="module")
def sweep_move():
    """A placer move whose ends are clear of the humanoid at home, but whose pan sweeps the block
    through the humanoid's hand (the hand is 0.386 m from the placer's axis, at -21 deg)."""
    return plan(placer_limits(), polar_block(0.386, 30.0, 0.026), polar_block(0.386, -50.0, 0.026))


# --------------------------------------------------------------------------------------------------
# primitives


def test_segment_segment_matches_brute_force():
    rng = np.random.default_rng(0)
    m = 240
    p0, p1, q0, q1 = (rng.normal(size=(m, 3)) for _ in range(4))
    p1[:40] = p0[:40]  # points
    q1[40:80] = q0[40:80]
    q1[80:120] = q0[80:120] + 0.6 * (p1[80:120] - p0[80:120])  # parallel
    q0[120:160] = p0[120:160] + 0.3 * (p1[120:160] - p0[120:160])  # touching
    d, s, t = segment_segment_closest(p0, p1, q0, q1)
    assert np.all((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1))
    cp = p0 + s[:, None] * (p1 - p0)
    cq = q0 + t[:, None] * (q1 - q0)
    np.testing.assert_allclose(np.linalg.norm(cp - cq, axis=1), d, atol=1e-12)
    np.testing.assert_allclose(d[120:160], 0.0, atol=1e-9)
    u = np.linspace(0.0, 1.0, 121)
    a = p0[:, None] + u[None, :, None] * (p1 - p0)[:, None]
    b = q0[:, None] + u[None, :, None] * (q1 - q0)[:, None]
    brute = np.min(np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1), axis=(1, 2))
    # never above any sampled pair, and below the best one by less than the grid spacing
    step = (np.linalg.norm(p1 - p0, axis=1) + np.linalg.norm(q1 - q0, axis=1)) / 120
    assert np.all(d <= brute + 1e-12)
    assert np.all(d >= brute - step)


def test_point_segment_distance():
    p0 = np.array([0.0, 0.0, 0.0])
    p1 = np.array([1.0, 0.0, 0.0])
    x = np.array([[0.5, 2.0, 0.0], [-3.0, 4.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    np.testing.assert_allclose(point_segment_distance(x, p0, p1), [2.0, 5.0, 0.0, 1.0])
    np.testing.assert_allclose(point_segment_distance(x, p0, p0), np.linalg.norm(x, axis=1))


def _point_box(x, h):
    return np.linalg.norm(np.maximum(np.abs(x) - h, 0.0), axis=-1)


def test_segment_box_matches_brute_force():
    rng = np.random.default_rng(1)
    m = 1500
    p0 = rng.normal(size=(m, 3))
    p1 = rng.normal(size=(m, 3))
    h = np.abs(rng.normal(size=(m, 3))) * 0.5 + 0.02
    p1[:50] = p0[:50]
    p1[50:100, 2] = p0[50:100, 2]  # parallel to a face
    p0[100:150] = 0.0  # starts inside
    d = segment_aabb_distance(p0, p1, h)
    np.testing.assert_allclose(d[100:150], 0.0)
    u = np.linspace(0.0, 1.0, 1001)
    pts = p0[:, None] + u[None, :, None] * (p1 - p0)[:, None]
    brute = np.min(_point_box(pts, h[:, None]), axis=1)
    step = np.linalg.norm(p1 - p0, axis=1) / 1000
    assert np.all(d <= brute + 1e-12)
    assert np.all(d >= brute - step)
    assert np.mean(d == 0.0) > 0.05 and np.mean(d > 0.0) > 0.5  # both cases exercised


def test_capsule_box_distance_with_rotated_boxes():
    rng = np.random.default_rng(2)
    m = 400
    rots = []
    for _ in range(m):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rots.append(q * np.sign(np.linalg.det(q)))
    box_T = np.tile(np.eye(4), (m, 1, 1))
    box_T[:, :3, :3] = np.array(rots)
    box_T[:, :3, 3] = rng.normal(size=(m, 3))
    h = np.abs(rng.normal(size=(m, 3))) * 0.3 + 0.05
    p0 = rng.normal(size=(m, 3))
    p1 = rng.normal(size=(m, 3))
    r = rng.uniform(0.0, 0.1, m)
    d = capsule_box_distance(p0, p1, r, box_T, h)
    u = np.linspace(0.0, 1.0, 2001)
    pts = p0[:, None] + u[None, :, None] * (p1 - p0)[:, None]
    local = np.einsum("nji,nkj->nki", box_T[:, :3, :3], pts - box_T[:, None, :3, 3])
    brute = np.min(_point_box(local, h[:, None]), axis=1) - r
    assert np.all(d <= brute + 1e-12)
    assert np.all(d >= brute - np.linalg.norm(p1 - p0, axis=1) / 2000)


# --------------------------------------------------------------------------------------------------
# the model against the true bodies


def _guard_min(guard: CollisionGuard, dist: np.ndarray, bodies_a, bodies_b) -> float | None:
    index = {frozenset(p): i for i, p in enumerate(guard.pairs)}
    vals = [dist[index[frozenset((a, b))]] for a in bodies_a for b in bodies_b if frozenset((a, b)) in index]
    return min(vals) if vals else None


def _random_configs(seed: int, n: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(H_LIMITS[:, 0], H_LIMITS[:, 1], (n, 16)), rng.uniform(P_LIMITS[:, 0], P_LIMITS[:, 1], (n, 5))


def test_guard_bodies_enclose_the_true_bodies(world, model):
    """Wherever the guard's nominal model says two bodies are apart, the true bodies (pybullet on the
    world's URDFs, nominal robot) are at least that far apart."""
    guard = CollisionGuard(model, margin_m=0.0)
    qh, qp = _random_configs(0, 150)
    dist = guard.distances(qh, qp)
    compared = 0
    tight = []
    for k in range(len(qh)):
        world.set_humanoid_pose_deg(dict(zip(kin.HUMANOID_JOINT_NAMES, qh[k], strict=True)))
        world.set_placer_motors_deg(dict(zip(kin.KATANA_MOTOR_NAMES, qp[k], strict=True)))
        for ct in world.true_contacts(margin_m=0.25):
            if ct.link_a not in COVER or ct.link_b not in COVER:
                continue
            mine = _guard_min(guard, dist[k], COVER[ct.link_a], COVER[ct.link_b])
            if mine is None:
                continue
            compared += 1
            if mine > 0.0:
                assert ct.distance_m >= mine - 1e-6, (ct, mine)
                tight.append(ct.distance_m - mine)
        true_self = world.true_min_distances(max_distance_m=0.25)["arm-body"]
        mine_self = _guard_min(guard, dist[k], ("forearm", "hand", "hand_marker"),
                               ("pelvis", "pole", "waist", "chest_l", "chest_r", "neck", "head"))
        if mine_self > 0.0 and math.isfinite(true_self):
            assert true_self >= mine_self - 1e-6
    assert compared > 1000
    # not absurdly conservative either: the median slack is a few centimetres at most
    assert np.median(tight) < 0.03


def test_margin_covers_a_perturbed_robot(model):
    """The guard knows only nominal geometry; on a sampled robot (joint offsets, link errors, placer
    base error) every configuration it calls safe is contact-free on the true geometry."""
    guard = CollisionGuard(model, margin_m=0.03)
    w = World(RobotInstance.sample(7))
    try:
        qh, qp = _random_configs(1, 300)
        ok = 0
        near = 0
        for k in range(len(qh)):
            status = guard.watch(qh[k], qp[k])
            if not status.ok:
                continue
            ok += 1
            w.set_humanoid_pose_deg(dict(zip(kin.HUMANOID_JOINT_NAMES, qh[k], strict=True)))
            w.set_placer_motors_deg(dict(zip(kin.KATANA_MOTOR_NAMES, qp[k], strict=True)))
            true = w.true_min_distances(max_distance_m=0.5)
            assert min(true.values()) > 0.0, (true, status)
            near += status.distance_m < 0.08
        assert ok > 50 and near > 10
    finally:
        w.close()


# --------------------------------------------------------------------------------------------------
# pairs and the watchdog


def test_pair_table(model):
    guard = CollisionGuard(model)
    pairs = {frozenset(p) for p in guard.pairs}
    assert len(pairs) == len(guard.pairs)
    for p in [("hand", "block"), ("forearm", "placer_link3"), ("head", "placer_gripper"), ("hand", "table"),
              ("block", "table"), ("placer_link4", "placer_base"), ("forearm", "chest_l"), ("hand", "head"),
              ("upper_arm", "head"), ("hand", "placer_plate")]:
        assert frozenset(p) in pairs, p
    for p in [("placer_base", "table"), ("placer_link2", "placer_base"), ("upper_arm", "chest_l"),
              ("placer_link2", "placer_plate"), ("shoulder", "chest_l")]:
        assert frozenset(p) not in pairs, p
    no_self = CollisionGuard(model, check_self=False)
    assert frozenset(("forearm", "chest_l")) not in {frozenset(p) for p in no_self.pairs}
    assert len(no_self.pairs) < len(guard.pairs)


# From the palm at home toward the placer's side, up and to the robot's left: the placer reaches every
# point on it without folding onto its own column.
APPROACH = (-0.5, 0.5, 1.0)


def _approach_block(model, direction, distances_m):
    """Placer poses putting the block centre ``distances_m`` from the palm, along ``direction``."""
    palm = model.humanoid.palm_pose(kin.HUMANOID_HOME_DEG)[:3, 3]
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    return [block_at(palm + s * u) for s in distances_m]


def test_watch_trips_when_measured_positions_come_within_margin(model):
    guard = CollisionGuard(model, margin_m=0.03)
    poses = _approach_block(model, APPROACH, np.linspace(0.30, 0.05, 60))
    statuses = [guard.watch(kin.HUMANOID_HOME_DEG, p) for p in poses]
    hand_block = [guard.min_distances(kin.HUMANOID_HOME_DEG, p)[("hand", "block")] for p in poses]
    assert statuses[0].ok and statuses[-1].stop
    first_stop = next(i for i, s in enumerate(statuses) if s.stop)
    assert all(s.ok for s in statuses[:first_stop])
    stop = statuses[first_stop]
    # the watchdog stops exactly when the closest pair crosses its margin, and names that pair
    assert stop.distance_m < 0.03 <= statuses[first_stop - 1].distance_m
    assert stop.pair[0] in ("hand", "hand_marker", "forearm")
    assert stop.pair[1] in ("block", "placer_gripper", "placer_link4")
    assert np.all(np.diff(hand_block) < 0)
    assert "stop" in str(stop) and "mm" in str(statuses[0])
    assert guard.stats.stops == sum(s.stop for s in statuses) and guard.stats.watch_calls == len(poses)


def test_pair_rule_lets_the_hand_approach_the_block(model):
    strict = CollisionGuard(model, margin_m=0.03)
    reach = CollisionGuard(model, margin_m=0.03, pair_margins={("hand", "block"): 0.005})
    poses = _approach_block(model, APPROACH, np.linspace(0.16, 0.07, 40))
    d = np.array([strict.min_distances(kin.HUMANOID_HOME_DEG, p)[("hand", "block")] for p in poses])
    s_strict = [strict.watch(kin.HUMANOID_HOME_DEG, p) for p in poses]
    s_reach = [reach.watch(kin.HUMANOID_HOME_DEG, p) for p in poses]
    between = (d > 0.006) & (d < 0.028)
    assert between.any()
    for i in np.flatnonzero(between):
        assert s_strict[i].stop
        assert s_reach[i].ok or s_reach[i].pair != ("hand", "block")
    for i in np.flatnonzero(d < 0.004):
        assert s_reach[i].stop
    exempt = CollisionGuard(model, pair_margins={("hand", "block"): None, ("arm", "placer_link"): 0.05})
    assert ("hand", "block") not in exempt.pairs
    k = exempt.pairs.index(("forearm", "placer_link3"))
    assert exempt.margins_m[k] == 0.05
    # a pair named by bodies wins over the same pair named by groups
    both = CollisionGuard(model, pair_margins={("hand", "block"): 0.001, ("hand", "placer"): 0.2})
    assert both.margins_m[both.pairs.index(("hand", "block"))] == 0.001


def test_unmeasured_joints_are_refused_or_taken_from_the_fixed_pose(model):
    head_and_torso = {n: 0.0 for n in kin.HUMANOID_JOINT_NAMES[:9]}  # no arm on any bus
    guard = CollisionGuard(model)
    with pytest.raises(ValueError, match="no position for humanoid joint.*l_shoulder_pitch"):
        guard.watch(head_and_torso, kin.KATANA_PARK_DEG)
    with pytest.raises(ValueError, match="no position for placer motor.*katana_m5"):
        guard.watch(kin.HUMANOID_HOME_DEG, {n: 0.0 for n in kin.KATANA_MOTOR_NAMES[:4]})
    arm = {n: v for n, v in kin.HUMANOID_HOME_DEG.items() if n.startswith("l_")}
    fixed = CollisionGuard(model, fixed_humanoid_deg=arm)
    assert fixed.min_distances(head_and_torso, kin.KATANA_PARK_DEG) == pytest.approx(
        guard.min_distances(kin.HUMANOID_HOME_DEG, kin.KATANA_PARK_DEG))
    neck = plan(humanoid_limits().subset(["neck_pitch"]), [0.0], [-20.0])
    assert fixed.check_plan(neck, kin.KATANA_PARK_DEG, humanoid_pose=head_and_torso).ok
    with pytest.raises(ValueError, match="fixed_humanoid_deg names unknown joints"):
        CollisionGuard(model, fixed_humanoid_deg={"r_elbow": 3.0})


def test_guard_configuration_errors(model):
    with pytest.raises(ValueError, match="margin_m is -0.1"):
        CollisionGuard(model, margin_m=-0.1)
    with pytest.raises(ValueError, match="unknown body or group"):
        CollisionGuard(model, pair_margins={("hand", "banana"): 0.01})
    with pytest.raises(ValueError, match="must be finite or None"):
        CollisionGuard(model, pair_margins={("hand", "block"): math.nan})


# --------------------------------------------------------------------------------------------------
# plans


def test_plan_sweeping_through_the_arm_is_rejected(model, world, sweep_move):
    guard = CollisionGuard(model, margin_m=0.03)
    for end in (0.0, sweep_move.duration_s):
        assert guard.watch(kin.HUMANOID_HOME_DEG, sweep_move.at_time(end)[0]).ok
    check = guard.check_plan(kin.HUMANOID_HOME_DEG, sweep_move, dt_s=0.02)
    assert not check.ok
    assert 0.0 < check.first_violation_t_s < sweep_move.duration_s
    assert check.pair[0] in ("hand", "forearm") and check.pair[1] in ("block", "placer_gripper", "placer_link4")
    assert check.distance_m < 0.04 and check.min_distance_m < 0.0
    # the true bodies would indeed have collided along this move
    world.set_humanoid_pose_deg(kin.HUMANOID_HOME_DEG)
    true_min = math.inf
    for t in np.arange(0.0, sweep_move.duration_s, 0.01):
        world.set_placer_motors_deg(dict(zip(kin.KATANA_MOTOR_NAMES, sweep_move.at_time(t)[0], strict=True)))
        true_min = min(true_min, world.true_min_distances()["humanoid-placer"])
    assert true_min < 0.0
    # the same move with the humanoid in its safe pose passes
    safe = guard.check_plan(DEFAULT_SAFE_POSES.humanoid_deg, sweep_move, dt_s=0.02)
    assert safe.ok and safe.first_violation_t_s is None and safe.min_distance_m > 0.04
    assert guard.stats.plans_checked == 2 and guard.stats.plans_rejected == 1


def test_a_collision_between_samples_is_still_caught(model, sweep_move):
    guard = CollisionGuard(model, margin_m=0.03)
    home = kin.HUMANOID_HOME_DEG
    coarse = None
    for dt in np.arange(0.2, 0.9, 0.05):
        samples = sweep_move.sample(dt)
        if all(guard.watch(home, q).ok for q in samples.position_deg):
            coarse = dt
            break
    assert coarse is not None  # a grid whose every sample looks safe
    assert not guard.check_plan(home, sweep_move, dt_s=coarse).ok


def test_both_robots_moving_and_partial_moves(model):
    guard = CollisionGuard(model, margin_m=0.03)
    hl = humanoid_limits()
    arm = hl.subset(kin.ARM_JOINT_NAMES)
    start = {n: kin.HUMANOID_HOME_DEG[n] for n in kin.ARM_JOINT_NAMES}
    safe = {n: DEFAULT_SAFE_POSES.humanoid_deg[n] for n in kin.ARM_JOINT_NAMES}
    arm_move = plan(arm, start, safe)
    p_move = plan(placer_limits(), kin.KATANA_PARK_DEG, polar_block(0.35, 0.0, 0.1))
    with pytest.raises(ValueError, match="does not cover torso_pitch"):
        guard.check_plan(arm_move, p_move)
    check = guard.check_plan(arm_move, p_move, humanoid_pose=kin.HUMANOID_HOME_DEG)
    assert check.ok
    assert check.samples == math.floor(max(arm_move.duration_s, p_move.duration_s) / 0.02) + 2
    with pytest.raises(ValueError, match="dt_s"):
        guard.check_plan(arm_move, p_move, dt_s=0.0, humanoid_pose=kin.HUMANOID_HOME_DEG)


# --------------------------------------------------------------------------------------------------
# stop, brake, retreat


def test_run_with_watch_stops_brakes_and_retreats_without_contact(model, sweep_move):
    """The collection loop's sequence on a move that was (wrongly) started unchecked: the braking
    watch stops it in time, both robots brake within their limits, and the retreat to the safe poses
    is checked and runs clean — no true contact at any point."""
    guard = CollisionGuard(model, margin_m=0.03)
    hl, pl = humanoid_limits(), placer_limits()
    start = dict(zip(kin.KATANA_MOTOR_NAMES, sweep_move.at_time(0.0)[0], strict=True))
    w = World(humanoid_pose_deg=kin.HUMANOID_HOME_DEG, placer_motors_deg=start)
    try:
        clock = ManualClock()
        runner = TrajectoryRunner(clock, rate_hz=100.0)
        state = {"h": dict(kin.HUMANOID_HOME_DEG), "p": start}
        true_min = [math.inf]

        def humanoid_sink(sp):
            state["h"].update(sp.as_dict())
            w.set_humanoid_pose_deg(sp.as_dict())

        def placer_sink(sp):
            state["p"] = sp.as_dict()
            w.set_placer_motors_deg(sp.as_dict())
            true_min[0] = min(true_min[0], min(w.true_min_distances().values()))

        hold = plan(hl, kin.HUMANOID_HOME_DEG, kin.HUMANOID_HOME_DEG)
        watch = BrakingWatch(guard, [hold, sweep_move], [hl, pl], tick_s=runner.dt_s, check_every=5,
                             measured=lambda: (state["h"], state["p"]))
        result = runner.run([hold, sweep_move], [humanoid_sink, placer_sink], monitor=watch)
        assert not result.completed and result.stopped_by.stop
        assert 0.0 < result.t_s < sweep_move.duration_s and watch.brake_checks > 3
        assert round(result.t_s * 100) % 5 == 0  # a braking-path stop comes on a check tick
        brakes = plan_stops(result.last_setpoints, [hl, pl])
        assert brakes[1].duration_s > 0.2  # it was moving fast: a stop at the margin would be too late
        assert runner.run(brakes, [humanoid_sink, placer_sink]).completed
        assert true_min[0] > 0.0  # stopped and braked before the true bodies touched
        assert guard.watch(state["h"], state["p"]).ok  # braked clear of the margin

        retreat = guard.retreat_plan(state["h"], state["p"], hl, pl)
        assert guard.stats.retreats_planned == 1
        assert all(c.ok for c in retreat.checks) and retreat.duration_s > 0
        for stage in retreat.stages:
            assert runner.run(list(stage), [humanoid_sink, placer_sink]).completed
        assert true_min[0] > 0.0
        for name, value in DEFAULT_SAFE_POSES.humanoid_deg.items():
            assert state["h"][name] == pytest.approx(value, abs=1e-6)
        for name, value in DEFAULT_SAFE_POSES.placer_deg.items():
            assert state["p"][name] == pytest.approx(value, abs=1e-6)
        assert guard.watch(state["h"], state["p"]).ok
    finally:
        w.close()


def test_braking_watch_lets_a_checked_move_run(model):
    guard = CollisionGuard(model, margin_m=0.03)
    hl, pl = humanoid_limits(), placer_limits()
    h_move = plan(hl, kin.HUMANOID_HOME_DEG, kin.HUMANOID_HOME_DEG | {"neck_pitch": -20.0, "torso_yaw": 10.0})
    p_move = plan(pl, kin.KATANA_PARK_DEG, polar_block(0.35, 10.0, 0.1))
    assert guard.check_plan(h_move, p_move).ok
    runner = TrajectoryRunner(ManualClock(), rate_hz=50.0)
    watch = BrakingWatch(guard, [h_move, p_move], [hl, pl], tick_s=runner.dt_s, check_every=2)
    result = runner.run([h_move, p_move], [lambda sp: None, lambda sp: None], monitor=watch)
    assert result.completed and watch.brake_checks > 10 and watch.ticks == result.ticks
    assert guard.stats.plans_checked == 1  # brake checks are not counted as plans
    with pytest.raises(ValueError, match="tick_s"):
        BrakingWatch(guard, [h_move, p_move], [hl, pl], tick_s=-1.0)
    with pytest.raises(ValueError, match="check_every"):
        BrakingWatch(guard, [h_move, p_move], [hl, pl], tick_s=0.01, check_every=0)


def test_retreat_may_leave_but_not_deepen_a_violation(model):
    guard = CollisionGuard(model, margin_m=0.03)
    hl, pl = humanoid_limits(), placer_limits()
    # the marker on the palm meets the block first, 10 cm out: from there the placer can back away
    close, deepest = _approach_block(model, APPROACH, [0.10, 0.05])
    assert guard.watch(kin.HUMANOID_HOME_DEG, close).stop
    retreat = guard.retreat_plan(kin.HUMANOID_HOME_DEG, close, hl, pl)
    assert retreat.strategy in ("together", "placer first", "humanoid first")
    # A move that pushes the block further into the hand is refused even with the start allowance.
    deeper = plan(pl, close, deepest)
    assert not guard.check_plan(kin.HUMANOID_HOME_DEG, deeper, allow_start_violation=True).ok


def test_retreat_that_cannot_be_made_safe_is_refused(model):
    guard = CollisionGuard(model, margin_m=0.03)
    into_table = SafePoses(humanoid_deg={"l_shoulder_pitch": -40.0, "l_shoulder_roll": 20.0, "l_elbow": 15.0,
                                         "torso_pitch": 40.0})
    with pytest.raises(GuardError, match="no way to the safe poses"):
        guard.retreat_plan(kin.HUMANOID_HOME_DEG, kin.KATANA_PARK_DEG, humanoid_limits(), placer_limits(),
                           safe=into_table)
    with pytest.raises(GuardError, match="no current position"):
        guard.retreat_plan({"l_elbow": 30.0}, kin.KATANA_PARK_DEG, humanoid_limits(), placer_limits())
