"""Extrapolation said out loud: rows outside the scaling limits, by how much, and what fits."""

from __future__ import annotations

import logging

import numpy as np

from calibrationless.dataset import Dataset
from calibrationless.extrapolation import extrapolation_report
from calibrationless.features import AUTHORS_SCRIPT, FEATURE_NAMES, PAPER_TABLE_I, PRESETS
from tools.train_localiser import report_extrapolation


def _features(n: int = 50) -> np.ndarray:
    """Rows inside both presets' limits."""
    lo = np.maximum(AUTHORS_SCRIPT.feature_min, PAPER_TABLE_I.feature_min)
    hi = np.minimum(AUTHORS_SCRIPT.feature_max, PAPER_TABLE_I.feature_max)
    return lo + (hi - lo) * np.random.default_rng(0).uniform(0.05, 0.95, (n, len(lo)))


def test_counts_rows_and_features_outside_and_recommends_the_preset_that_fits():
    f = _features()
    f[:7, FEATURE_NAMES.index("neck_pitch_deg")] = -35.0  # inside 'authors' (-40..10), 10 deg past 'paper' (-25..25)
    rep = extrapolation_report(PAPER_TABLE_I, f, PRESETS.items())
    assert rep.n_rows == 50 and rep.n_outside == 7 and [e.name for e in rep.features] == ["neck_pitch_deg"]
    neck = rep.features[0]
    assert neck.n_rows == 7 and abs(neck.max_excess - 10.0) < 1e-9 and abs(neck.max_excess_of_span - 0.2) < 1e-9
    assert rep.recommended == "authors" and rep.recommended_outside == 0
    text = rep.lines("samples")
    assert text[0].startswith(f"{rep.n_outside} of 50 samples") and "neck_pitch_deg" in text[0]
    assert text[1] == "--scaling authors fits better: 0 of 50 samples outside"


def test_nothing_said_when_everything_is_inside():
    rep = extrapolation_report(AUTHORS_SCRIPT, _features(), PRESETS.items())
    assert rep.n_outside == 0 and rep.lines() == [] and rep.recommended is None


def test_training_warns_on_the_console(caplog):
    f = _features(20)
    f[:3, FEATURE_NAMES.index("eyes_version_deg")] = 24.0  # past 'paper' (-15..15), inside 'authors'
    n = len(f)
    ds = Dataset(f, np.zeros((n, 3)), np.arange(n), np.arange(n), np.full(n, np.nan), np.full(n, np.nan))
    with caplog.at_level(logging.WARNING):
        out = report_extrapolation(ds, PAPER_TABLE_I)
    assert out["n_outside"] == 3 and out["recommended"] == "authors"
    assert any("outside the 'paper' scaling limits" in r.message for r in caplog.records)
