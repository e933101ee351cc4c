"""train-localiser, evaluate-localiser and the demo entry, end to end on small data, and their
one-line refusals of bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from runtime_fixtures import synthetic_dataset

from calibrationless.dataset.format import write_dataset
from calibrationless.runtime import Localiser

ROOT = Path(__file__).resolve().parents[2]
REQUIRED = ("recipe", "split", "seed", "runs", "n_train", "n_test", "mae_mm", "mae_mm_min", "mae_mm_max",
            "euclidean_mm", "train_seconds")


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "synthetic"
    ds = synthetic_dataset(n=200, n_rp=20, seed=2, reachable_centre=(0.35, -0.15, -0.70))
    ds.diagnostics = {"stereo_skew_s": np.zeros(len(ds))}
    write_dataset(path, ds, {"frame": "root", "source": "synthetic", "instance_seed": 5,
                             "robot_instance": {"joint_offsets_deg": {"neck_pitch": 1.2}}})
    return path


def _run(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, env={"PATH": "/usr/bin:/bin", "LOGLEVEL": "WARNING"})


def _main(module, argv) -> int:
    import importlib

    return importlib.import_module(module).main([str(a) for a in argv])


def test_cli_train_and_evaluate_paper_recipe(folder, tmp_path, capsys):
    out = tmp_path / "paper"
    rc = _main("tools.train_localiser", [folder, "--recipe", "paper", "--runs", "2", "--epochs", "5", "--seed", "3",
                                         "--out", out, "--onnx", "--reach-labels", "column"])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    for key in REQUIRED:
        assert key in m, key
    assert m["recipe"] == "paper" and m["split"] == "random" and m["seed"] == 3 and m["runs"] == 2
    assert m["n_train"] == 160 and m["n_test"] == 40
    assert len(m["per_run_mae_mm"]) == 2
    for a in "xyz":
        assert m["mae_mm_min"][a] <= m["mae_mm"][a] <= m["mae_mm_max"][a]
    assert m["scaling"] == "paper"  # a folder without recorded limits: the paper's Table I
    # a single network gets a calibrated sigma too (a constant per axis, from RP folds of the training set)
    assert m["saved_model_test"]["coverage_of"] == "calibrated sigma"
    assert m["reachability"]["labels"] == {"kind": "dataset_column", "column": "reachable"}
    for name in ("model.json", "model.onnx", "reachability.json", "report.md", "fig5_paper_random.png",
                 "fig7_paper_random.png"):
        assert (out / name).is_file(), name
    loc = Localiser.load(out / "model.json")
    assert loc.is_calibrated and loc.model.calibration.fitted_on["folds"] == 5
    assert loc.meta["split"] == {"kind": "random", "seed": 3, "test_fraction": 0.2}
    assert loc.meta["robot"]["instance_seed"] == 5 and len(loc.meta["robot"]["instance_fingerprint"]) == 16
    assert "paper, random split" in capsys.readouterr().out

    ev = tmp_path / "eval"
    assert _main("tools.evaluate_localiser", [out / "model.json", folder, "--out", ev, "--subset", "test"]) == 0
    e = json.loads((ev / "metrics.json").read_text())
    assert e["n"] == 40 and e["n_extrapolated"] == 0 and e["data_is_training_data"] is False
    # the test subset evaluated again reproduces the training command's figure for the saved run
    assert any(math.isclose(e["mae_mm"]["x"], r["x"], rel_tol=1e-9) for r in m["per_run_mae_mm"])
    assert (ev / "predictions.csv").read_text().count("\n") == 41
    assert (ev / "report.md").is_file()


def test_cli_best_recipe_is_an_ensemble_with_coverage(folder, tmp_path):
    out = tmp_path / "best"
    rc = _main("tools.train_localiser", [folder, "--split", "rp", "--epochs", "10", "--out", out, "--no-report"])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["split"] == "rp" and m["test_rp_seen_in_training"] == 0.0
    assert m["saved_members"] > 1
    for key in ("coverage_1sigma", "coverage_2sigma"):
        assert set(m[key]) == {"x", "y", "z"} and all(0.0 <= v <= 1.0 for v in m[key].values())
    assert not (out / "report.md").exists()


def test_cli_evaluate_flags_extrapolated_rows(folder, tmp_path):
    out = tmp_path / "m"
    assert _main("tools.train_localiser", [folder, "--recipe", "paper", "--epochs", "2", "--out", out,
                                           "--no-report"]) == 0
    from calibrationless.dataset import load_folder

    ds = load_folder(folder)
    ds.features[:5, 0] = 700.0  # beyond the 640 px image width
    shifted = tmp_path / "shifted"
    write_dataset(shifted, ds, {"frame": "root"})
    ev = tmp_path / "ev"
    assert _main("tools.evaluate_localiser", [out / "model.json", shifted, "--out", ev, "--no-report"]) == 0
    e = json.loads((ev / "metrics.json").read_text())
    assert e["n_extrapolated"] == 5
    rows = (ev / "predictions.csv").read_text().splitlines()
    assert rows[0].endswith("extrapolated")
    assert [r.rsplit(",", 1)[1] for r in rows[1:7]] == ["1"] * 5 + ["0"]


def test_cli_original_csv(original_csv, tmp_path):
    out = tmp_path / "orig"
    rc = _main("tools.train_localiser", [original_csv, "--recipe", "paper", "--epochs", "3", "--out", out])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_train"] == 830 and m["n_test"] == 207 and m["scaling"] == "authors"
    assert m["test_rp_seen_in_training"] > 0.9
    report = (out / "report.md").read_text()
    assert "| Average error X | 15.9 |" in report and "Split leakage" in report


BAD_ROWS = {
    "malformed": ("1,2,abc" + ",1" * 21, r":2: column 2 is not a number \('abc'\)"),
    "columns": (",".join(["1"] * 23), r":2: 23 columns, the original layout has 24"),
    "nan": (",".join(["1"] * 10 + ["nan"] + ["1"] * 13), r":2: column 10 is not finite"),
    "inf": (",".join(["1"] * 23 + ["inf"]), r":2: column 23 is not finite"),
}


@pytest.mark.parametrize("kind", sorted(BAD_ROWS))
def test_cli_bad_csv_is_one_line_and_nonzero(tmp_path, kind):
    import re

    row, pattern = BAD_ROWS[kind]
    path = tmp_path / f"{kind}.csv"
    path.write_text(",".join(["1"] * 24) + "\n" + row + "\n")
    res = _run("tools.train_localiser", path, "--out", tmp_path / "o")
    assert res.returncode != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert str(path) in lines[0] and re.search(pattern, lines[0]), lines[0]


def test_cli_missing_inputs_are_one_line(tmp_path):
    res = _run("tools.train_localiser", tmp_path / "absent.csv", "--out", tmp_path / "o")
    assert res.returncode != 0
    assert res.stderr.strip().splitlines() == [f"train-localiser: {tmp_path / 'absent.csv'}: missing file or folder"]
    res = _run("tools.evaluate_localiser", tmp_path / "absent.json", tmp_path, "--out", tmp_path / "o")
    assert res.returncode != 0
    assert res.stderr.strip().splitlines() == [f"evaluate-localiser: {tmp_path / 'absent.json'}: missing file"]


def test_cli_tampered_model_is_one_line(folder, tmp_path):
    out = tmp_path / "m"
    assert _main("tools.train_localiser", [folder, "--recipe", "paper", "--epochs", "1", "--out", out,
                                           "--no-report"]) == 0
    path = out / "model.json"
    path.write_text(path.read_text().replace('"version": 1', '"version": 7'))
    res = _run("tools.evaluate_localiser", path, folder, "--out", tmp_path / "e")
    assert res.returncode != 0
    assert res.stderr.strip().splitlines() == [
        f"evaluate-localiser: {path}: model file version 7, this toolkit reads version 1"
    ]


def test_cli_bad_arguments_are_one_line(folder, tmp_path):
    res = _run("tools.train_localiser", folder, "--recipe", "nonsense", "--out", tmp_path / "o")
    assert res.returncode != 0
    assert res.stderr.strip().splitlines() == [
        "train-localiser: unknown recipe 'nonsense' (known: best, " + res.stderr.split("(known: best, ")[1].strip()
    ]
    res = _run("tools.train_localiser", folder, "--scaling", "meta", "--out", tmp_path / "o")
    assert res.returncode != 0 and "records no scaling limits" in res.stderr


def test_cli_demo_bad_argument_is_one_line(tmp_path):
    res = _run("tools.demo", "--out", tmp_path / "demo", "--reach-centre", "1,2")
    assert res.returncode != 0
    assert res.stderr.strip().splitlines() == ["demo: --reach-centre must be three numbers X,Y,Z in metres, got '1,2'"]


def test_cli_keep_ensemble_merges_the_runs(folder, tmp_path):
    out = tmp_path / "ens"
    assert _main("tools.train_localiser", [folder, "--recipe", "paper", "--runs", "3", "--epochs", "2",
                                           "--keep", "ensemble", "--out", out, "--no-report"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["saved_members"] == 3
    assert "coverage_1sigma" in m["saved_model_test"]
    loc = Localiser.load(out / "model.json")
    assert loc.is_ensemble and loc.n_members == 3


def test_cli_resume_continues_a_model_with_new_data(folder, tmp_path, capsys):
    first = tmp_path / "first"
    assert _main("tools.train_localiser", [folder, "--recipe", "mlp-adam", "--epochs", "20", "--out", first,
                                           "--no-report", "--calibration-folds", "0"]) == 0
    again = tmp_path / "again"
    assert _main("tools.train_localiser", ["--resume", first / "model.json", folder, "--epochs", "20",
                                           "--out", again, "--no-report", "--calibration-folds", "3"]) == 0
    loc = Localiser.load(again / "model.json")
    assert loc.recipe["name"] == "mlp-adam" and loc.is_calibrated
    assert loc.meta["resumed_from"]["model_file"] == str(first / "model.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert _main("tools.train_localiser", ["--resume", bad, folder, "--out", tmp_path / "x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0]
