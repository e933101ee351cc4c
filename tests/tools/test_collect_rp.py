"""``collect-rp``: bad input refused in one line with nothing overwritten; kill -9 then --resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from calibrationless.dataset import load_folder
from tools import collect_rp

ROOT = Path(__file__).resolve().parents[2]


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = collect_rp.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_unknown_device_profile_is_one_line(capsys, tmp_path):
    code, _, err = run_cli(capsys, "--devices", "no-such-robot", "--samples", "5", "--out", str(tmp_path / "d"))
    assert code == 2
    assert err.count("\n") == 1 and "unknown profile 'no-such-robot'" in err
    assert not (tmp_path / "d").exists()


def test_a_missing_profile_file_is_one_line(capsys, tmp_path):
    code, _, err = run_cli(capsys, "--devices", str(tmp_path / "nope.toml"), "--samples", "5",
                           "--out", str(tmp_path / "d"))
    assert code == 2 and err.count("\n") == 1 and "nope.toml" in err


def test_the_old_profile_option_still_works_and_warns(capsys, tmp_path):
    code, _, err = run_cli(capsys, "--profile", str(tmp_path / "nope.toml"), "--samples", "5",
                           "--out", str(tmp_path / "d"))
    warning, error = err.splitlines()
    assert code == 2 and "--profile is deprecated, use --devices" in warning and "nope.toml" in error
    assert "--profile" not in collect_rp.build_parser().format_help()  # hidden


def test_an_unwritable_output_folder_is_one_line(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, _, err = run_cli(capsys, "--devices", "sim", "--samples", "5", "--out", str(blocker / "ds"))
    assert code == 2 and err.count("\n") == 1 and "not writable" in err
    assert blocker.read_text() == "not a folder"


def _foreign_dataset(folder: Path, version: int) -> dict[str, bytes]:
    folder.mkdir(parents=True)
    (folder / "meta.json").write_text(json.dumps({"schema_version": version, "kind": "rp-collection"}))
    (folder / "samples.csv").write_text("sample_id,rp_id\n0,0\n")
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@pytest.mark.parametrize("resume", [False, True])
def test_a_dataset_of_another_schema_version_is_refused_and_kept(capsys, tmp_path, resume):
    folder = tmp_path / "old"
    before = _foreign_dataset(folder, 99)
    argv = ["--devices", "sim", "--out", str(folder)] + (["--resume"] if resume else ["--samples", "5"])
    code, _, err = run_cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and "schema_version 99" in err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_an_existing_dataset_is_not_overwritten(capsys, tmp_path):
    folder = tmp_path / "ds"
    before = _foreign_dataset(folder, 1)
    code, _, err = run_cli(capsys, "--devices", "sim", "--samples", "5", "--out", str(folder))
    assert code == 2 and "already holds samples" in err and "--resume" in err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_resume_needs_a_collection(capsys, tmp_path):
    code, _, err = run_cli(capsys, "--devices", "sim", "--resume", "--out", str(tmp_path / "empty"))
    assert code == 2 and "nothing to resume" in err


@pytest.mark.parametrize("argv, message", [
    (["--samples", "0"], "--samples"),
    (["--samples", "5", "--rps", "9"], "--rps"),
    ([], "--samples is required"),
])
def test_bad_numbers_are_one_line(capsys, tmp_path, argv, message):
    code, _, err = run_cli(capsys, "--devices", "sim", "--out", str(tmp_path / "d"), *argv)
    assert code == 2 and err.count("\n") == 1 and message in err


def test_fault_options_schedule_the_crash_and_the_bus_off_after_calibration():
    f = collect_rp.fault_options(100)
    assert f["can"]["frame_loss"] == 0.05 and f["katana"]["corrupt_byte_rate"] == 0.01
    assert f["cameras"]["drop_rate"] == 0.05
    (crash,) = f["katana"]["crash_at_s"]
    ((bus_off, duration),) = f["can"]["bus_off"]
    assert collect_rp.CALIBRATION_S < crash < bus_off and duration > 0


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        return [r for r in csv.reader(fh)][1:]


def _whole_lines(path: Path) -> list[str]:
    data = path.read_bytes().decode()
    return data[: data.rfind("\n") + 1].splitlines()[1:]


def test_kill_9_then_resume_gives_a_valid_dataset_without_duplicates(tmp_path):
    out = tmp_path / "ds"
    samples = 14
    cmd = [sys.executable, "-m", "tools.collect_rp", "--devices", "sim", "--samples", str(samples), "--rps", "2",
           "--seed", "3", "--instance-seed", "5", "--out", str(out), "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    csv_path = out / "samples.csv"
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and proc.poll() is None:
            if csv_path.is_file() and len(_whole_lines(csv_path)) >= 5:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the collection ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    before = _whole_lines(csv_path)
    assert 5 <= len(before) < samples
    done = subprocess.run(cmd[:3] + ["--resume", "--out", str(out), "--quiet"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "samples" in done.stdout
    after = _whole_lines(csv_path)
    # every whole row stored before the kill is still there, first and unchanged
    assert after[: len(before)] == before
    ds = load_folder(out)
    assert len(ds) == samples
    assert sorted(ds.sample_id.tolist()) == list(range(samples))
    keys = list(zip(ds.rp_id.tolist(), ds.diagnostics["pose_attempt"].tolist(), strict=True))
    assert len(set(keys)) == samples
    assert set(ds.diagnostics["session"].tolist()) == {0.0, 1.0}
    meta = json.loads((out / "meta.json").read_text())
    assert meta["collection"]["status"] == "complete" and meta["counts"]["resumes"] == 1
    assert meta["collect_rp"]["instance_seed"] == 5
    assert (out / "robot_instance.json").is_file()
