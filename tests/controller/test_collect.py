"""The collection loop on the simulated workcell: end to end through the drivers, scored on the truth.

The loop only ever gets the drivers (``CollectionDevices``); the simulated world is watched here for
scoring: every call into its control or truth API is recorded with its caller, and none may come
from the controller. Guard tests plant near-collisions: a move into a held block (refused before
anything moves) and a placer that drives toward the head during a humanoid move (stopped, braked,
retreated, re-planned, no contact).
"""

from __future__ import annotations

import ast
import inspect
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from calibrationless.dataset import load_folder
from calibrationless.features import FEATURE_NAMES, ScalingLimits
from controller import collect as collect_mod
from controller import motion as motion_mod
from controller import placement as placement_mod
from controller.collect import (
    DIAGNOSTIC_COLUMNS,
    CollectConfig,
    CollectError,
    CollectionDevices,
    Collector,
    MoveRefused,
)
from controller.motion import guarded as guarded_mod
from drivers import description as kin
from drivers.base import ManualClock
from drivers.workcell import open_workcell
from tools.collect_rp import fault_options, measured_placer_base

ROOT = Path(__file__).resolve().parents[2]

# World methods a controller could use to cheat (control by teleport, or read the truth).
WORLD_METHODS = (
    "set_humanoid_pose_deg", "set_placer_motors_deg", "place_block_root", "humanoid_joints_deg",
    "placer_motors_deg", "is_moving", "true_block_pose_root", "true_block_position_root", "true_palm_pose_root",
    "true_palm_position_root", "true_cameras", "link_pose_root", "true_min_distances", "true_contacts", "step",
    "true_eye_pose_root",
)


def open_sim(seed: int, profile: str | Path = "sim", **opts):
    wc = open_workcell(profile, sim_options={"seed": seed, "renderer": "auto", **opts})
    wc.activate()
    wc.root_T_placer_base = measured_placer_base(wc)[0]
    return wc


class WorldSpy:
    """Records every call of ``WORLD_METHODS`` with the first caller outside ``sim_devices``."""

    def __init__(self, monkeypatch) -> None:
        from sim_devices.world import World

        self.calls: list[tuple[str, str]] = []
        self.paused = False
        for name in WORLD_METHODS:
            original = getattr(World, name)
            monkeypatch.setattr(World, name, self._wrap(name, original))

    def _wrap(self, name, original):
        spy = self

        def wrapper(*args, **kwargs):
            if not spy.paused:
                frame = sys._getframe(1)
                while frame is not None and frame.f_globals.get("__name__", "").startswith("sim_devices"):
                    frame = frame.f_back
                spy.calls.append((name, frame.f_globals.get("__name__", "?") if frame else "?"))
            return original(*args, **kwargs)

        return wrapper

    def from_controller(self) -> list[tuple[str, str]]:
        return [c for c in self.calls if c[1].startswith("controller")]


@pytest.fixture(scope="module")
def run12(tmp_path_factory):
    """One 12-sample, 3-RP collection with the world under watch; truth read at every sample."""
    mp = pytest.MonkeyPatch()
    out = tmp_path_factory.mktemp("collect") / "ds"
    wc = open_sim(11)
    try:
        spy = WorldSpy(mp)
        truth: list[tuple[np.ndarray, np.ndarray]] = []

        def on_sample(sample):
            spy.paused = True  # the test's own reading of the truth
            try:
                truth.append((sample.target_root_m, wc.host.ground_truth.block_position_root(),
                              dict(sample.placer_motors_deg)))
            finally:
                spy.paused = False

        devices = CollectionDevices.from_workcell(wc)
        report = Collector(devices, CollectConfig(samples=12, rps=3, seed=5), out, on_sample=on_sample).run()
        spy.paused = True
        yield {"report": report, "out": out, "truth": truth, "spy": spy, "devices": devices,
               "contacts": list(wc.host.ground_truth.contact_events), "wc": wc}
    finally:
        mp.undo()
        wc.close()


def test_small_collection_end_to_end(run12):
    rep, out = run12["report"], run12["out"]
    assert rep.complete and rep.samples == 12 and rep.new_samples == 12
    assert rep.reference_points == 3
    ds = load_folder(out)
    assert len(ds) == 12 and ds.n_reference_points == 3
    assert sorted(ds.sample_id.tolist()) == list(range(12))
    assert set(DIAGNOSTIC_COLUMNS) <= set(ds.diagnostics)
    # the features are detections inside the image and encoder angles inside the limits
    f = ds.features
    assert np.all((f[:, 0] > 0) & (f[:, 0] < 640) & (f[:, 1] > 0) & (f[:, 1] < 480))
    lim = run12["devices"].limits
    for j, name in enumerate(FEATURE_NAMES[12:]):
        joint = name.removesuffix("_deg")
        assert np.all(f[:, 12 + j] >= lim[joint].min_deg - 1e-6) and np.all(f[:, 12 + j] <= lim[joint].max_deg + 1e-6)
    # every stored sample met the tolerances, and its target lies near its planned RP
    d = ds.diagnostics
    meta = ds.meta
    assert np.all(np.abs(d["skew_s"]) <= meta["tolerances"]["max_skew_s"])
    assert np.all(d["encoder_age_s"] <= meta["tolerances"]["max_encoder_age_s"])
    assert np.all(d["humanoid_motion_deg"] <= meta["tolerances"]["still_tolerance_deg"])
    assert np.all(d["placer_moving"] == 0)
    assert np.all(d["target_vs_plan_m"] < 0.005)
    # (rp, attempt) is the resume key: never twice
    keys = list(zip(ds.rp_id.tolist(), d["pose_attempt"].tolist(), strict=True))
    assert len(set(keys)) == len(keys)


def test_meta_describes_the_collection(run12):
    meta = json.loads((run12["out"] / "meta.json").read_text())
    assert meta["schema_version"] == 1 and meta["kind"] == "rp-collection"
    assert meta["frame"] == "root" and "x backward" in meta["frames"]["targets"]
    scaling = ScalingLimits.from_dict(meta["scaling"])
    assert scaling.feature_max[0] == 640 and scaling.feature_max[1] == 480
    assert scaling.feature_min[12] == run12["devices"].limits["neck_pitch"].min_deg
    assert meta["seed"] == 5 and meta["software_version"]
    assert meta["device_profile"]["name"] == "sim" and meta["device_profile"]["model"] == "icub-v2"
    coll = meta["collection"]
    assert coll["status"] == "complete" and coll["config"]["samples"] == 12
    assert len(coll["plan"]) >= 3 and sum(coll["quotas"]) == 12
    assert set(meta["time_split_s"]) >= {"moving", "rendering", "bus", "detection"}
    assert meta["time_split_s"]["rendering"] > 0
    assert isinstance(meta["rejections"], dict)
    assert meta["counts"]["accepted"] == 12 and meta["counts"]["moves"] >= 12


def test_stored_targets_come_from_the_encoders_and_miss_the_truth_by_the_error_budget(run12):
    meta = json.loads((run12["out"] / "meta.json").read_text())
    assert meta["label_frame"] == "root"
    reg = np.asarray(meta["registration"]["root_T_placer_base"])
    np.testing.assert_allclose(reg, run12["wc"].profile.root_T_placer_base)  # the profile's measured base
    ds = load_folder(run12["out"])
    inst = run12["wc"].host.ground_truth.instance
    errors = []
    for (label, truth, motors), placer in zip(run12["truth"], ds.targets_in("placer"), strict=True):
        # the label: the motors' encoder readings through the nominal Katana and the registration
        fk = kin.katana_block_pose(kin.NOMINAL_KATANA, motors)[:3, 3]
        np.testing.assert_allclose(placer, fk, atol=1e-9)
        np.testing.assert_allclose(label, reg[:3, :3] @ fk + reg[:3, 3], atol=1e-9)
        # the truth: the same readings through the true base, chain and seating of the block
        true_block = inst.true_placer_base() @ kin.katana_block_pose(inst.true_katana_geometry(), motors) \
            @ inst.block_seat()
        np.testing.assert_allclose(truth, true_block[:3, 3], atol=2e-4)
        errors.append(float(np.linalg.norm(label - truth)))
    assert len(errors) == 12
    assert 0.5e-3 < np.median(errors) and max(errors) < 0.02  # a tape-measured base, a precise placer
    assert run12["contacts"] == []
    dist = run12["wc"].host.ground_truth.min_distances()
    assert min(dist.values()) > 0.0


def test_the_loop_never_touches_the_world(run12):
    spy = run12["spy"]
    # the simulation itself did its work (rendering reads the true eye poses) ...
    assert any(name == "true_eye_pose_root" for name, _ in spy.calls)
    # ... but nothing of it was called from the controller
    assert spy.from_controller() == []
    # what the loop is given holds drivers only
    devices = run12["devices"]
    for f in devices.__dataclass_fields__:
        value = getattr(devices, f)
        if f == "clock":
            # the lockstep clock is the world's; to the loop it is a drivers Clock (now / sleep)
            assert isinstance(value, ManualClock)
            continue
        assert "sim_devices" not in type(value).__module__, f
    assert not hasattr(devices, "host")


def _package_modules(*packages):
    import importlib
    import pkgutil

    for pkg in packages:
        yield pkg
        for info in pkgutil.iter_modules(pkg.__path__, pkg.__name__ + "."):
            yield importlib.import_module(info.name)


def test_the_loop_modules_do_not_know_the_simulation():
    from controller import reach_session

    for mod in (*_package_modules(collect_mod, motion_mod), placement_mod, reach_session):
        src = inspect.getsource(mod)
        tree = ast.parse(src)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                assert not (node.module or "").startswith(("sim_devices", "tools")), mod.__name__
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith(("sim_devices", "tools")) for a in node.names), mod.__name__
            elif isinstance(node, ast.Attribute):
                assert node.attr not in ("host", "ground_truth", "world"), (mod.__name__, node.attr)


def test_same_seed_gives_the_same_dataset(run12, tmp_path):
    wc = open_sim(11)
    try:
        rep = Collector(CollectionDevices.from_workcell(wc), CollectConfig(samples=12, rps=3, seed=5),
                        tmp_path / "again").run()
    finally:
        wc.close()
    assert rep.complete
    # same machine, same process: byte identity is guaranteed here, not across CPUs (see the README)
    assert (tmp_path / "again" / "samples.csv").read_bytes() == (run12["out"] / "samples.csv").read_bytes()


# --------------------------------------------------------------------------------------------------
# guard


def _ik(wc, p_root):
    b = kin.invert_transform(wc.root_T_placer_base)
    return kin.katana_ik(kin.NOMINAL_KATANA, b[:3, :3] @ np.asarray(p_root) + b[:3, 3])


@pytest.fixture()
def guard_rig(tmp_path):
    wc = open_sim(11, katana_calibrated=True)
    c = Collector(CollectionDevices.from_workcell(wc), CollectConfig(samples=1), tmp_path / "unused")
    rp = np.array([-0.36, -0.06, 0.05])
    look = c.gaze.look_at(dict(c.arm_pose), rp)
    c.move({n: look[n] for n in c.h_names}, _ik(wc, rp))
    try:
        yield wc, c, rp
    finally:
        wc.close()


def test_a_move_into_a_held_block_is_refused_before_anything_moves(guard_rig):
    wc, c, rp = guard_rig
    head = c.gaze.head_frame({**c.fixed_deg, **c._humanoid_now()})[:3, 3]
    # the block held 12 cm in front of the face (the guard accepts that), then a lean forward into it
    c.move(None, _ik(wc, head + np.array([-0.12, 0.0, -0.02])))
    before = c._humanoid_now()
    rejected = c.counts.plans_rejected
    lean = c.gaze.look_at({**c.arm_pose, "torso_pitch": 25.0}, rp)
    with pytest.raises(MoveRefused) as err:
        c.move({n: lean[n] for n in c.h_names}, None)
    assert err.value.reason == "guard_rejected"
    assert c.counts.plans_rejected == rejected + 1
    wc.clock.sleep(0.2)
    after = c._humanoid_now()
    assert max(abs(after[n] - before[n]) for n in before) < 1e-6  # nothing was commanded
    assert wc.host.ground_truth.contact_events == []


def test_a_placer_driving_at_the_head_stops_the_move_which_retreats_and_replans(guard_rig):
    wc, c, rp = guard_rig
    look = c.gaze.look_at({**c.arm_pose, "torso_yaw": -20.0}, rp)
    pose = {n: look[n] for n in c.h_names}
    head = c.gaze.head_frame({**c.fixed_deg, **pose})[:3, 3]
    intruder = _ik(wc, head + np.array([-0.08, 0.0, -0.02]))  # comes to rest inside the guard's margin
    assert min(c.guard.min_distances({**c.fixed_deg, **pose}, intruder).values()) < c.cfg.margin_m
    # something else commands the placer toward the face while the humanoid turns
    wc.placer.move_to(intruder)
    wc.clock.sleep(0.4)
    c.move(pose, None)
    assert c.counts.collisions_avoided == 1 and c.counts.retreats == 1
    now = c._humanoid_now()
    assert max(abs(now[n] - pose[n]) for n in pose) < 0.2  # re-planned from the safe poses and arrived
    # the retreat parked the placer
    p = c._placer_now()
    assert max(abs(p[n] - kin.KATANA_PARK_DEG[n]) for n in p) < 0.5
    assert wc.host.ground_truth.contact_events == []


def test_a_look_ahead_brake_ruckig_cannot_plan_does_not_end_the_move(guard_rig, monkeypatch):
    wc, c, rp = guard_rig
    import controller.braking as safety

    def refuse(*args, **kwargs):
        raise collect_mod.TrajectoryError("brake check: ruckig refused the input")

    monkeypatch.setattr(safety, "plan_stop", refuse)
    look = c.gaze.look_at({**c.arm_pose, "torso_yaw": 15.0}, rp)
    pose = {n: look[n] for n in c.h_names}
    c.move(pose, None)
    assert c.counts.brake_check_errors > 0 and c.counts.collisions_avoided == 0
    now = c._humanoid_now()
    assert max(abs(now[n] - pose[n]) for n in pose) < 0.2


def test_without_a_planned_brake_the_servos_stop_on_their_own_and_the_loop_retreats(guard_rig, monkeypatch):
    wc, c, rp = guard_rig

    def refuse(*args, **kwargs):
        raise collect_mod.TrajectoryError("stop 0: ruckig refused the input")

    monkeypatch.setattr(guarded_mod, "plan_stops", refuse)
    look = c.gaze.look_at({**c.arm_pose, "torso_yaw": -20.0}, rp)
    pose = {n: look[n] for n in c.h_names}
    head = c.gaze.head_frame({**c.fixed_deg, **pose})[:3, 3]
    wc.placer.move_to(_ik(wc, head + np.array([-0.08, 0.0, -0.02])))
    wc.clock.sleep(0.4)
    c.move(pose, None)
    assert c.counts.collisions_avoided == 1 and c.counts.retreats == 1
    assert wc.host.ground_truth.contact_events == []


# --------------------------------------------------------------------------------------------------
# faults


def test_with_every_fault_on_the_collection_completes_and_faults_add_nothing_to_the_labels(tmp_path):
    # a placer link with a short reply timeout: corrupted requests are answered by silence
    profile = tmp_path / "sim-faults.toml"
    text = (ROOT / "drivers" / "profiles" / "sim.toml").read_text()
    assert "read_timeout_s = 0.3" in text
    profile.write_text(text.replace("read_timeout_s = 0.3", "read_timeout_s = 0.02"))
    faults = fault_options(12)  # the set: the crash and the bus-off come after the calibration
    wc = open_sim(4, profile, faults=faults)
    errors: list[float] = []
    clean: list[float] = []
    reg = np.asarray(wc.root_T_placer_base)

    def label_of(motors) -> np.ndarray:
        return (reg @ kin.katana_block_pose(kin.NOMINAL_KATANA, motors))[:3, 3]

    try:
        def on_sample(sample):
            gt = wc.host.ground_truth
            truth = gt.block_position_root()
            errors.append(float(np.linalg.norm(sample.target_root_m - truth)))
            # the same placement fault-free: the label the placer's exact position would give
            clean.append(float(np.linalg.norm(label_of(gt.placer_motors_deg()) - truth)))

        rep = Collector(CollectionDevices.from_workcell(wc), CollectConfig(samples=12, rps=3, seed=2),
                        tmp_path / "ds", on_sample=on_sample).run()
        injected = wc.host.fault_counts()
        contacts = wc.host.ground_truth.contact_events
    finally:
        wc.close()
    assert rep.complete and rep.samples == 12
    assert len(errors) == 12 and max(errors) < 0.02
    assert np.percentile(errors, 95) <= np.percentile(clean, 95) + 0.0005  # faults add at most 0.5 mm
    assert contacts == []
    # every fault kind happened, and the loop saw the crash and the bus-off
    assert injected["placer"]["crashes"] == 1 and injected["placer"]["corrupted_bytes"] > 0
    assert any(v.get("bus_off_periods", 0) >= 1 for k, v in injected.items() if k.startswith("joints."))
    assert sum(v.get("frames_lost", 0) for k, v in injected.items() if k.startswith("joints.")) > 0
    assert injected["cameras.left"]["dropped_fault"] + injected["cameras.right"]["dropped_fault"] > 0
    assert rep.counts.device_faults >= 2 and rep.counts.recoveries >= 2
    ds = load_folder(tmp_path / "ds")
    tol = ds.meta["tolerances"]
    assert np.all(np.abs(ds.diagnostics["skew_s"]) <= tol["max_skew_s"])
    assert np.all(ds.diagnostics["encoder_age_s"] <= tol["max_encoder_age_s"])


# --------------------------------------------------------------------------------------------------
# bad input


def test_bad_configurations_are_one_clear_error():
    with pytest.raises(CollectError, match="samples"):
        CollectConfig(samples=0).validate()
    with pytest.raises(CollectError, match="rps"):
        CollectConfig(samples=3, rps=5).validate()
    with pytest.raises(CollectError, match="placement"):
        CollectConfig(samples=3, placement="grid").validate()
    with pytest.raises(CollectError, match="control_rate_hz"):
        CollectConfig(samples=3, control_rate_hz=math.nan).validate()
    cfg = CollectConfig(samples=7, rps=2, seed=3)
    assert CollectConfig.from_dict(cfg.to_dict()) == cfg
