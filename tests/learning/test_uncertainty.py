"""Calibrated sigma: the fit, its home in the model file, the runtime's use of it, RP-fold
cross-validation, nested selection, continued training and the online learner."""

from __future__ import annotations

import numpy as np
import pytest
from runtime_fixtures import SCALING, paper_like_model, replay_collection, synthetic_dataset

from calibrationless.model import SigmaCalibration
from calibrationless.modelfile import ModelFileError, load_localiser, save_localiser
from calibrationless.runtime import Localiser
from calibrationless.uncertainty import TrainingFolds, calibrate_cv, coverage_at, fit_calibration, rp_folds


def test_fit_recovers_a_known_scale_and_covers_fresh_errors():
    rng = np.random.default_rng(0)
    spread = rng.uniform(0.002, 0.02, size=(4000, 3))
    err = rng.normal(size=spread.shape) * 2.5 * spread  # the spread is 2.5x too small, no floor
    cal = fit_calibration(err, spread)
    # scale and floor trade against each other; what must hold is the coverage of fresh errors
    assert np.all(cal.scale > 1.5) and np.all(cal.floor_m < 0.01)
    fresh_spread = rng.uniform(0.002, 0.02, size=(4000, 3))
    fresh = rng.normal(size=fresh_spread.shape) * 2.5 * fresh_spread
    sigma = cal.sigma_m(fresh_spread, len(fresh))
    assert np.all(np.abs(coverage_at(np.abs(fresh), sigma, 1.0) - 0.683) < 0.03)
    assert np.all(np.abs(coverage_at(np.abs(fresh), sigma, 2.0) - 0.955) < 0.02)
    radius = cal.radius_m(sigma)
    assert abs((np.linalg.norm(fresh, axis=1) <= radius).mean() - 0.95) < 0.02


def test_single_network_gets_a_constant_sigma():
    rng = np.random.default_rng(1)
    err = rng.normal(0.0, [0.01, 0.02, 0.03], size=(3000, 3))
    cal = fit_calibration(err, None)
    np.testing.assert_allclose(cal.floor_m, [0.01, 0.02, 0.03], rtol=0.1)
    np.testing.assert_allclose(cal.sigma_m(None, 4), np.tile(cal.floor_m, (4, 1)))
    with pytest.raises(ValueError, match="at least 10"):
        fit_calibration(err[:5], None)


def _calibrated_ensemble(members: int = 4):
    model = paper_like_model(5, members=members)
    rng = np.random.default_rng(2)
    model.calibration = fit_calibration(rng.normal(0, 0.01, (300, 3)), rng.uniform(0.001, 0.01, (300, 3)),
                                        {"protocol": "test"})
    return model


def test_calibration_travels_in_the_model_file_and_the_runtime_applies_it(tmp_path):
    model = _calibrated_ensemble()
    path = save_localiser(tmp_path / "m.json", model)
    back = load_localiser(path)
    np.testing.assert_array_equal(back.calibration.scale, model.calibration.scale)
    assert back.calibration.fitted_on["protocol"] == "test"
    loc = Localiser.load(path)
    x = np.random.default_rng(3).uniform(SCALING.feature_min, SCALING.feature_max, size=(50, 21))
    est = loc.predict_full(x)
    want = np.sqrt((est.std_m * model.calibration.scale) ** 2 + model.calibration.floor_m ** 2)
    np.testing.assert_allclose(est.sigma_m, want, rtol=1e-12)
    np.testing.assert_allclose(est.radius_m, model.calibration.radius_factor * np.linalg.norm(want, axis=1))
    for i in (0, 7):
        p, s = loc.estimate_one(x[i])
        np.testing.assert_allclose(p, est.position_m[i], atol=1e-12)
        np.testing.assert_allclose(s, est.sigma_m[i], atol=1e-12)
    pos, sig = loc.predict_with_sigma(x)
    np.testing.assert_allclose(sig, est.sigma_m)


def test_uncalibrated_model_says_so():
    loc = Localiser.from_model(paper_like_model(0, members=3))
    assert not loc.is_calibrated
    assert loc.predict_full(np.zeros((2, 21))).sigma_m is None
    assert loc.estimate_one(np.zeros(21))[1] is None
    with pytest.raises(ValueError, match="no uncertainty calibration"):
        loc.predict_with_sigma(np.zeros((1, 21)))


def test_bad_calibration_in_a_model_file_is_one_line(tmp_path):
    path = save_localiser(tmp_path / "m.json", _calibrated_ensemble())
    from calibrationless.modelfile import encode_document, read_document

    doc = read_document(path)
    del doc.header["uncertainty"]["scale"]
    path.write_bytes(encode_document("localiser", doc.header, doc.arrays))
    with pytest.raises(ModelFileError, match="uncertainty"):
        load_localiser(path)


def test_rp_folds_keep_reference_points_whole():
    rp = np.repeat(np.arange(12), 5)
    folds = rp_folds(rp, 4, seed=0)
    assert sorted(np.concatenate(folds).tolist()) == list(range(60))
    seen = [set(rp[f]) for f in folds]
    assert all(not (a & b) for i, a in enumerate(seen) for b in seen[i + 1:])
    with pytest.raises(ValueError, match="cannot make"):
        rp_folds(rp, 20, seed=0)


def test_calibrate_cv_records_its_protocol():
    from calibrationless.train import fit

    ds = synthetic_dataset(n=120, n_rp=12)
    (model,) = fit("stereo-ensemble", ds.features, ds.targets_m, SCALING, seed=0, epochs=5)
    cal = calibrate_cv(model, "stereo-ensemble", TrainingFolds(ds.features, ds.targets_m, ds.rp_id, SCALING, 0, 3),
                       epochs=5)
    assert model.calibration is cal
    assert cal.fitted_on["folds"] == 3 and cal.fitted_on["n_heldout"] == 120
    assert cal.fitted_on["data_fingerprint"] == model.data_fingerprint
    assert np.all(cal.scale >= 0) and np.all(cal.floor_m > 0)


def test_nested_selection_scores_every_candidate():
    from calibrationless.selection import select_recipe

    ds = synthetic_dataset(n=120, n_rp=12)
    folds = TrainingFolds(ds.features, ds.targets_m, ds.rp_id, SCALING, 0, 3)
    sel = select_recipe(["mlp-adam", "stereo-ensemble"], folds, epochs_for=lambda name: 5)
    assert set(sel.scores_mm) == {"mlp-adam", "stereo-ensemble"}
    assert sel.recipe == min(sel.scores_mm, key=lambda n: max(sel.scores_mm[n].values()))
    assert sel.err_m.shape == (120, 3)
    assert (sel.spread_m is None) == (sel.recipe == "mlp-adam")


def test_resume_starts_from_the_given_weights():
    from calibrationless.train import fit

    ds = synthetic_dataset(n=80, n_rp=8)
    (first,) = fit("mlp-adam", ds.features, ds.targets_m, SCALING, seed=0, epochs=30)
    (same,) = fit("mlp-adam", ds.features, ds.targets_m, SCALING, seed=1, epochs=3, init_model=first, lr=0.0)
    np.testing.assert_allclose(Localiser.from_model(same).predict(ds.features),
                               Localiser.from_model(first).predict(ds.features), atol=1e-5)
    (more,) = fit("mlp-adam", ds.features, ds.targets_m, SCALING, seed=1, epochs=30, init_model=first, lr=3e-3)
    err = [np.abs(Localiser.from_model(m).predict(ds.features) - ds.targets_m).mean() for m in (first, more)]
    assert err[1] < err[0]
    with pytest.raises(ValueError, match="torch engine"):
        fit("paper", ds.features, ds.targets_m, SCALING, seed=0, epochs=1, init_model=first)


def test_online_learner_updates_in_its_worker_and_writes_the_model(tmp_path):
    from calibrationless.online import OnlineLearner, update_times_ms

    ds = synthetic_dataset(n=120, n_rp=12)
    held = np.isin(ds.rp_id, [0, 1])
    path = tmp_path / "online.json"
    learner = OnlineLearner("mlp-adam", SCALING, path, heldout=(ds.features[held], ds.targets_m[held]),
                            first_steps=20, steps=5, min_rps=2)
    replay_collection(learner, ds, range(2, 12))
    learner.close(final_update=True)
    assert not learner.errors
    hist = learner.history
    assert len(hist) >= 9 and hist[-1].n_samples == int((~held).sum())
    assert [u.steps for u in hist[:2]] == [20, 5]
    assert all(u.heldout_mae_mm is not None for u in hist)
    loc = Localiser.load(path)
    assert loc.meta["online"]["n_samples"] == hist[-1].n_samples
    times = update_times_ms(hist)
    assert times["median"] > 0 and times["p95"] >= times["median"]


def test_sigma_calibration_rejects_negative_factors():
    with pytest.raises(ValueError):
        SigmaCalibration(scale=np.array([-1.0, 1, 1]), floor_m=np.zeros(3), radius_factor=1.0)
