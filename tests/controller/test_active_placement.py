"""Placement ``active``: the choice prefers unsure, demanded, usable candidates; its options validate;
a tiny collection with it runs through collect-rp."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibrationless.active import ActiveError, ActiveSettings, ReachDemand, choose_batch
from calibrationless.features import JOINT_NAMES
from controller.collect import CollectConfig, CollectError
from controller.collect.active import ActivePlacement
from controller.placement import GazeSolver, PoseSampler, PoseSpec, ReferencePointPlanner, Workspace, nominal_features
from controller.safety import DEFAULT_SAFE_POSES, CollisionGuard
from drivers import description as kin
from drivers.description import CollisionModel
from tools import collect_rp
from tools.sampling import sim_scaling

ARM = {n: DEFAULT_SAFE_POSES.humanoid_deg[n] for n in kin.ARM_JOINT_NAMES}
BUS = tuple(n for n in kin.HUMANOID_JOINT_NAMES if n not in ARM)
SMALL = ActiveSettings(seed_rps=2, batch_rps=2, members=2, first_steps=20, steps=5, candidates=24, views=2)


def test_the_batch_goes_where_uncertainty_meets_demand_and_does_not_cluster():
    pts = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.3, 0.0, 0.0], [0.6, 0.0, 0.0]])
    demand = np.array([1.0, 1.0, 1.0, 0.05])
    u = np.array([0.02, 0.019, 0.015, 0.05])  # the most unsure point is where no reach is asked
    assert choose_batch(pts, u, demand, 1, diversity_m=0.05) == [0]
    # the second pick is not the first one's neighbour (its variance was taken by the first)
    assert choose_batch(pts, u, demand, 2, diversity_m=0.05) == [0, 2]
    # a reference point already taken has removed the variance around it
    assert choose_batch(pts, u, demand, 1, diversity_m=0.05, taken_m=pts[[0]]) == [2]
    # candidates not allowed (used) or without an uncertainty are never picked
    assert choose_batch(pts, np.array([np.nan, 0.019, 0.015, 0.05]), demand, 1, 0.05,
                        allowed=np.array([True, False, True, True])) == [2]


def test_reach_demand_peaks_low_over_the_middle_of_the_box():
    d = ReachDemand.over_box((-0.5, -0.3, -0.03), (-0.24, 0.16, 0.22), floor=0.2)
    w = d.weight(np.array([d.centre_m, (-0.5, -0.3, 0.22)]))
    assert w[0] == pytest.approx(1.0) and 0.2 <= w[1] < 0.3
    assert d.centre_m[2] < -0.03 + 0.5 * 0.25


class FakeModel:
    """Stands in for the chooser's ensemble: uncertain where y is large (the right side)."""

    def __init__(self, points: np.ndarray) -> None:
        self.points = points
        self.rounds = 0
        self.cpu_s = 0.0
        self.updates: list[int] = []

    def update(self, features, targets_m) -> None:
        self.rounds += 1
        self.updates.append(len(targets_m))

    def uncertainty(self, view_features) -> np.ndarray:
        return 0.005 + 0.05 * np.clip(self.points[:, 1] + 0.3, 0.0, None)


class RefusingGuard:
    """A guard that refuses every placer pose with the first motor above ``m1_max_deg``."""

    def __init__(self, inner: CollisionGuard, m1_max_deg: float) -> None:
        self.inner = inner
        self.m1_max_deg = m1_max_deg
        self.refused = 0

    def check_plan(self, humanoid_deg, placer_deg, clearance_m=None):
        res = self.inner.check_plan(humanoid_deg, placer_deg, clearance_m=clearance_m)
        if placer_deg[kin.KATANA_MOTOR_NAMES[0]] > self.m1_max_deg:
            self.refused += 1
            return type("Refused", (), {"ok": False})()
        return res


@pytest.fixture(scope="module")
def rig():
    base = kin.NOMINAL_LAYOUT.root_T_katana_base()
    inner = CollisionGuard(CollisionModel.from_layout(), fixed_humanoid_deg=ARM,
                           pair_margins={("block", "table"): 0.01, ("placer_gripper", "table"): 0.01})
    neutral = {**DEFAULT_SAFE_POSES.humanoid_deg}
    plain = ReferencePointPlanner(base, inner, Workspace.from_layout(), GazeSolver(), neutral)
    # refuse the half of the placer's first-motor range the plain pool uses most
    m1 = np.median([rp.motors_deg[kin.KATANA_MOTOR_NAMES[0]] for rp in plain.plan(24, "coverage", seed=3)[0]])
    guard = RefusingGuard(inner, float(m1))
    planner = ReferencePointPlanner(base, guard, Workspace.from_layout(), GazeSolver(),
                                    {**DEFAULT_SAFE_POSES.humanoid_deg})
    poses = PoseSampler(PoseSpec(), BUS, {n: kin.HUMANOID_JOINT_LIMITS_DEG[n] for n in BUS}, GazeSolver(), ARM, seed=3)
    return planner, poses, guard


def test_candidates_are_usable_and_the_choice_prefers_the_unsure_ones(rig):
    planner, poses, guard = rig
    act = ActivePlacement(SMALL, planner, poses, sim_scaling(), seed=3,
                          demand=ReachDemand((-0.37, 0.0, 0.05), (1.0, 1.0, 1.0), floor=1.0))  # flat demand
    assert guard.refused > 0
    for rp in act.pool:  # reachable, visible, guard-free: the planner's own checks
        motors, reason = planner.check(rp.position_root_m)
        assert reason is None and motors[kin.KATANA_MOTOR_NAMES[0]] <= guard.m1_max_deg
    views = act.chooser.views
    assert views.shape == (len(act.pool), SMALL.views, 12 + len(JOINT_NAMES)) and np.isfinite(views).all()
    fake = FakeModel(act.chooser.points)
    act.chooser.model = fake
    f, t = np.zeros((6, 21)), np.zeros((6, 3))
    first = act.next_reference_points(f, t, first_id=10, n=2)
    assert [rp.rp_id for rp in first] == [10, 11] and fake.updates == [6]
    ys = sorted(p[1] for p in act.chooser.points)
    # both picks among the most uncertain (largest y) third of the pool, and not the same point
    assert all(rp.position_root_m[1] >= ys[len(ys) * 2 // 3] for rp in first)
    assert first[0].position_root_m != first[1].position_root_m
    again = act.next_reference_points(f, t, first_id=12, n=2)
    used = {rp.position_root_m for rp in first}
    assert not used & {rp.position_root_m for rp in again}  # a candidate is used once


def test_nominal_features_match_the_gaze_solver_and_leave_the_image_as_none():
    gaze = GazeSolver()
    p = np.array([-0.35, -0.05, 0.05])
    pose = gaze.look_at({**DEFAULT_SAFE_POSES.humanoid_deg}, p)
    f = nominal_features(gaze, pose, p)
    uv = gaze.project(pose, p[None])
    np.testing.assert_allclose(f[[0, 1]], uv["left"][0], atol=1e-9)
    np.testing.assert_allclose(f[[6, 7]], uv["right"][0], atol=1e-9)
    assert f[4] > 0 and f[5] > 0 and f[2] < f[0] < f[2] + f[4]
    away = {**pose, "neck_yaw": pose["neck_yaw"] + 60.0}
    assert nominal_features(gaze, away, p) is None


def test_active_settings_and_the_option_validate(capsys, tmp_path):
    with pytest.raises(ActiveError, match="members"):
        ActiveSettings.from_dict({"members": 1})
    with pytest.raises(ActiveError, match="unexpected"):
        ActiveSettings.from_dict({"bogus": 1})
    with pytest.raises(CollectError, match="active, coverage, random"):
        CollectConfig(samples=3, placement="grid").validate()
    cfg = CollectConfig(samples=10, placement="active", active=SMALL)
    assert CollectConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert CollectConfig.from_dict({"samples": 4}).active == ActiveSettings()  # older meta.json
    for argv, msg in ((["--placement", "coverage", "--active-batch", "2"], "apply to --placement active only"),
                      (["--placement", "active", "--active-seed-rps", "0"], "--active-seed-rps must be")):
        code = collect_rp.main(["--samples", "5", "--out", str(tmp_path / "d"), *argv])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and msg in err, err
        assert not (tmp_path / "d").exists()


def test_a_tiny_collect_rp_run_with_active_placement(capsys, tmp_path):
    out = tmp_path / "ds"
    code = collect_rp.main(["--devices", "sim", "--samples", "8", "--rps", "4", "--poses-per-rp", "2",
                            "--placement", "active", "--active-seed-rps", "2", "--active-batch", "1",
                            "--out", str(out), "--quiet", "--instance-seed", "3"])
    text = capsys.readouterr().out
    assert code == 0, text
    meta = json.loads((out / "meta.json").read_text())
    coll = meta["collection"]
    assert coll["config"]["placement"] == "active"
    # 2 seed RPs planned, then chosen one at a time until the 8 samples are in
    assert len(coll["plan"]) >= 4 and coll["active"]["rounds"] == len(coll["plan"]) - 2
    assert meta["samples"] == 8 and "active choice" in text


class Stop(Exception):
    pass


def test_a_stopped_active_collection_resumes_its_grown_plan_without_duplicates(tmp_path):
    from calibrationless.dataset import load_folder
    from controller.collect import CollectionDevices, Collector
    from drivers.workcell import open_workcell
    from tools.collect_rp import measured_placer_base

    out = tmp_path / "ds"
    cfg = CollectConfig(samples=8, rps=4, poses_per_rp=2, seed=4, placement="active", active=SMALL)
    wc = open_workcell("sim", sim_options={"seed": 5, "renderer": "auto"})
    try:
        wc.activate()
        wc.root_T_placer_base = measured_placer_base(wc)[0]
        devices = CollectionDevices.from_workcell(wc)
        seen = []

        def stop_at_6(sample) -> None:
            seen.append(sample)
            if len(seen) == 6:  # after the first chosen RP
                raise Stop

        with pytest.raises(Stop):
            Collector(devices, cfg, out, on_sample=stop_at_6).run()
        plan_before = json.loads((out / "meta.json").read_text())["collection"]["plan"]
        assert len(plan_before) >= 3
        rep = Collector(devices, None, out, resume=True).run()
    finally:
        wc.close()
    assert rep.complete and rep.samples == 8
    coll = json.loads((out / "meta.json").read_text())["collection"]
    assert coll["plan"][: len(plan_before)] == plan_before  # what was chosen stays chosen
    ds = load_folder(out)
    assert len(ds) == 8 and len(set(ds.sample_id.tolist())) == 8
    assert set(ds.rp_id.tolist()) <= {rp["rp_id"] for rp in coll["plan"]}
