"""The stereo part of ``bench drivers`` measures what it says (figures themselves are not checked)."""

from __future__ import annotations

from tools.benchmarks.drivers import bench_stereo, summary_rows


def test_bench_stereo_reports_pairing_without_rendering():
    out = bench_stereo(pairs=40)
    for key in ("stereo_pairing_ms", "stereo_pairing_p99_ms", "stereo_pairing_faults_ms", "stereo_settled_grab_ms"):
        assert out[key] > 0
    assert out["stereo_settled_renders_per_pair"] == 2.0  # one render per eye, none for drained frames
    assert out["stereo_pairing_max_skew_ms"] <= 5.0 and out["stereo_pairing_faults_max_skew_ms"] <= 5.0
    assert out["stereo_faults_too_skewed"] > 0 and out["stereo_faults_sequence_gaps"] > 0
    rows = summary_rows(out)
    assert [r[0] for r in rows] == ["stereo pairing per pair (ms)"]
