"""Trajectory planning, synchronisation, braking, bad input and stepping on a ManualClock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.trajectory import (
    MotionLimits,
    MoveRequest,
    PlannedMove,
    TrajectoryError,
    TrajectoryRunner,
    plan,
    plan_move,
    plan_stop,
    plan_stops,
    plan_synchronised,
)
from drivers.base import ManualClock

NAMES = ("j0", "j1", "j2", "j3", "j4")


def limits5() -> MotionLimits:
    return MotionLimits(
        NAMES,
        min_deg=np.array([-170.0, -10.0, -120.0, -110.0, -160.0]),
        max_deg=np.array([165.0, 120.0, 115.0, 100.0, 160.0]),
        max_velocity_deg_s=np.array([60.0, 40.0, 80.0, 90.0, 120.0]),
        max_acceleration_deg_s2=np.array([150.0, 100.0, 300.0, 200.0, 400.0]),
        max_jerk_deg_s3=np.array([1500.0, 800.0, 3000.0, 2500.0, 5000.0]),
    )


def fd_jerk(samples, dt: float) -> np.ndarray:
    return np.diff(samples.acceleration_deg_s2, axis=0) / dt


def assert_within_limits(move: PlannedMove, lim: MotionLimits, dt: float = 1e-3) -> None:
    s = move.sample(dt)
    tol = 1e-6
    assert np.all(np.abs(s.velocity_deg_s) <= lim.max_velocity_deg_s * (1 + tol) + tol)
    assert np.all(np.abs(s.acceleration_deg_s2) <= lim.max_acceleration_deg_s2 * (1 + tol) + tol)
    # Finite differences of a piecewise-linear acceleration never exceed the jerk bound, except at
    # the uneven last step which the uniform grid does not contain.
    grid = move.sample(dt, include_end=False)
    if len(grid.t_s) > 2:
        assert np.all(np.abs(fd_jerk(grid, dt)) <= lim.max_jerk_deg_s3 * (1 + 1e-4) + 1e-3)
    assert np.all(s.position_deg >= lim.min_deg - 1e-6)
    assert np.all(s.position_deg <= lim.max_deg + 1e-6)


def test_move_reaches_target_at_rest_within_limits():
    lim = limits5()
    rng = np.random.default_rng(3)
    for _ in range(20):
        start = rng.uniform(lim.min_deg, lim.max_deg)
        target = rng.uniform(lim.min_deg, lim.max_deg)
        move = plan(lim, start, target)
        p, v, a = move.at_time(move.duration_s)
        np.testing.assert_allclose(p, target, atol=1e-8)
        np.testing.assert_allclose(v, 0.0, atol=1e-8)
        np.testing.assert_allclose(a, 0.0, atol=1e-8)
        np.testing.assert_allclose(move.at_time(0.0)[0], start, atol=1e-10)
        assert_within_limits(move, lim)
        # At least one joint works at a limit: the move is not needlessly slow.
        s = move.sample(1e-3)
        ratio = np.max(np.abs(s.velocity_deg_s) / lim.max_velocity_deg_s)
        ratio_acc = np.max(np.abs(s.acceleration_deg_s2) / lim.max_acceleration_deg_s2)
        assert max(ratio, ratio_acc) > 0.99


def test_slow_joint_sets_duration_and_others_are_synchronised_in_time():
    lim = limits5()
    start = np.zeros(5)
    target = np.array([100.0, 5.0, 5.0, 5.0, 5.0])
    move = plan(lim, start, target)
    # A 100 deg move at 60 deg/s takes at least 100/60 s; the small moves are stretched to match.
    assert move.duration_s >= 100.0 / 60.0
    for t in (0.25 * move.duration_s, 0.5 * move.duration_s):
        assert np.all(np.abs(move.at_time(t)[0][1:] - 5.0) > 1e-3)


def test_mapping_input_and_zero_length_move():
    lim = limits5()
    pose = {n: 1.5 * i for i, n in enumerate(NAMES)}
    move = plan(lim, pose, pose)
    assert move.duration_s == 0.0
    np.testing.assert_allclose(move.at_time(1.0)[0], list(pose.values()))
    assert move.sample(0.01).t_s.tolist() == [0.0]


def test_sample_grid_and_clamping():
    lim = limits5()
    move = plan(lim, np.zeros(5), np.full(5, 30.0))
    s = move.sample(0.1)
    assert s.t_s[0] == 0.0 and s.t_s[-1] == pytest.approx(move.duration_s)
    assert np.all(np.diff(s.t_s) > 0) and np.all(np.diff(s.t_s) <= 0.1 + 1e-12)
    np.testing.assert_allclose(move.at_time(move.duration_s + 5.0)[0], 30.0, atol=1e-9)
    np.testing.assert_allclose(move.at_time(-1.0)[0], 0.0, atol=1e-12)


def test_synchronised_moves_finish_together_and_stay_within_limits():
    humanoid = MotionLimits.from_tables(
        ["a", "b", "c"], {"a": (-90, 90), "b": (-90, 90), "c": (0, 160)}, 30.0, 100.0, 1000.0
    )
    placer = limits5()
    req_h = MoveRequest(humanoid, np.array([0.0, 0.0, 10.0]), np.array([5.0, -3.0, 20.0]), label="humanoid")
    req_p = MoveRequest(placer, np.zeros(5), np.array([120.0, 50.0, -60.0, 30.0, 90.0]), label="placer")
    alone = [plan_move(req_h), plan_move(req_p)]
    assert alone[0].duration_s < 0.5 * alone[1].duration_s
    both = plan_synchronised([req_h, req_p])
    assert both[0].duration_s == pytest.approx(both[1].duration_s, abs=1e-6)
    assert both[0].duration_s == pytest.approx(max(m.duration_s for m in alone), abs=1e-6)
    for m, lim in zip(both, (humanoid, placer), strict=True):
        np.testing.assert_allclose(m.at_time(m.duration_s)[0], m.target_deg, atol=1e-8)
        assert_within_limits(m, lim)
    # The short move really is slowed down: still moving at half time.
    assert np.any(np.abs(both[0].at_time(0.5 * both[0].duration_s)[1]) > 1e-3)
    # Already planned moves can be synchronised too.
    again = plan_synchronised(alone)
    assert again[0].duration_s == pytest.approx(again[1].duration_s, abs=1e-6)


def test_synchronised_with_a_robot_that_holds():
    lim = limits5()
    hold, move = plan_synchronised(
        [MoveRequest(lim, np.ones(5), np.ones(5)), MoveRequest(lim, np.zeros(5), np.full(5, 30.0))]
    )
    assert hold.duration_s == pytest.approx(move.duration_s) and move.duration_s > 0
    for t in np.linspace(0.0, hold.duration_s, 7):
        p, v, _ = hold.at_time(t)
        np.testing.assert_allclose(p, 1.0, atol=1e-12)
        np.testing.assert_allclose(v, 0.0, atol=1e-12)


def test_synchronised_with_moving_start():
    lim = limits5()
    req_a = MoveRequest(lim, np.zeros(5), np.full(5, 10.0), start_velocity_deg_s=np.array([-30.0, 0, 20, 0, 0]))
    req_b = MoveRequest(lim, np.zeros(5), np.array([150.0, 0, 0, 0, 0]))
    a, b = plan_synchronised([req_a, req_b])
    assert a.duration_s == pytest.approx(b.duration_s, abs=1e-6)
    np.testing.assert_allclose(a.at_time(0.0)[1], [-30.0, 0, 20, 0, 0], atol=1e-9)


def test_stop_brakes_within_limits_and_ends_at_rest():
    lim = limits5()
    rng = np.random.default_rng(5)
    for _ in range(10):
        # A state the robot can really be in: somewhere along a move planned within the limits.
        move = plan(lim, rng.uniform(lim.min_deg, lim.max_deg), rng.uniform(lim.min_deg, lim.max_deg))
        pos, vel, acc = move.at_time(rng.uniform(0.05, 0.95) * move.duration_s)
        stop = plan_stop(pos, vel, acc, lim)
        assert stop.kind == "stop"
        np.testing.assert_allclose(stop.at_time(0.0)[1], vel, atol=1e-9)
        p_end, v_end, a_end = stop.at_time(stop.duration_s)
        np.testing.assert_allclose(v_end, 0.0, atol=1e-8)
        np.testing.assert_allclose(a_end, 0.0, atol=1e-8)
        np.testing.assert_allclose(stop.end_deg, p_end)
        s = stop.sample(1e-3)
        assert np.all(np.abs(s.velocity_deg_s) <= lim.max_velocity_deg_s + 1e-6)
        assert np.all(np.abs(s.acceleration_deg_s2) <= lim.max_acceleration_deg_s2 + 1e-6)
        grid = stop.sample(1e-3, include_end=False)
        if len(grid.t_s) > 2:
            assert np.all(np.abs(fd_jerk(grid, 1e-3)) <= lim.max_jerk_deg_s3 * (1 + 1e-4) + 1e-3)
        # A braking joint never reverses: the velocity keeps its sign until rest.
        for j in range(5):
            if abs(vel[j]) > 1.0:
                assert np.all(s.velocity_deg_s[:, j] * np.sign(vel[j]) >= -1e-6)


def test_stop_brakes_faster_than_the_move_would_continue():
    lim = limits5()
    move = plan(lim, np.zeros(5), np.array([160.0, 100.0, 100.0, 90.0, 150.0]))
    t = 0.3 * move.duration_s
    (stop,) = plan_stops([move.setpoint(t)], [lim])
    assert stop.duration_s < move.duration_s - t
    # Braking ends short of the target for a joint that was still accelerating toward it.
    assert stop.end_deg[0] < 160.0


def test_stop_at_rest_is_empty():
    lim = limits5()
    stop = plan_stop(np.ones(5), np.zeros(5), np.zeros(5), lim)
    assert stop.duration_s == 0.0
    np.testing.assert_allclose(stop.end_deg, 1.0)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"max_velocity_deg_s": [60, -1, 80, 90, 120]}, "max_velocity_deg_s[j1]"),
        ({"max_acceleration_deg_s2": [150, 100, 0, 200, 400]}, "max_acceleration_deg_s2[j2]"),
        ({"max_jerk_deg_s3": [1, 1, 1, math.nan, 1]}, "max_jerk_deg_s3[j3]"),
        ({"max_velocity_deg_s": [60, 40, 80]}, "max_velocity_deg_s: 3 values for 5 joints"),
        ({"min_deg": [0, 0, 0, 0, 200]}, "position range of j4"),
    ],
)
def test_bad_limits_are_refused_with_the_field_named(kwargs, fragment):
    base = limits5()
    fields = {
        "min_deg": base.min_deg,
        "max_deg": base.max_deg,
        "max_velocity_deg_s": base.max_velocity_deg_s,
        "max_acceleration_deg_s2": base.max_acceleration_deg_s2,
        "max_jerk_deg_s3": base.max_jerk_deg_s3,
    }
    fields.update(kwargs)
    with pytest.raises(TrajectoryError) as err:
        MotionLimits(NAMES, **fields)
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_bad_moves_are_refused_with_the_joint_named():
    lim = limits5()
    with pytest.raises(TrajectoryError, match=r"target_deg\[j1\] = 130.0000 deg is outside"):
        plan(lim, np.zeros(5), [0, 130, 0, 0, 0])
    with pytest.raises(TrajectoryError, match=r"start_deg\[j2\] is nan"):
        plan(lim, [0, 0, math.nan, 0, 0], np.zeros(5))
    with pytest.raises(TrajectoryError, match=r"target_deg: 4 values for 5 joints"):
        plan(lim, np.zeros(5), np.zeros(4))
    with pytest.raises(TrajectoryError, match=r"start_deg: no value for joint j4"):
        plan(lim, {n: 0.0 for n in NAMES[:4]}, np.zeros(5))
    with pytest.raises(TrajectoryError, match=r"start_velocity_deg_s\[j0\] is inf"):
        plan(lim, np.zeros(5), np.ones(5), start_velocity_deg_s=[math.inf, 0, 0, 0, 0])
    with pytest.raises(TrajectoryError, match="minimum_duration_s"):
        plan(lim, np.zeros(5), np.ones(5), minimum_duration_s=-1.0)
    with pytest.raises(TrajectoryError, match=r"joint j1 would overshoot its range"):
        # Rushing toward the upper limit: braking in time is impossible, so the plan is refused.
        plan(lim, [0, 115, 0, 0, 0], [0, 119, 0, 0, 0], start_velocity_deg_s=[0, 40, 0, 0, 0])
    with pytest.raises(TrajectoryError, match="sample: dt_s"):
        plan(lim, np.zeros(5), np.ones(5)).sample(0.0)


def test_ruckig_errors_become_trajectory_errors_with_joint_names():
    # Bypass the limits' own validation to make ruckig itself reject the input.
    lim = limits5()
    object.__setattr__(lim, "max_jerk_deg_s3", np.array([1.0, 1.0, 1.0, 1.0, -5.0]))
    with pytest.raises(TrajectoryError) as err:
        plan(lim, np.zeros(5), np.ones(5))
    msg = str(err.value)
    assert "ruckig" in msg and "joint j4" in msg and "DoF" not in msg and "\n" not in msg


def test_limits_helpers():
    lim = limits5()
    sub = lim.subset(["j3", "j0"])
    assert sub.names == ("j3", "j0")
    np.testing.assert_allclose(sub.max_velocity_deg_s, [90.0, 60.0])
    slow = lim.scaled(0.5)
    np.testing.assert_allclose(slow.max_jerk_deg_s3, lim.max_jerk_deg_s3 / 8)
    fast = plan(lim, np.zeros(5), np.full(5, 40.0))
    slower = plan(slow, np.zeros(5), np.full(5, 40.0))
    assert slower.duration_s == pytest.approx(2 * fast.duration_s, rel=1e-6)
    with pytest.raises(TrajectoryError, match="joint zz is not one of"):
        lim.subset(["zz"])
    with pytest.raises(TrajectoryError, match="velocity_deg_s: no entry for joint b"):
        MotionLimits.from_tables(["a", "b"], {"a": (0, 1), "b": (0, 1)}, {"a": 1.0}, 1.0, 1.0)
    with pytest.raises(TrajectoryError, match="duplicate"):
        MotionLimits.from_tables(["a", "a"], {"a": (0, 1)}, 1.0, 1.0, 1.0)


def test_limits_from_a_device_profile():
    from drivers.profile import load_profile

    profile = load_profile("sim")
    names = ["katana_m1", "katana_m2", "neck_pitch"]
    lim = MotionLimits.from_profile(profile.limits, names)
    assert lim.names == tuple(names)
    assert lim.max_jerk_deg_s3[2] == profile.limits["neck_pitch"].max_jerk_deg_s3
    assert lim.min_deg[1] == profile.limits["katana_m2"].min_deg
    with pytest.raises(TrajectoryError, match=r"no \[limits.not_a_joint\] table"):
        MotionLimits.from_profile(profile.limits, ["not_a_joint"])


def test_runner_steps_on_manual_clock_and_ends_at_target():
    lim = limits5()
    clock = ManualClock(10.0)
    m1 = plan(lim, np.zeros(5), np.full(5, 20.0))
    m2, m1 = plan_synchronised([MoveRequest(lim, np.zeros(5), np.full(5, 50.0)), m1])
    got1, got2, times = [], [], []
    runner = TrajectoryRunner(clock, rate_hz=100.0)

    def sink1(sp):
        got1.append(sp)
        times.append(clock.now())

    result = runner.run([m1, m2], [sink1, got2.append])
    assert result.completed and result.stopped_by is None
    n_expected = math.ceil(m1.duration_s * 100.0 - 1e-9) + 1
    assert result.ticks == len(got1) == len(got2) == n_expected
    np.testing.assert_allclose(got1[-1].position_deg, 20.0, atol=1e-8)
    np.testing.assert_allclose(got2[-1].position_deg, 50.0, atol=1e-8)
    # Setpoints follow the plan at the tick times, and ticks are 1/rate apart on the clock.
    for sp in got1[:-1]:
        np.testing.assert_allclose(sp.position_deg, m1.at_time(sp.t_s)[0])
    np.testing.assert_allclose(np.diff(times), 0.01, atol=1e-9)
    assert times[0] == pytest.approx(10.0)
    assert got1[0].as_dict() == {n: 0.0 for n in NAMES}


def test_runner_monitor_stops_and_brake_follows():
    lim = limits5()
    clock = ManualClock()
    move = plan(lim, np.zeros(5), np.full(5, 90.0))
    sent = []
    runner = TrajectoryRunner(clock, rate_hz=50.0)
    seen = []

    def monitor(t, setpoints):
        seen.append(setpoints[0])
        return "too close" if t >= 0.5 else None

    result = runner.run([move], [sent.append], monitor=monitor)
    assert seen == sent
    assert not result.completed
    assert result.stopped_by == "too close"
    assert result.t_s == pytest.approx(0.5)
    assert len(sent) == result.ticks == 26
    (stop,) = plan_stops(result.last_setpoints, [lim])
    np.testing.assert_allclose(stop.at_time(0)[1], move.at_time(0.5)[1], atol=1e-9)
    brake = runner.run([stop], [sent.append])
    assert brake.completed
    np.testing.assert_allclose(sent[-1].velocity_deg_s, 0.0, atol=1e-8)
    assert np.all(sent[-1].position_deg < 90.0)


def test_runner_bad_arguments():
    with pytest.raises(TrajectoryError, match="rate_hz"):
        TrajectoryRunner(ManualClock(), 0.0)
    runner = TrajectoryRunner(ManualClock(), 100.0)
    move = plan(limits5(), np.zeros(5), np.ones(5))
    with pytest.raises(TrajectoryError, match="2 moves for 1 sinks"):
        runner.run([move, move], [lambda sp: None])


def test_a_brake_that_ruckig_cannot_time_synchronise_still_brakes():
    """A 16-joint state met during collection, for which ruckig's velocity interface fails to
    synchronise the joints: the stop falls back to unsynchronised braking, within the limits."""
    from drivers import description as kin
    from drivers.profile import load_profile

    names = [
        "neck_pitch", "neck_roll", "neck_yaw", "eyes_tilt", "eyes_version", "eyes_vergence",
        "torso_yaw", "torso_roll", "torso_pitch", *kin.ARM_JOINT_NAMES,
    ]
    lim = MotionLimits.from_profile(load_profile("sim").limits, names).scaled(0.9)
    pos = [-25.73944449935272, 0, 1.365328643476007, -22.63256120044386, -0.6174503326502121, 10.62508576303663,
           -17.00746317629374, -7.584900363354905, 3.256607264980346, -60.0001815046891, 90.00002037922459, 0,
           60.0001815046891, 0, 0, 0]
    vel = [5.322138669562333, 0, -8.322351658672234, 10.44268907662091, -0.9335976937740273, -2.915344174667883,
           -2.08058791466806, 1.998472087157815, -2.080587914668066, 0.002999252550288536, -0.0003324624993277297,
           0, -0.002999252550288536, 0, 0, 0]
    acc = [-40.71130853514068, 0, 269.8220382216114, -1.289966749327643, 0, 0, 67.45550955540287,
           -48.50360649713922, 67.45550955540298, 0, 0, 0, 0, 0, 0, 0]
    move = plan_stop(pos, vel, acc, lim)
    end_pos, end_vel, _ = move.at_time(move.duration_s)
    assert np.allclose(end_vel, 0.0, atol=1e-6)
    assert np.all(np.abs(np.asarray(end_pos) - np.asarray(pos)) < 5.0)
