"""``sim-dataset``: a tiny run end to end, and one clear line with a non-zero exit on bad input."""

from __future__ import annotations

import json

import pytest

from calibrationless.dataset import load_folder
from sim_devices.instance import RobotInstance
from tools.sim_dataset import main


def test_tiny_run(tmp_path, capsys) -> None:
    out = tmp_path / "ds"
    rc = main(["--samples", "4", "--rps", "2", "--seed", "3", "--instance-seed", "8", "--out", str(out), "--quiet"])
    assert rc == 0
    ds = load_folder(out)
    assert len(ds) == 4 and ds.n_reference_points == 2
    assert ds.meta["instance_seed"] == 8 and ds.meta["renderer"] == "tiny"
    printed = capsys.readouterr().out
    assert "samples" in printed and "rejected" in printed


def test_instance_file_and_rp_file(tmp_path) -> None:
    inst = RobotInstance.sample(21)
    inst.save(tmp_path / "robot.json")
    (tmp_path / "rps.csv").write_text("x_m,y_m,z_m\n-0.40,-0.10,0.05\n")
    out = tmp_path / "ds"
    rc = main(["--samples", "2", "--seed", "1", "--instance", str(tmp_path / "robot.json"),
               "--rp-file", str(tmp_path / "rps.csv"), "--out", str(out), "--quiet"])
    assert rc == 0
    ds = load_folder(out)
    assert RobotInstance.load(out / ds.meta["robot_instance"]["file"]) == inst
    assert ds.n_reference_points == 1
    # the label: the placer's encoders through its nominal model and the profile's base
    assert ds.targets_m[0].tolist() == pytest.approx([-0.40, -0.10, 0.05], abs=1e-9)


def _bad(tmp_path, capsys, *extra: str) -> str:
    args = ["--samples", "4", "--rps", "2", "--out", str(tmp_path / "bad"), "--quiet", *extra]
    rc = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0
    assert len(err) == 1 and err[0].startswith("sim-dataset: error:"), err
    return err[0]


def test_pose_range_outside_joint_limits(tmp_path, capsys) -> None:
    line = _bad(tmp_path, capsys, "--torso-pitch", "-40", "10")
    assert "torso_pitch" in line and "limits" in line


def test_workspace_outside_the_block_workspace(tmp_path, capsys) -> None:
    line = _bad(tmp_path, capsys, "--workspace", "-0.9", "-0.3", "0.0", "-0.3", "0.1", "0.2")
    assert "workspace" in line


def test_reference_point_outside_the_workspace(tmp_path, capsys) -> None:
    (tmp_path / "rps.csv").write_text("x_m,y_m,z_m\n-0.40,-0.10,0.05\n0.5,0.0,0.1\n")
    line = _bad(tmp_path, capsys, "--rp-file", str(tmp_path / "rps.csv"))
    assert "reference point 1" in line and "outside the workspace" in line


def test_malformed_reference_point_file(tmp_path, capsys) -> None:
    (tmp_path / "rps.csv").write_text("x_m,y_m,z_m\n-0.40,abc,0.05\n")
    line = _bad(tmp_path, capsys, "--rp-file", str(tmp_path / "rps.csv"))
    assert "rps.csv:2" in line


def test_missing_instance_file(tmp_path, capsys) -> None:
    line = _bad(tmp_path, capsys, "--instance", str(tmp_path / "nope.json"))
    assert "nope.json" in line and "not found" in line


def test_malformed_instance_file(tmp_path, capsys) -> None:
    data = RobotInstance.sample(2).to_dict()
    data["cameras"]["left"]["fx_px"] = "wide"
    (tmp_path / "robot.json").write_text(json.dumps(data))
    line = _bad(tmp_path, capsys, "--instance", str(tmp_path / "robot.json"))
    assert "robot.json" in line and "fx_px" in line
    (tmp_path / "broken.json").write_text("{not json")
    line = _bad(tmp_path, capsys, "--instance", str(tmp_path / "broken.json"))
    assert "broken.json" in line and "JSON" in line


def test_output_folder_that_holds_samples_is_not_overwritten(tmp_path, capsys) -> None:
    out = tmp_path / "bad"
    out.mkdir()
    (out / "samples.csv").write_text("sample_id\n0\n")
    line = _bad(tmp_path, capsys)
    assert "already holds samples" in line
    assert (out / "samples.csv").read_text() == "sample_id\n0\n"


def test_registration_file(tmp_path, capsys) -> None:
    import json

    import numpy as np

    from drivers import description as kin

    base = kin.NOMINAL_LAYOUT.root_T_katana_base() @ kin.translation(0.01, 0.0, 0.0)
    (tmp_path / "reg.json").write_text(json.dumps({"method": "hand-marker", "root_T_placer_base": base.tolist()}))
    (tmp_path / "rps.csv").write_text("x_m,y_m,z_m\n-0.40,-0.10,0.05\n")
    out = tmp_path / "ds"
    rc = main(["--samples", "2", "--seed", "1", "--rp-file", str(tmp_path / "rps.csv"), "--out", str(out), "--quiet",
               "--registration", str(tmp_path / "reg.json")])
    assert rc == 0
    ds = load_folder(out)
    assert ds.meta["registration"]["method"] == "hand-marker"
    p = ds.targets_in("placer")
    np.testing.assert_allclose(p @ base[:3, :3].T + base[:3, 3], ds.targets_m, atol=1e-9)
    (tmp_path / "bad.json").write_text(json.dumps({"method": "guess", "root_T_placer_base": base.tolist()}))
    msg = _bad(tmp_path, capsys, "--registration", str(tmp_path / "bad.json"))
    assert "bad.json: registration method must be one of" in msg
