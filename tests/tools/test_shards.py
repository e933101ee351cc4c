"""Datasets across many robot instances, without Ray: the shard plan, the merge, a serial run, a resumed run, the
readers and ``train-localiser`` on a merged folder, and the one-line refusals (Ray asked for but not installed)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from calibrationless.dataset import DatasetError, DatasetWriter, load_folder
from calibrationless.dataset.merge import DatasetPart, merge_parts
from calibrationless.features import FEATURE_NAMES, TARGET_NAMES
from sim_devices.instance import RobotInstance
from tools import sim_dataset
from tools.sampling import SamplerConfig, SamplerError
from tools.sharding import (
    SerialExecutor,
    draw_instance_seeds,
    executors,
    parse_seed_spec,
    plan_shards,
    run_sharded,
    shard_seed,
)
from tools.sharding.job import PARTS_DIR

TINY = ["--samples", "2", "--rps", "1", "--seed", "4", "--quiet"]


def test_seed_spec_ranges_and_refusals() -> None:
    assert parse_seed_spec("0-3") == (0, 1, 2, 3)
    assert parse_seed_spec("1,5,7-9") == (1, 5, 7, 8, 9)
    for bad, words in (("3-1", "empty"), ("a", "not a seed"), ("1,1", "more than once"), ("-2", "not a seed")):
        with pytest.raises(SamplerError, match=words):
            parse_seed_spec(bad)


def test_drawn_instance_seeds_are_distinct_and_follow_the_seed() -> None:
    a = draw_instance_seeds(50, seed=3)
    assert len(set(a)) == 50 and a == draw_instance_seeds(50, seed=3)
    assert a != draw_instance_seeds(50, seed=4)
    assert draw_instance_seeds(5, seed=3) == a[:5]


def test_plan_shares_samples_and_reference_points_and_seeds_each_shard() -> None:
    shards = plan_shards(SamplerConfig(samples=10, rps=3, seed=2), (7, 9), shards_per_instance=2)
    assert [(s.index, s.instance_seed, s.part) for s in shards] == [(0, 7, 0), (1, 7, 1), (2, 9, 0), (3, 9, 1)]
    assert [(s.config.samples, s.config.rps) for s in shards] == [(5, 2), (5, 1)] * 2
    assert [s.config.seed for s in shards] == [shard_seed(2, i, p) for i, p in ((7, 0), (7, 1), (9, 0), (9, 1))]
    assert len({s.seed for s in shards}) == 4
    with pytest.raises(SamplerError, match="cannot be shared out"):
        plan_shards(SamplerConfig(samples=10, rps=1), (7,), shards_per_instance=2)
    points = ((-0.40, -0.10, 0.05), (-0.38, -0.05, 0.04), (-0.42, 0.0, 0.06))
    split = plan_shards(SamplerConfig(samples=3, rps=3, reference_points_m=points), (1,), shards_per_instance=2)
    assert [s.config.reference_points_m for s in split] == [points[:2], points[2:]]


def _part(folder: Path, rows: int, rp_ids: list[int], offset: float) -> DatasetPart:
    with DatasetWriter.create(folder, {"source": "test"}, extra_columns=("attempts",)) as w:
        for i in range(rows):
            row = {"rp_id": rp_ids[i], "t_s": 0.1 * i, "reachable": None, "attempts": 1}
            row.update({n: offset + i + k / 7 for k, n in enumerate(FEATURE_NAMES)})
            row.update({n: offset - i / 3 for n in TARGET_NAMES})
            w.append(row)
    (folder / "truth.csv").write_text("x_m,y_m,z_m\n" + "".join(f"{offset + i},0,0\n" for i in range(rows)))
    return DatasetPart(folder, {"instance_seed": int(offset), "shard": int(offset) // 10})


def test_merge_copies_rows_whole_renumbers_ids_and_adds_the_columns(tmp_path) -> None:
    a = _part(tmp_path / "a", 3, [0, 0, 1], 10.0)
    b = _part(tmp_path / "b", 2, [0, 2], 20.0)
    merged = merge_parts([a, b], tmp_path / "out", {"source": "merged"}, row_files=("truth.csv",))
    assert [(m.sample_lo, m.sample_hi, m.rp_lo, m.rp_hi) for m in merged] == [(0, 3, 0, 2), (3, 5, 2, 5)]
    ds = load_folder(tmp_path / "out")
    assert ds.sample_id.tolist() == [0, 1, 2, 3, 4]
    assert ds.rp_id.tolist() == [0, 0, 1, 2, 4]
    assert ds.diagnostics["instance_seed"].tolist() == [10, 10, 10, 20, 20]
    assert ds.diagnostics["shard"].tolist() == [1, 1, 1, 2, 2]
    parts = [load_folder(tmp_path / p) for p in "ab"]
    assert ds.features.tolist() == [*parts[0].features.tolist(), *parts[1].features.tolist()]
    truth = (tmp_path / "out" / "truth.csv").read_text().splitlines()
    assert truth == ["x_m,y_m,z_m", "10.0,0,0", "11.0,0,0", "12.0,0,0", "20.0,0,0", "21.0,0,0"]
    meta = json.loads((tmp_path / "out" / "meta.json").read_text())
    assert meta["source"] == "merged" and meta["columns"][-2:] == ["instance_seed", "shard"]


def test_merge_refuses_parts_that_do_not_fit_and_leaves_no_dataset(tmp_path) -> None:
    a = _part(tmp_path / "a", 3, [0, 0, 1], 10.0)
    b = _part(tmp_path / "b", 2, [0, 1], 20.0)
    (tmp_path / "b" / "truth.csv").write_text("x_m,y_m,z_m\n20,0,0\n")
    with pytest.raises(DatasetError, match=r"b/truth.csv: 1 rows for 2 samples"):
        merge_parts([a, b], tmp_path / "out", {}, row_files=("truth.csv",))
    assert not (tmp_path / "out" / "samples.csv").exists()
    c = tmp_path / "c"
    with DatasetWriter.create(c, {}, extra_columns=("other",)) as w:
        w.append({"rp_id": 0, **{n: 1.0 for n in (*FEATURE_NAMES, *TARGET_NAMES)}})
    with pytest.raises(DatasetError, match=r"c/samples.csv:1: header differs"):
        merge_parts([a, DatasetPart(c, {"instance_seed": 1, "shard": 2})], tmp_path / "out2", {})


def test_train_localiser_reads_a_merged_folder(tmp_path) -> None:
    from tools import train_localiser

    parts = []
    for k in range(2):
        folder = tmp_path / f"p{k}"
        part = _part(folder, 30, [i % 10 for i in range(30)], 10.0 * (k + 1))
        parts.append(part)
    merge_parts(parts, tmp_path / "merged", {"source": "merged", "frame": "root"}, row_files=("truth.csv",))
    out = tmp_path / "model"
    rc = train_localiser.main([str(tmp_path / "merged"), "--recipe", "paper", "--split", "rp", "--runs", "1",
                               "--epochs", "2", "--seed", "1", "--calibration-folds", "0", "--out", str(out)])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_train"] + m["n_test"] == 60 and m["split"] == "rp"


def _render(tmp_path: Path, name: str, *extra: str) -> Path:
    out = tmp_path / name
    assert sim_dataset.main([*TINY, "--instance-seeds", "3,8", "--out", str(out), *extra]) == 0
    return out


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    return _render(tmp_path_factory.mktemp("serial"), "ds")


def test_serial_run_records_the_instance_of_every_sample(serial) -> None:
    ds = load_folder(serial)
    assert len(ds) == 4 and ds.n_reference_points == 2
    assert ds.diagnostics["instance_seed"].tolist() == [3, 3, 8, 8]
    assert ds.diagnostics["shard"].tolist() == [0, 0, 1, 1]
    assert ds.meta["instance_seeds"] == [3, 8] and ds.meta["samples_per_instance"] == 2
    assert [s["instance_seed"] for s in ds.meta["shards"]] == [3, 8]
    assert "instance_seed" not in ds.meta and "robot_instance" not in ds.meta  # many robots: per sample
    for seed in (3, 8):
        assert RobotInstance.load(serial / ds.meta["robot_instances"]["files"][str(seed)]) == RobotInstance.sample(seed)
    truth = np.loadtxt(serial / "truth.csv", delimiter=",", skiprows=1, ndmin=2)
    assert truth.shape == (4, 3)
    assert not (serial / PARTS_DIR).exists()
    # no timing in the merged files: the same seeds give the same bytes
    assert "render_ms_mean" not in json.dumps(ds.meta) and "elapsed" not in json.dumps(ds.meta)


def test_shard_of_one_instance_is_that_instance_rendered_alone(serial, tmp_path) -> None:
    one = tmp_path / "one"
    seed = shard_seed(4, 8, 0)
    assert sim_dataset.main(["--samples", "2", "--rps", "1", "--seed", str(seed), "--instance-seed", "8",
                             "--out", str(one), "--quiet"]) == 0
    alone, merged = load_folder(one), load_folder(serial)
    assert alone.features.tolist() == merged.features[2:].tolist()
    assert alone.targets_m.tolist() == merged.targets_m[2:].tolist()


class _DiesAfterOne(SerialExecutor):
    """A run that ends (as a killed command would) after its first shard is in place."""

    def run(self, shards, job, kill_first_attempt=()):
        yield from list(super().run(shards[:1], job))
        raise KeyboardInterrupt


def test_a_rerun_command_keeps_finished_shards_and_gives_the_same_bytes(serial, tmp_path) -> None:
    config = SamplerConfig(samples=2, rps=1, seed=4)
    out = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        run_sharded(config, (3, 8), out, _DiesAfterOne(), progress=False)
    assert (out / PARTS_DIR / "shard-00000").is_dir() and not (out / "samples.csv").exists()
    report = run_sharded(config, (3, 8), out, SerialExecutor(), progress=False)
    assert report.shards_reused == 1 and report.samples == 4
    for name in ("samples.csv", "truth.csv", "meta.json", "instances/instance-3.json", "instances/instance-8.json"):
        assert (out / name).read_bytes() == (serial / name).read_bytes(), name
    # parts of other settings are not mixed in
    other = tmp_path / "other"
    with pytest.raises(KeyboardInterrupt):
        run_sharded(config, (3, 8), other, _DiesAfterOne(), progress=False)
    with pytest.raises(SamplerError, match="rendered with other settings"):
        run_sharded(SamplerConfig(samples=2, rps=1, seed=5), (3, 8), other, SerialExecutor(), progress=False)


def test_without_ray_the_shards_run_serially_and_say_so(monkeypatch, tmp_path, caplog) -> None:
    monkeypatch.setattr(executors, "ray_installed", lambda: False)
    ex = executors.make_executor(workers=1)
    assert isinstance(ex, SerialExecutor) and "Ray is not installed" in ex.description
    with caplog.at_level(logging.INFO):
        _render(tmp_path, "noray")
    assert any("serial" in r.getMessage() and "Ray is not installed" in r.getMessage() for r in caplog.records)


def _error(capsys, argv: list[str]) -> str:
    assert sim_dataset.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sim-dataset: error:"), err
    return err[0]


def test_workers_without_ray_is_one_line_naming_the_extra(monkeypatch, tmp_path, capsys) -> None:
    monkeypatch.setattr(executors, "ray_installed", lambda: False)
    line = _error(capsys, [*TINY, "--instances", "2", "--workers", "2", "--out", str(tmp_path / "x")])
    assert "--workers 2 needs Ray" in line and "calibrationless[ray]" in line
    line = _error(capsys, [*TINY, "--instances", "2", "--ray-address", "auto", "--out", str(tmp_path / "x")])
    assert "--ray-address auto needs Ray" in line
    assert not (tmp_path / "x").exists()


def test_bad_many_robot_options_are_one_line(monkeypatch, tmp_path, capsys) -> None:
    out = ["--out", str(tmp_path / "x")]
    assert "need --instance-seeds or --instances" in _error(capsys, [*TINY, "--workers", "2", *out])
    assert "not a seed" in _error(capsys, [*TINY, "--instance-seeds", "1-x", *out])
    assert "instances must be in" in _error(capsys, [*TINY, "--instances", "0", *out])
    assert "cannot be shared out" in _error(capsys, [*TINY, "--instances", "1", "--shards-per-instance", "2", *out])
    monkeypatch.setenv(sim_dataset.KILL_ENV, "0")
    assert "needs Ray workers" in _error(capsys, [*TINY, "--instances", "1", *out])
    monkeypatch.setenv(sim_dataset.KILL_ENV, "zero")
    assert sim_dataset.KILL_ENV in _error(capsys, [*TINY, "--instances", "1", *out])


def test_bench_section_without_ray_says_skipped(monkeypatch, tmp_path, capsys) -> None:
    import argparse

    from tools.benchmarks import data_ray

    parser = argparse.ArgumentParser()
    data_ray.add_arguments(parser)
    args = parser.parse_args(["--ray-instances", "2", "--ray-samples", "2"])
    args.out, args.quick = tmp_path, True
    monkeypatch.setattr(data_ray, "ray_installed", lambda: False)
    result = data_ray.run(args)
    assert "not installed" in result["skipped"] and "skipped" in capsys.readouterr().out
    assert data_ray.summary_rows(result)[0][1] == "skipped"
    rows = data_ray.summary_rows({"speedup_2_workers": 1.9, "identical": True, "shards_rerun": 1,
                                  "kill_test": {"identical_to_serial_rows": True}})
    assert [r[1] for r in rows] == [1.9, 1, 1, 1]
