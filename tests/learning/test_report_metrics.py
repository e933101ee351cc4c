"""Metrics by hand, and the report folder: Table III beside the paper, Fig. 4, 5 and 7 as PNGs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calibrationless.evaluate import (
    PAPER_TABLE_III_MM,
    ExperimentResult,
    coverage,
    euclidean_mm,
    mae_mm,
    rp_overlap,
)
from calibrationless.figures import location_order
from calibrationless.report import write_metrics, write_report

PNG = b"\x89PNG\r\n\x1a\n"


def test_report_metrics_by_hand():
    truth = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    pred = truth + np.array([[0.003, -0.004, 0.0], [0.0, 0.0, -0.012]])
    assert mae_mm(pred, truth) == pytest.approx({"x": 1.5, "y": 2.0, "z": 6.0})
    assert euclidean_mm(pred, truth) == pytest.approx((5.0 + 12.0) / 2)
    std = np.array([[0.004, 0.003, 0.001], [0.001, 0.001, 0.007]])
    cov = coverage(pred, std, truth)
    assert cov["1sigma"] == {"x": 1.0, "y": 0.5, "z": 0.5}
    assert cov["2sigma"] == {"x": 1.0, "y": 1.0, "z": 1.0}
    assert rp_overlap(np.array([1, 2, 3]), np.array([3, 3, 4, 5])) == 0.5


def test_report_location_order_groups_reference_points():
    t = np.array([[0.2, 0.0, 0.0], [0.1, 0.5, 0.0], [0.2, 0.0, 0.0], [0.1, 0.4, 0.0]])
    assert location_order(t).tolist() == [3, 1, 0, 2]


def _result(label, split, rng, n=60, members=1):
    truth = rng.uniform(-0.3, 0.3, size=(n, 3))
    pred = truth + rng.normal(0, 0.01, size=(n, 3))
    std = np.full((n, 3), 0.01) if members > 1 else None
    per_run = [mae_mm(pred + rng.normal(0, 0.001, size=pred.shape), truth) for _ in range(3)]
    cov = [coverage(pred, std, truth)] if std is not None else []
    return ExperimentResult(label=label, recipe=label, split=split, seeds=[0], runs=3, n_train=240, n_test=n,
                            per_run_mae_mm=per_run, per_run_euclidean_mm=[euclidean_mm(pred, truth)] * 3,
                            train_seconds=1.0, per_run_coverage=cov, rp_overlap=1.0 if split == "random" else 0.0,
                            truth_m=truth, pred_m=pred, std_m=std)


def test_report_folder(tmp_path):
    rng = np.random.default_rng(0)
    results = [_result("paper", "random", rng), _result("paper", "rp", rng),
               _result("best (ens)", "random", rng, members=5), _result("best (ens)", "rp", rng, members=5)]
    sweep = {"axis": "x", "sizes": [1, 2, 3], "runs": 2, "epochs": 10, "split": "random", "mean_mm": [30.0, 20.0, 25.0],
             "min_mm": [28.0, 18.0, 20.0], "max_mm": [33.0, 22.0, 31.0]}
    reach = {"labels": {"kind": "distance", "centre_m": [0.8, 0.0, 0.0], "radius_m": 0.6}, "runs": 2,
             "split": "random", "n_train": 100, "n_test": 25, "positive_rate_test": 0.6,
             "accuracy": 0.9, "accuracy_min": 0.88, "accuracy_max": 0.92, "precision": 0.91, "precision_min": 0.9,
             "precision_max": 0.92, "recall": 0.93, "recall_min": 0.9, "recall_max": 0.96,
             "combined": {"accuracy": 0.9, "precision": 0.91, "recall": 0.95}}
    path = write_report(tmp_path, results, sweep=sweep, reach=reach, notes=["a note"])
    text = path.read_text()
    for needle in ("Table III", f"| {PAPER_TABLE_III_MM['x']} |", "paper, rp split", "best (ens), random split",
                   "Uncertainty calibration", "Fig. 4", "Fig. 5", "Fig. 7", "Reachability classifier",
                   "closer than 0.60 m to (0.800, 0.000, 0.000) m", "- a note", "20.0 mm with 2 hidden units"):
        assert needle in text, needle
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == sorted(["fig4_hidden_sweep.png"] + [f"fig{k}_{s}_{sp}.png" for k in (5, 7)
                                                       for s in ("paper", "best-ens") for sp in ("random", "rp")])
    for name in pngs:
        assert (tmp_path / name).read_bytes()[:8] == PNG
        assert f"({name})" in text
    # the table row carries the mean over runs and its range
    m = results[0].metrics()
    assert f"{m['mae_mm']['x']:.1f} ({m['mae_mm_min']['x']:.1f}–{m['mae_mm_max']['x']:.1f})" in text


def test_report_metrics_json_is_strict(tmp_path):
    path = write_metrics(tmp_path / "m.json", {"a": math.nan, "b": np.float64(2.5), "c": [np.int64(3)],
                                               "_private": object()})
    assert json.loads(path.read_text()) == {"a": None, "b": 2.5, "c": [3]}


def test_report_without_matplotlib_still_writes_the_tables(tmp_path, monkeypatch):
    import calibrationless.report as report

    monkeypatch.setattr(report, "have_matplotlib", lambda: False)
    path = write_report(tmp_path, [_result("paper", "random", np.random.default_rng(1))])
    text = path.read_text()
    assert "Table III" in text and "'plots' extra" in text
    assert not list(tmp_path.glob("*.png"))
