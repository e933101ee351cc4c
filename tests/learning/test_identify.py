"""Model-based identification: known perturbations of the nominal model are recovered, calibration
files are validated, the identified localiser triangulates through them, the hybrid chooses honestly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibrationless.features import FEATURE_NAMES, JOINT_NAMES
from calibrationless.identify import (
    Calibration,
    CalibrationFileError,
    IdentificationError,
    IdentifiedLocaliser,
    IdentifyConfig,
    calibration_from,
    identify,
    select_free,
)
from calibrationless.identify.hybrid import choose, combine
from calibrationless.identify.model import RobotModel, parameter_specs
from drivers import description as kin

TRUE = {
    "offset.neck_pitch_deg": 1.5, "offset.neck_yaw_deg": -1.2, "offset.eyes_tilt_deg": 2.0,
    "offset.eyes_version_deg": -1.0, "offset.eyes_vergence_deg": 5.0,
    "camera.left.fx_px": 410.0, "camera.left.fy_px": 415.0, "camera.right.fx_px": 430.0, "camera.right.fy_px": 428.0,
    "mount.right.tilt_deg": 0.8, "mount.left.roll_deg": -1.5,
    "target.tx_m": 0.01, "target.ty_m": -0.008, "target.tz_m": 0.005, "target.rz_deg": 1.0,
}


def synthetic(n: int, seed: int, true: dict[str, float], noise_px: float = 0.2):
    """Features (N, 21) and targets (N, 3) seen by a robot whose parameters are ``true``."""
    rng = np.random.default_rng(seed)
    model = RobotModel(parameter_specs())
    x = model.nominal_vector()
    for k, v in true.items():
        x[model.names.index(k)] = v
    joints = {
        "neck_pitch": rng.uniform(-25, 15, n), "neck_roll": rng.uniform(-5, 5, n), "neck_yaw": rng.uniform(-25, 25, n),
        "eyes_tilt": rng.uniform(-15, 10, n), "eyes_version": rng.uniform(-15, 15, n),
        "eyes_vergence": rng.uniform(0, 20, n), "torso_yaw": rng.uniform(-10, 10, n),
        "torso_roll": rng.uniform(-5, 5, n), "torso_pitch": rng.uniform(0, 20, n),
    }
    # targets straight out in front of the nominal left eye, 0.3-0.6 m away, within the field of view
    poses = np.stack([kin.eye_pose(kin.NOMINAL_HUMANOID, {k: v[i] for k, v in joints.items()}, "left")
                      for i in range(n)])
    ray = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.25, 0.25, n), np.ones(n)])
    p_root = poses[:, :3, 3] + np.einsum("nij,nj->ni", poses[:, :3, :3], ray * rng.uniform(0.3, 0.6, (n, 1)))
    from calibrationless.identify.model import target_transform

    rt = target_transform(model.as_dict(x), np.eye(4))
    inv = kin.invert_transform(rt)
    targets = p_root @ inv[:3, :3].T + inv[:3, 3]
    uv = model.project(x, joints, targets) + rng.normal(0, noise_px, (n, 4))
    f = np.zeros((n, len(FEATURE_NAMES)))
    for k, eye in enumerate(("left", "right")):
        f[:, FEATURE_NAMES.index(f"{eye}_cx_px")] = uv[:, 2 * k]
        f[:, FEATURE_NAMES.index(f"{eye}_cy_px")] = uv[:, 2 * k + 1]
        f[:, FEATURE_NAMES.index(f"{eye}_w_px")] = 40.0
        f[:, FEATURE_NAMES.index(f"{eye}_h_px")] = 40.0
        f[:, FEATURE_NAMES.index(f"{eye}_x_px")] = uv[:, 2 * k] - 20.0
        f[:, FEATURE_NAMES.index(f"{eye}_y_px")] = uv[:, 2 * k + 1] - 20.0
    for j in JOINT_NAMES:
        f[:, FEATURE_NAMES.index(f"{j}_deg")] = joints[j]
    return f, targets


FREE = ("offset.neck_pitch_deg", "offset.neck_yaw_deg", "offset.eyes_*", "camera.*.f?_px", "mount.right.tilt_deg",
        "mount.left.roll_deg", "target.*")


def test_known_perturbations_are_recovered():
    f, t = synthetic(300, 1, TRUE)
    ident = identify(f, t, "root", IdentifyConfig(free=FREE))
    assert ident.success
    for name, v in TRUE.items():
        tol = 2.0 if name.endswith("_px") else (0.002 if name.endswith("_m") else 0.15)
        assert abs(ident.values[name] - v) < tol, (name, ident.values[name], v)
        assert ident.std_errors[name] < tol
    assert ident.residual_stats()["median"] < 0.4
    # the localiser through the identified model places held-out targets within a few mm
    f2, t2 = synthetic(100, 2, TRUE, noise_px=0.0)
    err = np.abs(IdentifiedLocaliser(calibration_from(ident)).predict(f2) - t2) * 1000
    assert np.nanmean(err) < 3.0


def test_unknown_target_frame_is_registered():
    true = dict(TRUE)
    f, t_root = synthetic(150, 3, true)
    # the targets in a placer frame 0.66 m away and turned by 30 degrees about z
    placer = kin.translation(-0.66, -0.06, -0.10) @ kin.rot_z(np.radians(30.0))
    inv = kin.invert_transform(placer)
    t = t_root @ inv[:3, :3].T + inv[:3, 3]
    ident = identify(f, t, "katana", IdentifyConfig(free=FREE))
    assert ident.residual_stats()["median"] < 0.5
    f2, t2_root = synthetic(100, 4, true, noise_px=0.0)
    t2 = t2_root @ inv[:3, :3].T + inv[:3, 3]
    err = np.abs(IdentifiedLocaliser(calibration_from(ident)).predict(f2) - t2) * 1000
    assert np.nanmean(err) < 4.0


def test_nominal_data_leaves_nominal_model():
    f, t = synthetic(120, 5, {}, noise_px=0.0)
    ident = identify(f, t, "root")
    assert ident.residual_stats()["p95"] < 0.05
    assert abs(ident.values["offset.eyes_vergence_deg"]) < 0.01


def test_free_patterns_and_errors():
    assert select_free(["camera.left.fx_px"]) == ["camera.left.fx_px"]
    assert "offset.neck_roll_deg" not in select_free(["offset.*", "!offset.neck_roll_deg"])
    f, t = synthetic(20, 6, {})
    with pytest.raises(IdentificationError, match="matches no parameter"):
        identify(f, t, "root", IdentifyConfig(free=("camera.middle.*",)))
    with pytest.raises(IdentificationError, match="too few"):
        identify(f[:5], t[:5], "root")
    bad = f.copy()
    bad[0, 0] = np.nan
    with pytest.raises(IdentificationError, match="not finite"):
        identify(bad, t, "root")


@pytest.fixture(scope="module")
def identified():
    f, t = synthetic(60, 7, TRUE)
    return identify(f, t, "root", IdentifyConfig(free=FREE))


def _saved(tmp_path, ident):
    return ident, calibration_from(ident, {"data": "synthetic"}).save(tmp_path / "calib.json")


def test_calibration_file_round_trip(tmp_path, identified):
    ident, path = _saved(tmp_path, identified)
    calib = Calibration.load(path)
    for name in ident.free:
        assert calib.values[name] == pytest.approx(ident.values[name], abs=1e-8)
        assert calib.std_errors[name] == pytest.approx(ident.std_errors[name], abs=1e-8)
    f, _ = synthetic(10, 8, TRUE)
    np.testing.assert_allclose(IdentifiedLocaliser.load(path).predict(f),
                               IdentifiedLocaliser(calibration_from(ident)).predict(f), atol=1e-7)
    root = IdentifiedLocaliser(calib, frame="root").predict(f)
    assert root.shape == (10, 3) and np.all(np.isfinite(root))


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.update(version=2), "field 'version' must be 1"),
        (lambda d: d.update(format="model"), "field 'format'"),
        (lambda d: d["parameters"].pop("camera.left.fx_px"), "parameters.camera.left.fx_px' is missing"),
        (lambda d: d["parameters"]["camera.left.fx_px"].update(value="445"), "must be a finite number"),
        (lambda d: d["parameters"]["camera.left.fx_px"].update(value=-3.0), "outside the plausible range"),
        (lambda d: d["parameters"].update({"camera.left.k9": {"value": 0, "nominal": 0}}), "not a parameter"),
        (lambda d: d.update(root_T_target=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "not a rigid"),
        (lambda d: d.update(root_T_target=[[1, 0], [0, 1]]), "4x4"),
        (lambda d: d.update(target_frame=""), "target_frame"),
    ],
)
def test_bad_calibration_files_are_refused_with_one_line(tmp_path, identified, mutate, match):
    _, path = _saved(tmp_path, identified)
    data = json.loads(path.read_text())
    mutate(data)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(CalibrationFileError, match=match) as exc:
        Calibration.load(bad)
    assert "\n" not in str(exc.value) and str(bad) in str(exc.value)


def test_broken_calibration_files(tmp_path):
    with pytest.raises(CalibrationFileError, match="not found"):
        Calibration.load(tmp_path / "none.json")
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(CalibrationFileError, match=r"x.json:1: not valid JSON"):
        Calibration.load(p)


def test_hybrid_selection_rule():
    cv = {"identified": {"x": 10.0, "y": 10.0, "z": 10.0}, "identified+residual": {"x": 6.0, "y": 7.0, "z": 5.0},
          "learned": {"x": 5.0, "y": 9.0, "z": 6.0}, "mean": {"x": 6.0, "y": 6.0, "z": 6.0}}
    assert choose(cv) == "identified+residual"  # a tie (6.0 and 6.0) goes to the simpler candidate
    cv["mean"] = {"x": 5.8, "y": 5.8, "z": 5.8}
    assert choose(cv) == "identified+residual"  # within 5 %: the simpler one
    cv["mean"] = {"x": 5.0, "y": 5.0, "z": 5.0}
    assert choose(cv) == "mean"
    cv["mean"] = {"x": 7.0, "y": 7.0, "z": 7.0}
    cv["learned"] = {"x": 1.0, "y": 1.0, "z": 1.0}
    assert choose(cv) == "learned"
    cv["learned"] = {"x": float("nan"), "y": 1.0, "z": 1.0}
    assert choose(cv) == "identified+residual"  # a candidate without a finite error is never chosen
    ident = np.array([[1.0, 1.0, 1.0], [np.nan, np.nan, np.nan]])
    res = np.full((2, 3), 0.5)
    learned = np.full((2, 3), 3.0)
    np.testing.assert_allclose(combine("identified+residual", ident, res, learned), [[1.5] * 3, [3.0] * 3])
    np.testing.assert_allclose(combine("mean", ident, res, learned), [[2.25] * 3, [3.0] * 3])
    with pytest.raises(ValueError, match="unknown hybrid choice"):
        combine("magic", ident, res, learned)


def test_identify_robot_command(tmp_path, capsys):
    from calibrationless.dataset import DatasetWriter
    from calibrationless.features import TARGET_NAMES
    from tools import identify_robot

    f, t = synthetic(60, 9, TRUE)
    folder = tmp_path / "ds"
    with DatasetWriter.create(folder, {"frame": "root"}) as w:
        for i in range(len(f)):
            row = {"rp_id": i // 6, "t_s": float(i), "reachable": None}
            row.update(zip(FEATURE_NAMES, f[i].tolist(), strict=True))
            row.update(zip(TARGET_NAMES, t[i].tolist(), strict=True))
            w.append(row)
    out = tmp_path / "calib.json"
    assert identify_robot.main([str(folder), "--out", str(out), "--free", ",".join(FREE), "--holdout-rps", "0.2"]) == 0
    text = capsys.readouterr().out
    assert "reprojection residual (test)" in text and "offset.eyes_vergence_deg" in text
    assert Calibration.load(out).values["offset.eyes_vergence_deg"] == pytest.approx(5.0, abs=0.3)
    assert identify_robot.main([str(tmp_path / "none"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("identify-robot: ") and "\n" not in err
    assert identify_robot.main([str(folder), "--out", str(out), "--free", "nothing.*"]) == 2
    assert "matches no parameter" in capsys.readouterr().err


def test_reach_demo_refuses_a_missing_or_bad_calibration(tmp_path, capsys):
    from tools import reach_demo

    assert reach_demo.main(["--localiser", "geometric-identified", "--out", str(tmp_path / "a")]) == 2
    assert "needs --calibration" in capsys.readouterr().err
    bad = tmp_path / "calib.json"
    bad.write_text('{"format": "robot-calibration", "version": 7}')
    assert reach_demo.main(["--localiser", "geometric-identified", "--calibration", str(bad),
                            "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert "field 'version' must be 1" in err and err.count("\n") == 0


def test_hybrid_with_few_reference_points_is_the_identified_model():
    from calibrationless.features import PRESETS
    from calibrationless.identify.hybrid import fit_hybrid

    f, t = synthetic(60, 10, TRUE)
    rp = np.arange(60) // 10  # 6 reference points

    def no_nets(*_):
        raise AssertionError("no net may be trained on 6 reference points")

    hyb = fit_hybrid(f, t, rp, "root", next(iter(PRESETS.values())), learned_fit=no_nets)
    assert hyb.choice == "identified" and hyb.residual is None and hyb.learned is None
    np.testing.assert_allclose(hyb.predict(f[:5]), hyb.identified.predict(f[:5]))
