"""The reach controller on a kinematic arm: convergence on targets given directly, joint limits,
refusal of unreachable targets, the guard stopping it; and its parts (the arm model, the damped
least squares with limits, inverse kinematics, the target filter, the configuration checks); the
hand correction, that takes out the arm model's error seen at the hand's marker."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.reach import (
    ARM,
    ArmLimits,
    ArmModel,
    FixedTarget,
    GraspGeometry,
    HandCorrection,
    IKConfig,
    Phase,
    ReachConfig,
    ReachController,
    ReachError,
    ReachOutcome,
    TargetEstimate,
    TargetFilter,
    VisionConfig,
    VisualTarget,
    dls_solve,
    grasp_pair_margins,
    grasp_point_root,
    solve_ik,
)
from controller.safety import CollisionGuard
from drivers import description as kin
from drivers.base import LimitError, ManualClock, Reading
from drivers.description import CollisionModel, HumanoidKinematics
from sim_devices.instance import RobotInstance
from sim_devices.plant import ServoBank

TORSO = {"torso_pitch": 15.0, "torso_roll": 0.0, "torso_yaw": 0.0}
READY = {"l_shoulder_pitch": -60.0, "l_shoulder_roll": 90.0, "l_shoulder_yaw": 0.0, "l_elbow": 60.0,
         "l_wrist_prosup": 0.0, "l_wrist_pitch": 0.0, "l_wrist_yaw": 0.0}
REACHABLE = [(-0.36, -0.20, 0.05), (-0.36, -0.12, 0.12), (-0.37, -0.19, 0.145)]


class FakeArm:
    """Kinematic servos behind a position-direct interface that checks set points as a driver does."""

    def __init__(self, clock: ManualClock, start: dict[str, float]) -> None:
        self.clock = clock
        self.bank = ServoBank()
        for n in kin.HUMANOID_JOINT_NAMES:
            lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[n]
            self.bank.add_joint(n, start.get(n, 0.0), kin.HUMANOID_MAX_SPEED_DEG_S[n],
                                kin.HUMANOID_MAX_ACCEL_DEG_S2[n], lo, hi)
        self._t = clock.now()
        self._last: dict[str, tuple[float, float]] = {}
        self.commands = 0
        self.sent: list[dict[str, float]] = []
        clock.add_listener(self._tick)

    def _tick(self, t: float) -> None:
        self.bank.step(t - self._t)
        self._t = t

    def positions(self, names=None):
        now = self.clock.now()
        return {n: Reading(self.bank.joint_position_deg(n), now, 0) for n in kin.HUMANOID_JOINT_NAMES}

    def move_direct(self, targets: dict[str, float]) -> None:
        now = self.clock.now()
        for n, v in targets.items():
            lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[n]
            if not lo <= v <= hi:
                raise LimitError(f"{n}: {v} outside [{lo}, {hi}]")
            prev = self._last.get(n)
            ref, dt = (self.bank.joint_position_deg(n), 0.01) if prev is None else (prev[0], max(now - prev[1], 0.01))
            if abs(v - ref) > kin.HUMANOID_MAX_SPEED_DEG_S[n] * dt * 1.05 + 1e-6:
                raise LimitError(f"{n}: step {v - ref:+.3f} deg in {dt * 1000:.0f} ms is too fast")
            self._last[n] = (v, now)
            self.bank.set_joint_target_deg(n, v)
        self.commands += 1
        self.sent.append(dict(targets))

    def joints(self) -> dict[str, float]:
        return {n: self.bank.joint_position_deg(n) for n in kin.HUMANOID_JOINT_NAMES}


def _start(arm_deg=READY) -> dict[str, float]:
    j = dict(kin.HUMANOID_HOME_DEG)
    j.update(TORSO)
    j.update(arm_deg)
    return j


@pytest.fixture
def rig():
    clock = ManualClock()
    arm = FakeArm(clock, _start())
    return clock, arm, ReachController(arm, arm, clock)


# ------------------------------------------------------------------------------------ the arm model


def test_arm_model_matches_the_control_kinematics_and_finite_differences():
    geom = RobotInstance.sample(3).true_humanoid_geometry()
    am, hk = ArmModel(geom), HumanoidKinematics(geom)
    rng = np.random.default_rng(0)
    grasp = GraspGeometry.for_block()
    for _ in range(5):
        j = {n: float(rng.uniform(*kin.HUMANOID_JOINT_LIMITS_DEG[n])) for n in kin.HUMANOID_JOINT_NAMES}
        palm, jac = hk.palm_pose_and_jacobian(j)
        assert np.allclose(am.palm_pose(j), palm, atol=1e-12)
        torso, q = am.torso_deg(j), np.array([j[n] for n in ARM])
        g, nrm, ax, jg, _ = am.task(torso, q, grasp)
        assert np.allclose(jg[3:], jac[3:], atol=1e-12)
        assert np.allclose(g, grasp_point_root(palm, grasp), atol=1e-12)
        h = 1e-6
        for k in range(7):
            dq = q.copy()
            dq[k] += math.degrees(h)
            g2 = am.task(torso, dq, grasp)[0]
            assert np.allclose((g2 - g) / h, jg[:3, k], atol=1e-6)


def test_grasp_point_sits_half_a_block_above_the_palm_surface():
    grasp = GraspGeometry.for_block(standoff_m=0.0)
    g = np.array(grasp.grasp_point_m)
    n = np.array(grasp.normal)
    axis = np.array(grasp.axis)
    last = kin.NOMINAL_HUMANOID.left_arm_links[-1]
    wrist = np.array([-last.a_m, 0.0, -last.d_m])
    centre = wrist / 2
    off = g - centre
    assert abs(np.dot(n, axis)) < 1e-12
    assert np.dot(off, n) == pytest.approx(0.015 + 0.02)
    assert np.dot(np.array(GraspGeometry.for_block().grasp_point_m) - centre, n) == pytest.approx(0.015 + 0.02 + 0.008)
    assert np.dot(off, axis) == pytest.approx(0.045)


# ------------------------------------------------------------------------------- least squares


def test_dls_solves_the_task_and_keeps_within_bounds():
    rng = np.random.default_rng(1)
    jac = rng.normal(size=(6, 7))
    x_true = rng.normal(size=7) * 0.1
    task = jac @ x_true
    w = np.ones(6)
    free = dls_solve(jac, task, w, np.full(7, -10.0), np.full(7, 10.0), 1e-6)
    assert np.allclose(jac @ free, task, atol=1e-6)
    lo, hi = np.full(7, -0.05), np.full(7, 0.05)
    x = dls_solve(jac, task, w, lo, hi, 1e-3)
    assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)
    # the saturated solution is still as good as clipping the free one, or better
    assert np.linalg.norm(jac @ x - task) <= np.linalg.norm(jac @ np.clip(free, lo, hi) - task) + 1e-9


def test_dls_null_space_term_leaves_the_task_alone():
    rng = np.random.default_rng(2)
    jac = rng.normal(size=(3, 7))
    task = rng.normal(size=3)
    big = np.full(7, 10.0)
    a = dls_solve(jac, task, np.ones(3), -big, big, 1e-6)
    b = dls_solve(jac, task, np.ones(3), -big, big, 1e-6, null=rng.normal(size=7))
    assert np.allclose(jac @ a, jac @ b, atol=1e-6)
    assert not np.allclose(a, b)


def test_ik_reaches_reachable_points_and_refuses_far_ones():
    base = _start()
    for p in REACHABLE:
        r = solve_ik(p, base, restarts=[dict(kin.HUMANOID_HOME_DEG)])
        assert r.converged, (p, r)
        lim = ArmLimits.nominal()
        assert np.all(r.q_deg >= lim.min_deg) and np.all(r.q_deg <= lim.max_deg)
        j = dict(base)
        j.update(r.as_dict())
        g = grasp_point_root(ArmModel().palm_pose(j), GraspGeometry.for_block())
        assert np.linalg.norm(g - np.array(p)) < 0.002
    far = solve_ik((-0.70, -0.20, 0.10), base)
    assert not far.converged and far.position_error_m > 0.05


# --------------------------------------------------------------------------------- the controller


@pytest.mark.parametrize("p", REACHABLE[:2])
def test_controller_converges_on_a_given_target(rig, p):
    clock, arm, ctl = rig
    res = ctl.reach(FixedTarget(p))
    assert res.outcome is ReachOutcome.REACHED, res.message
    # the fake arm moves with the nominal geometry, so the real grasp point is where the model says
    clock.sleep(0.3)
    g = grasp_point_root(ArmModel().palm_pose(arm.joints()), ctl.grasp)
    assert np.linalg.norm(g - np.array(p)) < 0.004
    n = ArmModel().palm_pose(arm.joints())[:3, :3] @ np.array(ctl.grasp.normal)
    assert n[2] > math.cos(math.radians(ctl.config.orientation_tolerance_deg))  # the palm faces up
    assert res.duration_s < ctl.config.timeout_s
    # the controller's own timings are recorded
    assert res.tick_ms.size == res.ticks and np.all(res.tick_ms >= 0)


def test_reach_goes_through_its_phases_in_order_and_the_waypoint_settings_act(rig):
    clock, arm, ctl = rig
    res = ctl.reach(FixedTarget(REACHABLE[0]))
    assert res.reached, res.message
    seen = [int(p) for i, p in enumerate(res.trace_phase) if i == 0 or p != res.trace_phase[i - 1]]
    assert seen == [Phase.LOOK, Phase.SIDE, Phase.VIA, Phase.APPROACH, Phase.CLOSE]
    # no side step: SIDE turns into VIA at once (the first tick's phase is recorded after the switch)
    straight = ReachController(arm, arm, clock, config=ReachConfig(side_y_m=None)).reach(FixedTarget(REACHABLE[0]))
    assert straight.reached and Phase.SIDE not in set(straight.trace_phase.tolist())


def test_controller_keeps_every_command_within_the_joint_limits():
    clock = ManualClock()
    arm = FakeArm(clock, _start())
    nominal = ArmLimits.nominal()
    # narrow ranges for the elbow and the shoulder roll that the reach would otherwise leave
    lo, hi = nominal.min_deg.copy(), nominal.max_deg.copy()
    i_elbow, i_roll = ARM.index("l_elbow"), ARM.index("l_shoulder_roll")
    lo[i_elbow], hi[i_elbow] = 45.0, 70.0
    lo[i_roll], hi[i_roll] = 40.0, 95.0
    limits = ArmLimits(lo, hi, nominal.velocity_deg_s, nominal.acceleration_deg_s2, nominal.jerk_deg_s3)
    cfg = ReachConfig(feasibility_check=False, timeout_s=4.0)
    ctl = ReachController(arm, arm, clock, limits=limits, config=cfg)
    res = ctl.reach(FixedTarget(REACHABLE[0]))
    assert res.outcome is not ReachOutcome.REACHED  # the narrowed arm cannot get there
    sent = np.array([[c[n] for n in ARM] for c in arm.sent])
    assert sent.shape[0] > 50
    assert np.all(sent >= lo - 1e-9) and np.all(sent <= hi + 1e-9)
    # the limits were really in the way: a joint came to within the margin of one
    near = np.minimum(sent - lo, hi - sent).min(axis=0)
    assert near[i_elbow] < cfg.joint_margin_deg + 0.5 or near[i_roll] < cfg.joint_margin_deg + 0.5
    # and the stream is smooth: steps never exceed the speed limit (the fake bus would have raised)
    steps = np.abs(np.diff(sent, axis=0)).max(axis=0)
    assert np.all(steps <= nominal.velocity_deg_s / cfg.rate_hz * 1.05)


def test_controller_refuses_an_unreachable_target_without_moving(rig):
    clock, arm, ctl = rig
    before = arm.joints()
    res = ctl.reach(FixedTarget((-0.75, 0.30, 0.20)))
    assert res.outcome is ReachOutcome.UNREACHABLE
    assert "out of the arm's reach" in res.message
    after = arm.joints()
    assert max(abs(after[n] - before[n]) for n in ARM) < 1e-9


def test_bad_target_is_refused():
    with pytest.raises(ReachError, match="3 finite"):
        FixedTarget((0.1, float("nan"), 0.0))
    with pytest.raises(ReachError, match="3 finite"):
        FixedTarget((0.1, 0.2))


class TripwireGuard(CollisionGuard):
    """A real guard whose distances drop under every margin after a number of queries."""

    def __init__(self, *args, trip_after: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.trip_after = trip_after
        self.calls = 0

    def distances(self, humanoid_deg, placer_deg):
        self.calls += 1
        d = super().distances(humanoid_deg, placer_deg)
        return d - 1.0 if self.calls > self.trip_after else d


def test_controller_stops_when_the_guard_fires():
    clock = ManualClock()
    arm = FakeArm(clock, _start())
    model = CollisionModel.from_layout()
    guard = TripwireGuard(model, margin_m=0.03, pair_margins={("hand", "block"): None,
                                                             ("hand", "placer_gripper"): None,
                                                             ("forearm", "block"): None}, trip_after=40)
    park = dict(kin.KATANA_PARK_DEG)
    ctl = ReachController(arm, arm, clock, guards=guard, placer=lambda: park)
    res = ctl.reach(FixedTarget(REACHABLE[0]))
    assert res.outcome is ReachOutcome.GUARD_STOP
    assert res.guard is not None and res.guard.stop
    n_cmd = arm.commands
    clock.sleep(1.0)
    assert arm.commands == n_cmd  # nothing more is sent after the stop and the brake
    assert all(abs(arm.bank.joint_velocity_deg_s(n)) < 1e-6 for n in ARM)  # braked to rest
    # the guard's own stop counter saw it
    assert guard.stats.stops >= 1


def test_controller_needs_a_placer_reading_with_a_guard_and_a_streaming_bus():
    clock = ManualClock()
    arm = FakeArm(clock, _start())
    guard = CollisionGuard(CollisionModel.from_layout())
    with pytest.raises(ReachError, match="placer"):
        ReachController(arm, arm, clock, guards=guard)

    class NoStream:
        def move_to(self, targets):
            pass

    with pytest.raises(ReachError, match="move_direct"):
        ReachController(arm, NoStream(), clock)


def test_retrace_goes_back_the_way_it_came(rig):
    clock, arm, ctl = rig
    start = arm.joints()
    res = ctl.reach(FixedTarget(REACHABLE[1]))
    assert res.reached
    assert ctl.retrace()
    clock.sleep(0.5)
    end = arm.joints()
    assert max(abs(end[n] - start[n]) for n in ARM) < 0.05


@pytest.mark.parametrize("field,value", [("rate_hz", 0.0), ("tolerance_m", -1.0), ("velocity_scale", 1.5),
                                         ("steady_frames", 0), ("approach_speed_m_s", float("inf"))])
def test_bad_config_is_refused_naming_the_field(field, value):
    with pytest.raises(ReachError, match=field if field != "velocity_scale" else "velocity_scale"):
        ReachConfig(**{field: value}).validate()


@pytest.mark.parametrize("field,value", [("waypoint_stall_s", 0.0), ("backing_out_slack_m", -0.001),
                                         ("pregrasp_check_orientation_deg", float("nan"))])
def test_bad_named_threshold_is_refused_naming_the_field(field, value):
    with pytest.raises(ReachError, match=f"ReachConfig.{field}"):
        ReachConfig(**{field: value}).validate()


def test_bad_solver_and_vision_settings_are_refused_naming_the_field():
    with pytest.raises(ReachError, match="IKConfig.step_max_m"):
        ReachConfig(ik=IKConfig(step_max_m=0.0)).validate()
    with pytest.raises(ReachError, match="IKConfig.stall_iterations"):
        ReachConfig(ik=IKConfig(stall_iterations=0)).validate()
    with pytest.raises(ReachError, match="VisionConfig.hidden_gate_m"):
        VisionConfig(hidden_gate_m=-0.01).validate()
    with pytest.raises(ReachError, match="vision_period_s"):
        VisualTarget(None, None, FixedTarget((0.0, 0.0, 0.0)), config=VisionConfig(vision_period_s=0.0))


def test_solver_settings_act_on_the_solution():
    """The IK's named steps and stops are what it runs with: a solver that may not take a step
    cannot leave its start, one that gives up at once stops early."""
    base = _start()
    p = REACHABLE[0]
    ref = solve_ik(p, base, restarts=[dict(kin.HUMANOID_HOME_DEG)])
    assert ref.converged
    frozen = solve_ik(p, base, config=ReachConfig(ik=IKConfig(joint_step_max_rad=1e-9)))
    assert not frozen.converged and frozen.position_error_m > 10 * ref.position_error_m
    hasty = solve_ik(p, base, config=ReachConfig(ik=IKConfig(progress_m=1.0, stall_iterations=1)))
    assert hasty.iterations == 3 < ref.iterations and not hasty.converged  # best at 1, no progress at 2 and 3


def test_bad_preferred_posture_is_refused():
    with pytest.raises(ReachError, match="preferred_deg"):
        ReachConfig(preferred_deg={"neck_pitch": 0.0}).validate()


# ----------------------------------------------------------------------------------- the filter


def test_filter_rejects_an_outlier_and_follows_a_real_jump():
    f = TargetFilter(window=5, gate_m=0.03, reset_after=3)
    rng = np.random.default_rng(0)
    p = np.array([-0.35, -0.2, 0.05])
    t = 0.0
    for _ in range(10):
        f.update(p + rng.normal(0, 0.001, 3), t)
        t += 0.1
    assert f.steady
    assert not f.update(p + np.array([0.2, 0.0, 0.0]), t)  # one wild estimate is gated out
    assert np.linalg.norm(f.estimate(t) - p) < 0.003
    q = p + np.array([0.0, 0.08, 0.0])  # the object really moved
    for _ in range(4):
        t += 0.1
        f.update(q, t)
    assert np.linalg.norm(f.estimate(t) - q) < 0.01


def test_filter_smooths_noise_and_tracks_slow_motion():
    f = TargetFilter()
    rng = np.random.default_rng(1)
    v = np.array([0.0, 0.02, 0.0])  # 2 cm/s
    p0 = np.array([-0.35, -0.2, 0.05])
    errs = []
    for k in range(60):
        t = 0.1 * k
        f.update(p0 + v * t + rng.normal(0, 0.002, 3), t)
        if k > 20:
            errs.append(np.linalg.norm(f.estimate(t) - (p0 + v * t)))
    assert np.mean(errs) < 0.002  # better than one raw estimate (3.5 mm rms)


def test_filter_config_is_checked():
    with pytest.raises(ReachError):
        TargetFilter(window=0)
    with pytest.raises(ReachError):
        TargetFilter(alpha=0.0)


# ------------------------------------------------------------------------------------ the guard


def test_grasp_margins_are_no_larger_than_the_default_and_let_the_hand_under_the_block():
    base = _start(kin.HUMANOID_HOME_DEG)
    margins = grasp_pair_margins(CollisionModel.from_layout(), base, samples=6, seed=1)
    assert set(margins) == {("hand", "block"), ("hand", "placer_gripper"), ("hand_marker", "block"),
                            ("hand_marker", "placer_gripper"), ("forearm", "block"), ("forearm", "placer_gripper")}
    assert all(v <= 0.03 for v in margins.values())
    assert margins[("hand", "block")] < -0.03  # the model's hand and block overlap at a grasp


# --------------------------------------------------------------------------- the hand correction


class SeenHand:
    """A target source for an arm whose true geometry differs from the nominal one: it sees the
    block where it truly is and, every ``period_s``, the hand's marker where the TRUE arm carries
    it (as a localiser would place both), and feeds a :class:`HandCorrection`."""

    def __init__(self, block_m, true_arm: ArmModel, hand: HandCorrection | None, period_s: float = 0.1) -> None:
        self.block = np.asarray(block_m, dtype=float)
        self.true_arm = true_arm
        self.hand = hand
        self.period_s = period_s
        self._t_last: float | None = None

    def poll(self, now_s, joints_deg) -> TargetEstimate:
        fresh = self._t_last is None or now_s - self._t_last >= self.period_s - 1e-9
        if self.hand is not None:
            self.hand.record(now_s, joints_deg)
            if fresh:
                palm = self.true_arm.palm_pose(joints_deg)
                self.hand.update(palm[:3, :3] @ np.asarray(kin.NOMINAL_HAND_MARKER.centre_palm_m) + palm[:3, 3], now_s)
        if fresh:
            self._t_last = now_s
        offset = None if self.hand is None else self.hand.offset_m
        return TargetEstimate("ok", self.block.copy(), None, None, fresh, now_s, False, offset)


def test_hand_correction_measures_the_arm_models_error_at_the_marker():
    true_arm = ArmModel(RobotInstance.sample(0).true_humanoid_geometry())
    hand = HandCorrection()
    j = _start()
    palm = true_arm.palm_pose(j)
    seen = palm[:3, :3] @ np.asarray(kin.NOMINAL_HAND_MARKER.centre_palm_m) + palm[:3, 3]
    for k in range(5):
        hand.record(0.1 * k, j)
    assert hand.offset_m is None
    assert hand.update(seen, 0.35) and hand.update(seen, 0.4)
    expected = seen - hand.nominal_marker(j)
    assert np.linalg.norm(expected) > 0.004  # the instance's arm really is off
    assert np.allclose(hand.offset_m, expected, atol=1e-9)
    # a hand seen while it moves fast is not used (encoders and images are not simultaneous)
    moved = dict(j, l_shoulder_pitch=j["l_shoulder_pitch"] + 5.0)
    hand.record(0.5, j)
    hand.record(0.55, moved)
    hand.record(0.6, moved)
    assert not hand.update(seen, 0.55)
    assert hand.rejected_moving == 1
    # nor one far from the model (something else)
    hand.record(1.0, j)
    hand.record(1.1, j)
    assert not hand.update(seen + 0.2, 1.1)
    assert hand.rejected_large == 1


def test_corrected_reach_ends_closer_on_a_perturbed_arm_than_the_uncorrected_one():
    true_arm = ArmModel(RobotInstance.sample(0).true_humanoid_geometry())
    block = np.array(REACHABLE[1])
    finals = {}
    for corrected in (False, True):
        clock = ManualClock()
        arm = FakeArm(clock, _start())
        ctl = ReachController(arm, arm, clock)
        hand = HandCorrection(ctl.kin) if corrected else None
        res = ctl.reach(SeenHand(block, true_arm, hand))
        assert res.outcome is ReachOutcome.REACHED, res.message
        clock.sleep(0.3)
        g_true = grasp_point_root(true_arm.palm_pose(arm.joints()), ctl.grasp)
        finals[corrected] = float(np.linalg.norm(g_true - block))
        assert (res.hand_offset_m is not None) == corrected
    assert finals[False] > 0.008  # the nominal model's error at the hand
    assert finals[True] < 0.003
    assert finals[True] < 0.3 * finals[False]


def test_visual_target_needs_both_marker_detector_and_hand_correction():
    with pytest.raises(ReachError, match="marker detector and a hand correction"):
        VisualTarget(None, None, FixedTarget((0.0, 0.0, 0.0)), hand=HandCorrection())


class _Pair:
    def __init__(self, t_s: float) -> None:
        img = np.zeros((4, 4, 3), dtype=np.uint8)
        self.left = type("F", (), {"image": img, "timestamp": t_s})()
        self.right = type("F", (), {"image": img, "timestamp": t_s})()


class _Stereo:
    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock

    def grab_pair(self, timeout_s, not_before_s=None, latest=True):
        return _Pair(self.clock.now())

    def release(self, pair) -> None:
        pass


class _Scripted:
    """A detector that returns the detection its script holds for now (one for both eyes)."""

    def __init__(self, det) -> None:
        self.det = det

    def detect(self, image):
        return self.det


class _ByCentre:
    """A localiser that tells the block and the marker apart by the left-eye centre column."""

    def __init__(self, block_m, marker_m) -> None:
        self.block_m, self.marker_m = np.asarray(block_m), np.asarray(marker_m)

    def predict(self, features):
        return np.array([self.block_m if f[0] < 100 else self.marker_m for f in np.atleast_2d(features)])


def test_visual_target_feeds_the_hand_correction_and_holds_the_block_when_the_hand_hides_it():
    from calibrationless.vision import Detection, DetectionStatus

    clock = ManualClock()
    joints = _start()
    hand = HandCorrection()
    m_nom = hand.nominal_marker(joints)
    block_m, marker_m = np.array([-0.36, -0.12, 0.12]), m_nom + np.array([0.01, -0.005, 0.004])
    block = _Scripted(Detection(DetectionStatus.FOUND, 50.0, 50.0, 40.0, 40.0, 20.0, 20.0, 400.0))
    apart = Detection(DetectionStatus.FOUND, 150.0, 150.0, 140.0, 140.0, 20.0, 20.0, 400.0)
    marker = _Scripted(apart)
    src = VisualTarget(_Stereo(clock), block, _ByCentre(block_m, marker_m), marker_detector=marker, hand=hand,
                       vision_period_s=0.1)
    est = None
    for _ in range(10):
        est = src.poll(clock.now(), joints)
        clock.advance(0.1)
    assert est.ok and np.allclose(est.position_m, block_m)
    assert np.allclose(est.hand_offset_m, marker_m - m_nom, atol=1e-9)
    assert src.stats.marker_used >= 2 and src.stats.hidden_by_hand == 0
    # the marker's box now meets the block's: the block's centre would be pulled, the estimate is held
    marker.det = Detection(DetectionStatus.FOUND, 65.0, 65.0, 55.0, 55.0, 20.0, 20.0, 400.0)
    src.localiser = _ByCentre(block_m + np.array([0.0, 0.0, 0.008]), marker_m)  # what a cut blob would give
    used = src.stats.used
    for _ in range(10):
        est = src.poll(clock.now(), joints)
        clock.advance(0.1)
    assert src.stats.hidden_by_hand >= 9 and src.stats.used == used
    assert est.ok and np.allclose(est.position_m, block_m)
    # a hidden block that lands well away from the held estimate has moved: it is followed
    src.localiser = _ByCentre(block_m + np.array([0.03, 0.0, 0.0]), marker_m)
    for _ in range(10):
        est = src.poll(clock.now(), joints)
        clock.advance(0.1)
    assert src.stats.used > used
    assert est.ok and np.linalg.norm(est.position_m - (block_m + np.array([0.03, 0.0, 0.0]))) < 0.005


# ------------------------------------------------------------------- looking again while uncertain

_NECK_YAW = 12 + kin.FEATURE_JOINT_NAMES.index("neck_yaw")  # its feature column, after the 12 image values


class _PoseSigma:
    """A calibrated localiser stand-in: the block where it is, with a calibrated sigma that depends on
    the head pose in the features (``sigma_of(neck_yaw_deg)``, m per axis); radius 2.8 |sigma|."""

    is_calibrated = True

    def __init__(self, block_m, sigma_of) -> None:
        self.block_m, self.sigma_of = np.asarray(block_m, dtype=float), sigma_of

    def predict(self, features):
        return np.tile(self.block_m, (len(np.atleast_2d(features)), 1))

    def predict_full(self, features):
        from calibrationless.runtime import Estimate

        x = np.atleast_2d(features)
        sigma = np.array([[self.sigma_of(float(f[_NECK_YAW]))] * 3 for f in x])
        return Estimate(self.predict(x), None, np.zeros(len(x), dtype=bool), sigma,
                        2.8 * np.linalg.norm(sigma, axis=1))


def _looking_reach(sigma_of, config: ReachConfig | None = None):
    from calibrationless.vision import Detection, DetectionStatus

    clock = ManualClock()
    arm = FakeArm(clock, _start())  # the head's joints are on the same fake bus
    ctl = ReachController(arm, arm, clock, config=config)
    block = np.array(REACHABLE[1])
    det = _Scripted(Detection(DetectionStatus.FOUND, 320.0, 240.0, 310.0, 230.0, 20.0, 20.0, 400.0))
    src = VisualTarget(_Stereo(clock), det, _PoseSigma(block, sigma_of), head=arm, vision_period_s=0.1)
    res = ctl.reach(src)
    head_cmds = [c for c in arm.sent if "neck_yaw" in c]
    return res, head_cmds, block


def test_reach_looks_again_from_another_head_pose_and_commits_on_the_good_look():
    # the glance's straight neck sees the block badly (sigma 10 mm a side), a turned neck well (2 mm)
    res, head_cmds, block = _looking_reach(lambda yaw: 0.010 if abs(yaw) < 1.0 else 0.002)
    assert res.outcome is ReachOutcome.REACHED, res.message
    assert len(res.looks) == 2 and head_cmds
    assert res.looks[0]["radius_mm"] > 10.0 > res.looks[1]["radius_mm"]
    assert abs(res.looks[1]["head_deg"]["neck_yaw"]) > 1.0  # the second look from a turned neck
    fused = res.fused
    assert fused is not None and fused["looks"] == 2 and fused["radius_mm"] <= 10.0 and fused["committed"]
    # inverse-variance weights: 25 : 1 for the good look
    assert_s = 1.0 / np.sqrt(1 / 0.010 ** 2 + 1 / 0.002 ** 2)
    assert np.allclose(fused["sigma_mm"], 1000.0 * assert_s, rtol=1e-9)
    assert np.linalg.norm(res.target_m - block) < 1e-9


def test_reach_gives_up_with_the_reason_when_every_look_stays_uncertain():
    res, head_cmds, _ = _looking_reach(lambda yaw: 0.010, ReachConfig(max_looks=3, when_still_uncertain="give-up"))
    assert res.outcome is ReachOutcome.UNCERTAIN
    assert "after 3 looks" in res.message and "more than the grasp tolerates (10.0 mm)" in res.message
    assert len(res.looks) == 3 and not res.fused["committed"] and res.reach_started_s is None
    assert res.fused["looks"] == 3 and res.fused["radius_mm"] > 10.0
    yaws = {round(lk["head_deg"]["neck_yaw"], 1) for lk in res.looks}
    assert len(yaws) == 3 and head_cmds  # three different head poses


def test_reach_still_uncertain_after_every_look_reaches_for_the_fusion_and_says_so():
    res, head_cmds, _ = _looking_reach(lambda yaw: 0.010, ReachConfig(max_looks=3))
    assert res.outcome is ReachOutcome.REACHED, res.message
    assert len(res.looks) == 3 and head_cmds and res.fused["committed"] and res.fused["looks"] == 3
    assert "after 3 looks" in res.fused["over_tolerance"] and res.fused["radius_mm"] > 10.0
    with pytest.raises(ReachError, match="when_still_uncertain"):
        ReachConfig(when_still_uncertain="pray").validate()


def test_reach_does_not_look_again_when_the_target_is_certain_or_looking_is_off():
    res, head_cmds, _ = _looking_reach(lambda yaw: 0.002)
    assert res.outcome is ReachOutcome.REACHED, res.message
    assert len(res.looks) == 1 and not head_cmds and res.fused["looks"] == 1
    res, head_cmds, _ = _looking_reach(lambda yaw: 0.010, ReachConfig(look_again="off"))
    assert res.outcome is ReachOutcome.REACHED, res.message
    assert res.looks == [] and not head_cmds and res.fused is None


def test_looks_fuse_by_inverse_variance_and_bad_look_settings_are_refused():
    from controller.reach.looks import Look, fuse_looks

    a = Look(np.array([0.0, 0.0, 0.0]), np.array([0.01, 0.002, 0.004]), 2.8 * np.linalg.norm([0.01, 0.002, 0.004]),
             0.0)
    b = Look(np.array([0.01, 0.01, 0.01]), np.array([0.01, 0.004, 0.004]), 2.8 * np.linalg.norm([0.01, 0.004, 0.004]),
             1.0)
    f = fuse_looks([a, b])
    np.testing.assert_allclose(f.position_m, [0.005, 0.002, 0.005], rtol=1e-12)
    np.testing.assert_allclose(f.sigma_m, [0.01 / np.sqrt(2), 1 / np.sqrt(1 / 4e-6 + 1 / 1.6e-5), 0.004 / np.sqrt(2)],
                               rtol=1e-12)
    assert f.radius_m == pytest.approx(2.8 * np.linalg.norm(f.sigma_m), rel=1e-12)
    with pytest.raises(ReachError, match="look_again"):
        ReachConfig(look_again="maybe").validate()
    with pytest.raises(ReachError, match="max_looks"):
        ReachConfig(max_looks=0).validate()
    with pytest.raises(ReachError, match="grasp_tolerance_m"):
        ReachConfig(grasp_tolerance_m=0.0).validate()
    with pytest.raises(ReachError, match="relook_neck_shares"):
        VisionConfig(relook_neck_shares=(1.5,)).validate()


def test_visual_target_takes_the_runtimes_fast_sigma_path_with_the_same_numbers():
    import sys
    from pathlib import Path

    learning = str(Path(__file__).resolve().parents[1] / "learning")  # the runtime's model fixtures
    if learning not in sys.path:
        sys.path.insert(0, learning)
    from runtime_fixtures import inside_features, paper_like_model

    from calibrationless.model import SigmaCalibration
    from calibrationless.runtime import Localiser

    model = paper_like_model(seed=2, members=4)
    model.calibration = SigmaCalibration(scale=np.array([2.0, 3.0, 2.5]), floor_m=np.array([0.002, 0.001, 0.003]),
                                         radius_factor=1.9)
    loc = Localiser.from_model(model)
    src = VisualTarget(None, None, loc)
    assert src._sigma_one is not None
    for f in inside_features(4):
        p, extra, sigma, radius = src.locate_with_sigma(f)
        full = loc.predict_full(f[None, :])
        np.testing.assert_allclose(p, full.position_m[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sigma, full.sigma_m[0], rtol=1e-9)
        assert radius == pytest.approx(float(full.radius_m[0]), rel=1e-9) and extra == bool(full.extrapolated[0])
