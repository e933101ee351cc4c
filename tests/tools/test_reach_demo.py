"""``reach-demo`` end to end on the simulated workcell (2 trials), and its refusals of bad input."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from calibrationless.dataset.identity import instance_fingerprint
from calibrationless.features import feature_vector
from calibrationless.modelfile import save_localiser
from calibrationless.train import RECIPES, fit
from controller.gaze import look_at
from drivers import description as kin
from sim_devices.instance import RobotInstance
from tools import reach_demo
from tools.sampling import sim_scaling

_CUBE = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * 0.02


def _box(cam, root_T_eye, p):
    uv = kin.project_root_points(cam, root_T_eye, np.vstack([p, p + _CUBE]))
    c, corners = uv[0], uv[1:]
    x0, y0 = corners.min(axis=0)
    x1, y1 = corners.max(axis=0)
    return (c[0], c[1], x0, y0, x1 - x0, y1 - y0)


def _synthetic_dataset(instance, n, seed):
    """Stereo features of block centres as the true robot would see them (projections, no rendering)."""
    rng = np.random.default_rng(seed)
    geom, cams = instance.true_humanoid_geometry(), instance.true_cameras()
    lo = np.array(kin.NOMINAL_LAYOUT.block_workspace_min_m)
    hi = np.array(kin.NOMINAL_LAYOUT.block_workspace_max_m)
    feats, targets = [], []
    while len(feats) < n:
        p = rng.uniform(lo, hi)
        joints = {nm: 0.0 for nm in kin.HUMANOID_JOINT_NAMES}
        joints.update(torso_pitch=rng.uniform(5.0, 25.0), torso_roll=rng.uniform(-5, 5), torso_yaw=rng.uniform(-10, 10))
        joints.update(look_at(p + rng.normal(0, 0.02, 3), joints))
        boxes = [_box(cams[e], kin.eye_pose(geom, joints, e), p) for e in ("left", "right")]
        f = feature_vector(boxes[0], boxes[1], {nm: joints[nm] for nm in kin.HUMANOID_JOINT_NAMES[:9]})
        feats.append(f)
        targets.append(p)
    return np.array(feats), np.array(targets)


def _identity(instance):
    return {"instance_seed": instance.seed, "instance_fingerprint": instance_fingerprint(instance.to_dict())}


def test_instance_fingerprint_is_the_same_on_every_cpu_but_not_for_another_robot():
    d = RobotInstance.sample(3).to_dict()
    cx = d["cameras"]["left"]["cx_px"]
    ulp_off = json.loads(json.dumps(d))
    ulp_off["cameras"]["left"]["cx_px"] = float(np.nextafter(cx, np.inf))  # another libm's last digit
    other = json.loads(json.dumps(d))
    other["cameras"]["left"]["cx_px"] = cx + 1e-6
    assert instance_fingerprint(ulp_off) == instance_fingerprint(d)
    assert instance_fingerprint(other) != instance_fingerprint(d)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A small localiser for robot instance 0 (and one claiming instance 1), trained in a few seconds."""
    out = tmp_path_factory.mktemp("reach-models")
    inst = RobotInstance.sample(0)
    f, t = _synthetic_dataset(inst, 500, seed=0)
    recipe = dataclasses.replace(RECIPES["mlp-adam"], hidden=(32, 32), ensemble=1, epochs=600)
    (model,) = fit(recipe, f, t, sim_scaling(), seed=0)
    model.meta = {**model.meta, "robot": _identity(inst)}
    good = save_localiser(out / "model.json", model)
    other = dataclasses.replace(model, meta={**model.meta, "robot": _identity(RobotInstance.sample(1))})
    wrong_robot = save_localiser(out / "other-robot.json", other)
    sc = model.scaling
    renamed = dataclasses.replace(sc, feature_names=tuple(f"x{i}" for i in range(len(sc.feature_names))))
    wrong_layout = save_localiser(out / "other-layout.json", dataclasses.replace(model, scaling=renamed))
    return {"good": good, "other_robot": wrong_robot, "other_layout": wrong_layout}


def test_demo_runs_end_to_end(models, tmp_path, capsys):
    out = tmp_path / "demo"
    rc = reach_demo.main(["--devices", "sim", "--model", str(models["good"]), "--trials", "2", "--seed", "0",
                          "--out", str(out), "--vision-period", "0.2"])
    assert rc == 0, capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    s = metrics["summary"]["learned"]
    assert s["trials"] == 2 and len(metrics["trials"]) == 2
    for key in ("success_rate_10mm", "median_final_mm", "p95_final_mm", "true_contacts"):
        assert key in s
    assert s["true_contacts"] == 0 and s["retreat_contacts"] == 0
    assert metrics["meta"]["teleports"] == 0
    for t in metrics["trials"]:
        assert t["retreat_ok"] is True  # every trial ends with a guarded retreat, not a reset
        assert np.isfinite(t["final_mm"])
        # the parts of the error add up to no less than the whole (triangle inequality)
        if t["outcome"] == "reached":
            assert t["final_mm"] <= t["localiser_mm"] + t["arm_model_mm"] + t["controller_mm"] + 1e-6
    report = (out / "report.md").read_text()
    assert "| learned |" in report and "final_error_hist.png" in report
    assert (out / "final_error_hist.png").stat().st_size > 1000
    assert (out / "error_over_time.png").stat().st_size > 1000
    video = out / "reach.mp4"
    assert video.stat().st_size > 10_000
    assert "report:" in capsys.readouterr().out


@pytest.mark.parametrize("which,needle", [("other_robot", "trained on robot"), ("other_layout", "feature layout")])
def test_a_model_of_another_robot_or_layout_is_refused(models, tmp_path, capsys, which, needle):
    rc = reach_demo.main(["--model", str(models[which]), "--trials", "1", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert needle in err and err.count("\n") == 0


@pytest.mark.parametrize("argv,needle", [
    (["--trials", "0"], "--trials"),
    (["--localiser", "learned"], "needs --model"),
    (["--model", "/no/such/model.json"], "no such file"),
    (["--vision-period", "5"], "--vision-period"),
    (["--localiser", "geometric-calibrated"], "needs --calibration"),
    (["--localiser", "geometric-calibrated", "--calibration", "/no/such/cal.json"], "no such file"),
    (["--devices", "no-such-profile", "--localiser", "geometric-oracle"], "unknown profile"),
])
def test_bad_input_gets_one_clear_line(tmp_path, capsys, argv, needle):
    rc = reach_demo.main([*argv, "--out", str(tmp_path / "y")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert needle in err and err.count("\n") == 0


def test_a_simulated_profile_gets_the_left_arm_bus_and_a_hardware_one_without_it_is_refused():
    from drivers.profile import builtin_profiles, parse_profile

    prof = reach_demo.resolve_profile("sim")
    driven = {j for names in prof.joint_names.values() for j in names}
    assert set(kin.ARM_JOINT_NAMES) <= driven
    for n in kin.ARM_JOINT_NAMES:
        assert prof.limits[n].min_deg == kin.HUMANOID_JOINT_LIMITS_DEG[n][0]
    path = builtin_profiles()["hardware-example"]
    lines = path.read_text().splitlines()
    start = lines.index("[joints.left_arm]")
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].strip())
    no_arm = parse_profile("\n".join(lines[:start] + lines[end:]), path=path)
    with pytest.raises(reach_demo.UsageError, match="left arm"):
        reach_demo.resolve_profile(no_arm)


def test_summary_counts_success_and_contacts():
    def rec(i, final, contacts=0):
        return reach_demo.TrialRecord(
            index=i, localiser="learned", placement_m=[0, 0, 0], outcome="reached", message="", duration_s=1.0,
            reach_s=0.1, final_mm=final, localiser_mm=1.0, arm_model_mm=1.0, controller_mm=1.0,
            true_contacts=contacts, contact_links=[], palm_touched_block=False, table_contacts=0, moving=False,
            tracking_last_s_mm=None, vision={}, tick_ms_median=0.5, tick_ms_p95=0.6, vision_tick_ms_median=0.7,
            guard_ms_median=0.2)

    r2 = rec(2, 30.0, contacts=2)
    r2.retreat_contacts = 1
    s = reach_demo.summarise([rec(0, 5.0), rec(1, 9.9), r2])["learned"]
    assert s["trials"] == 3
    assert s["success_rate_10mm"] == pytest.approx(2 / 3)
    assert s["median_final_mm"] == pytest.approx(9.9)
    assert s["true_contacts"] == 2 and s["trials_with_contact"] == 1 and s["retreat_contacts"] == 1
    assert "| learned | 3 | 67% |" in "\n".join(reach_demo.table_rows({"learned": s}))
