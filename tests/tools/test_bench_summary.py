"""``bench all``: goals read from their text, one table over every benchmark, bench.json, failures kept."""

from __future__ import annotations

import argparse
import json
import types

import pytest

from tools.benchmarks import summary


@pytest.mark.parametrize(
    ("goal", "ours", "baseline", "met"),
    [
        ("<= 15", 14.9, None, True),
        ("<= 15 every axis", 15.1, 20.0, False),
        (">= 10", 12.0, None, True),
        ("== 0", 0, None, True),
        ("== 0", 1, None, False),
        ("0", 0, 0, True),
        ("0", 3, 0, False),
        ("<= 5 mm, <= 2.5x oracle", 4.0, 2.0, True),
        ("<= 5 mm, <= 2.5x oracle", 4.0, 1.0, False),
        (">= 4x best", 20.0, 4.0, True),
        (">= 4x best", 12.0, 4.0, False),
        ("Table III", 15.0, 15.9, None),
        ("<= 20", "skipped", None, None),
        ("<= 2.5x oracle", 3.0, None, None),
    ],
)
def test_goal_text(goal, ours, baseline, met):
    assert summary.goal_met(goal, ours, baseline) is met


def _module(name, result, rows, fail=False):
    def add_arguments(p):
        p.add_argument("--level", type=int, default=1)
        p.add_argument("--samples", type=int, default=1000)

    def run(args):
        if fail:
            raise RuntimeError("emulator did not start")
        result["seen_args"] = {"quick": args.quick, "samples": args.samples}
        return dict(result)

    return types.SimpleNamespace(NAME=name, HELP="", add_arguments=add_arguments, run=run,
                                 summary_rows=lambda r: rows)


def test_one_table_and_bench_json(tmp_path, capsys):
    mods = {
        "learning": _module("learning", {"runtime_us_per_estimate": 5.0}, [
            ("runtime per estimate (us)", 5.0, "-", "<= 20"),
            ("paper recipe random MAE x (mm)", 16.0, 15.9, "Table III"),
        ]),
        "collect": _module("collect", {"accepted_samples_per_s": 8.0}, [
            ("accepted samples / s", 8.0, 10.0, ">= 10"),
        ]),
        "reach": _module("reach", {}, [], fail=True),
    }
    args = argparse.Namespace(out=tmp_path, quick=True)
    rc = summary.run_all(args, mods)
    text = capsys.readouterr().out
    assert rc == 1  # the failing benchmark is reported, the others still ran
    for fig in ("runtime per estimate (us) vs triangulation", "paper recipe random MAE x", "accepted samples / s",
                "reach benchmark", "triangulation per estimate"):
        assert fig in text
    assert "PASS" in text and "FAIL" in text
    data = json.loads((tmp_path / "bench.json").read_text())
    rows = {r["figure"]: r for r in data["table"]}
    runtime = rows["runtime per estimate (us) vs triangulation"]
    assert runtime["met"] is True and runtime["baseline"] > 0  # the triangulation latency was measured
    assert rows["accepted samples / s"]["met"] is False
    assert rows["accepted samples / s"]["ratio"] == pytest.approx(0.8)
    assert rows["paper recipe random MAE x (mm)"]["met"] is None
    assert "reach" in data["errors"]
    assert (tmp_path / "learning.json").is_file() and (tmp_path / "collect.json").is_file()
    # --quick reaches the modules, and the lighter quick settings are applied where the option exists
    assert data["results"]["collect"]["seen_args"] == {"quick": True, "samples": summary.QUICK["collect"]["samples"]}
    assert set(data["seconds"]) == set(mods)
