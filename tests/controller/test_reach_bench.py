"""``bench reach``'s look-again figures from trial records: how often the learned reaches looked again, the
uncertainty at the first look and at commit, and the reach error with and without looking on the same placements."""

from __future__ import annotations

import math

from tools.benchmarks.reach import LOOK_OFF_KIND, look_again_figures, look_again_lines
from tools.reach_demo import TrialRecord


def _rec(index: int, kind: str, mode: str, outcome: str, final_mm: float, radii: list[float],
         fused: float | None, committed: bool = True) -> TrialRecord:
    return TrialRecord(
        index=index, localiser=kind, placement_m=[0.0, 0.0, 0.0], outcome=outcome, message=outcome, duration_s=1.0,
        reach_s=None if fused is None else 0.5, final_mm=final_mm, localiser_mm=final_mm / 2, arm_model_mm=1.0,
        controller_mm=1.0, true_contacts=0, contact_links=[], palm_touched_block=False, table_contacts=0,
        moving=False, tracking_last_s_mm=None, vision={}, tick_ms_median=1.0, tick_ms_p95=1.0,
        vision_tick_ms_median=1.0, guard_ms_median=0.5, look_again=mode, looks=len(radii), look_radius_mm=radii,
        look_sigma_mm=[r / 3 for r in radii], fused_radius_mm=fused,
        fused_sigma_mm=None if fused is None else fused / 3, fused_committed=committed,
        fused_localiser_mm=None if fused is None else final_mm / 4)


def test_look_again_figures_count_the_looks_and_pair_the_modes_by_placement():
    recs = [
        _rec(0, "learned", "sigma", "reached", 6.0, [8.0], 8.0),  # certain at once
        _rec(1, "learned", "sigma", "reached", 7.0, [15.0, 6.0], 5.5),  # looked again, committed
        _rec(2, "learned", "sigma", "uncertain", 300.0, [20.0, 21.0, 22.0], 12.0, committed=False),  # gave up
        _rec(0, LOOK_OFF_KIND, "off", "reached", 6.5, [], None),
        _rec(1, LOOK_OFF_KIND, "off", "reached", 14.0, [], None),
        _rec(2, LOOK_OFF_KIND, "off", "reached", 25.0, [], None),
    ]
    la = look_again_figures(recs, ("sigma", "off"))
    assert la["trials"] == 3 and la["looked_again"] == 2 and la["gave_up"] == 1
    assert math.isclose(la["look_again_rate"], 2 / 3) and math.isclose(la["looks_mean"], 2.0)
    assert la["radius_first_mm_median"] == 15.0 and la["radius_committed_mm_median"] == (8.0 + 5.5) / 2
    assert la["radius_last_fusion_mm_median"] == (5.5 + 12.0) / 2
    assert la["reasons_given_up"] == ["uncertain"]
    assert la["sigma"]["median_final_mm"] == 7.0 and la["off"]["median_final_mm"] == 14.0
    assert la["sigma"]["success_rate_10mm"] == 2 / 3 and la["off"]["success_rate_10mm"] == 1 / 3
    pair = la["paired_looked_again"]
    assert pair["placements"] == 2 and pair["median_final_mm_sigma"] == (7.0 + 300.0) / 2
    assert pair["median_final_mm_off"] == (14.0 + 25.0) / 2
    assert pair["median_fused_localiser_mm_sigma"] == (7.0 + 300.0) / 8
    lines = look_again_lines(la)
    assert "2 of 3 learned reaches looked again" in lines[0] and "1 gave up" in lines[0]


def test_reach_demo_refuses_a_bad_grasp_tolerance_in_one_line(tmp_path, capsys):
    from tools import reach_demo

    rc = reach_demo.main(["--localiser", "geometric-oracle", "--grasp-tolerance-mm", "0", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--grasp-tolerance-mm" in err and err.count("\n") == 0


def test_the_reach_bench_trains_and_calibrates_its_model_on_a_dataset_folder(tmp_path):
    # the bench's own model step (the best recipe, its sigma calibrated over reference-point folds), end to end
    import json

    from calibrationless.dataset.format import write_dataset
    from calibrationless.modelfile import load_localiser
    from tests.learning.runtime_fixtures import synthetic_dataset
    from tools.benchmarks.reach import _model

    ds = synthetic_dataset(n=120, n_rp=12, seed=3)
    data = tmp_path / "sim-train"
    write_dataset(data, ds, {"frame": "root", "source": "synthetic"})
    path, info = _model(tmp_path / "cache", data, seed=0, epochs=2, folds=3)
    model = load_localiser(path)
    assert model.calibration is not None and model.calibration.fitted_on["folds"] == 3
    assert json.loads(path.with_suffix(".info.json").read_text()) == info
