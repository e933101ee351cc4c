"""Shards on a local Ray instance: the merged dataset is byte for byte the serial one, also when a shard's worker
is killed half way (rerun once, its samples not duplicated); Ray is shut down after each command."""

from __future__ import annotations

from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from calibrationless.dataset import load_folder  # noqa: E402
from tools import sim_dataset  # noqa: E402

ARGS = ["--samples", "4", "--rps", "2", "--seed", "6", "--instance-seeds", "2,5", "--shards-per-instance", "2",
        "--quiet"]
FILES = ("samples.csv", "truth.csv", "meta.json", "instances/instance-2.json", "instances/instance-5.json")


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("serial") / "ds"
    assert sim_dataset.main([*ARGS, "--out", str(out)]) == 0
    return out


def _same(a: Path, b: Path) -> None:
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def _printed(out: str, key: str) -> str:
    return next(line.split(None, 1)[1] for line in out.splitlines() if line.startswith(key))


def test_two_workers_give_the_serial_bytes(serial, tmp_path, capsys) -> None:
    capsys.readouterr()
    out = tmp_path / "ray2"
    assert sim_dataset.main([*ARGS, "--workers", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "local Ray instance (2 CPUs" in _printed(printed, "executor")
    assert _printed(printed, "shards_rerun").strip() == "0"
    assert not ray.is_initialized()  # the command shuts down the instance it started
    _same(serial, out)
    assert len(load_folder(out)) == 8


def test_a_killed_worker_is_rerun_without_duplicating_samples(serial, tmp_path, capsys, monkeypatch) -> None:
    capsys.readouterr()
    monkeypatch.setenv(sim_dataset.KILL_ENV, "1,2")  # these shards' first attempts end their worker half way
    out = tmp_path / "killed"
    assert sim_dataset.main([*ARGS, "--workers", "2", "--out", str(out)]) == 0
    assert _printed(capsys.readouterr().out, "shards_rerun").strip() == "2"
    assert not ray.is_initialized()
    _same(serial, out)
    ds = load_folder(out)
    assert ds.sample_id.tolist() == list(range(8)) and ds.diagnostics["shard"].tolist() == [0, 0, 1, 1, 2, 2, 3, 3]


def test_a_shard_that_keeps_dying_fails_the_run_in_one_line(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv(sim_dataset.KILL_ENV, "0")
    out = tmp_path / "noretry"
    assert sim_dataset.main([*ARGS, "--workers", "2", "--shard-retries", "0", "--out", str(out)]) == 2
    # (Ray's own lines about the dead worker may come before it)
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("sim-dataset")]
    assert len(err) == 1 and err[0].startswith("sim-dataset: error: shard-00000 (instance 2):"), err
    assert not (out / "samples.csv").exists()
    assert not ray.is_initialized()
