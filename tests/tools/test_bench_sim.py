"""bench sim's scoring pieces: truth beside the dataset, label sources taken exact, the localiser list."""

from __future__ import annotations

import numpy as np
import pytest

from calibrationless.dataset import load_folder
from controller.registration import MarkerObservation, fit_hand_marker, plan_marker_poses, registration_error
from sim_devices.instance import RobotInstance
from tools.benchmarks import sim as bench_sim
from tools.sampling import SamplerConfig, observe_hand_marker, run_sampler

INSTANCE = RobotInstance.sample(4)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench-sim") / "ds"
    run_sampler(SamplerConfig(samples=8, rps=2, seed=3), INSTANCE, out, progress=False)
    return load_folder(out)


def test_label_sources_taken_exact_one_by_one_end_at_the_truth(small):
    truth = bench_sim.truth_of(small)
    none = bench_sim.labels_with_sources_exact(small, INSTANCE, ())
    np.testing.assert_allclose(none, small.targets_m, atol=1e-9)  # nothing exact: the stored labels
    every = bench_sim.labels_with_sources_exact(small, INSTANCE, bench_sim.LABEL_SOURCES)
    np.testing.assert_allclose(every, truth, atol=2e-6)  # all exact: the truth (6-decimal file)
    stats = bench_sim.error_stats_mm(small.targets_m, truth)
    assert 0.0 < stats["median"] <= stats["p95"] <= stats["max"] < 20.0
    for source in bench_sim.LABEL_SOURCES:  # each source on its own moves the labels
        one = bench_sim.labels_with_sources_exact(small, INSTANCE, (source,))
        assert np.max(np.abs(one - small.targets_m)) > 1e-5, source


def test_the_localiser_list_gives_a_reason_where_it_cannot_run(small):
    ctx = bench_sim.InstanceContext(INSTANCE, INSTANCE, small)
    assert set(bench_sim.LOCALISERS) == {"geometric_nominal", "geometric_calibrated", "geometric_oracle"}
    made = bench_sim.LOCALISERS["geometric_calibrated"](ctx)
    if isinstance(made, tuple):
        assert made[0] is None and made[1]
    oracle = bench_sim.LOCALISERS["geometric_oracle"](ctx)
    truth = bench_sim.truth_of(small)
    assert max(bench_sim.mae_mm(oracle.predict(small.features), truth).values()) < 6.0


def test_goals_and_summary_over_instances():
    def inst(seed, learned, s2):
        return {"seed": seed, "localisers": {"learned": {"mae_mm": learned, "session2_mae_mm": s2},
                                             "geometric_calibrated": {"mae_mm": None, "note": "no calibration"}},
                "label_error_mm": {"median": 1.0, "p95": 2.0, "max": 3.0 + seed},
                "registration": {"profile": {"error_mm": 5.0, "error_deg": 1.0}}}

    per = [inst(i, {"x": 1.0 + i, "y": 2.0, "z": 3.0}, {"x": 2.0, "y": 2.0, "z": 3.0}) for i in range(3)]
    out = bench_sim.summarise(per)
    assert out["summary"]["learned"]["mae_mm"] == {"x": 2.0, "y": 2.0, "z": 3.0}
    assert out["summary"]["learned"]["worst_mae_mm"]["x"] == 3.0
    assert out["summary"]["geometric_calibrated"]["mae_mm"] is None
    assert out["label_error_mm"]["max"] == 5.0
    g = bench_sim.goals(out["summary"])
    assert g["learned_le_5mm"] is True and g["le_half_calibrated"] is None and g["session2_le_1p5x"] is True


def test_the_hand_marker_procedure_registers_the_placer_in_the_simulated_workcell(small):
    # a perfect placer-frame localiser stands in for a trained one (its own error is bench sim's figure)
    poses = plan_marker_poses()[:6]
    views, missed = observe_hand_marker(INSTANCE, poses, seed=1, renderer="tiny")
    assert len(views) + missed == len(poses) and len(views) >= 4
    assert all(v.features.shape == (21,) for v in views)
    obs = [MarkerObservation(v.features, v.joints_deg) for v in views]

    class Exact:
        def predict(self, features):
            from calibrationless.geometry import GeometricLocaliser
            from drivers import description as kin

            cams = INSTANCE.true_cameras()
            p = GeometricLocaliser(INSTANCE.true_humanoid_geometry(), cams["left"], cams["right"]).predict(features)
            inv = kin.invert_transform(INSTANCE.true_placer_base())
            return p @ inv[:3, :3].T + inv[:3, 3]

    reg = fit_hand_marker(Exact(), obs)
    mm, _ = registration_error(reg.root_T_placer_base, INSTANCE.true_placer_base())
    # the rest is the nominal arm model's error, which the fit takes in (the frame the reach steers in)
    assert mm < 40.0 and reg.details["residual_rms_mm"] < 20.0
