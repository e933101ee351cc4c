"""Pretraining on many simulated robots and adapting to a new one: the adapted model beats one trained
from scratch at small K, the adaptation is chosen inside the training samples, files round-trip, the
simulated labels are the workcell's (not the truth), and the commands refuse bad input in one line."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from calibrationless import train
from calibrationless.dataset.format import write_dataset
from calibrationless.features import ScalingLimits
from calibrationless.modelfile import load_localiser, save_localiser
from calibrationless.pretrain import (
    PRETRAIN_RECIPE,
    AdaptCandidate,
    AdaptConfig,
    adapt,
    adapt_last_layer,
    concat_datasets,
    pretrain,
    recommend,
)
from calibrationless.pretrain.adapt import CANDIDATES, mae_mm, mean_mm
from calibrationless.runtime import Localiser
from sim_devices.instance import RobotInstance
from tools.pretrain_localiser import (
    block_position_root,
    pretraining_instances,
    simulated_pretraining_data,
    simulated_robot,
    workcell_label,
)

TINY = dataclasses.replace(PRETRAIN_RECIPE, name="pretrain-tiny", hidden=(24, 24), ensemble=1, epochs=600)
TEST_SEED = 4242


@pytest.fixture(scope="module")
def problem():
    data = simulated_pretraining_data(5, 200, 40, seed0=900, exclude=(TEST_SEED,))
    scaling = ScalingLimits.from_dict(data[0].meta["scaling"])
    pre = pretrain(data, scaling, TINY, seed=0)
    inst = RobotInstance.sample(TEST_SEED)
    few, _ = simulated_robot(inst, 30, 6, seed=11)
    test, truth = simulated_robot(inst, 150, 30, seed=12)
    return pre, scaling, few, test, truth


def test_pretrained_and_adapted_beats_scratch_at_small_k(problem):
    pre, scaling, few, test, _ = problem
    cfg = AdaptConfig(candidates=tuple(c for c in CANDIDATES if c.name in ("pretrained", "last-layer-1", "inputs-0.1")))
    ad = adapt(pre, few.features, few.targets_m, few.rp_id, cfg)
    scratch = train.fit(TINY, few.features, few.targets_m, scaling, seed=0)[0]
    adapted_mm = mean_mm(mae_mm(train.predict(ad.model, test.features)[0], test.targets_m))
    scratch_mm = mean_mm(mae_mm(train.predict(scratch, test.features)[0], test.targets_m))
    assert adapted_mm < 0.7 * scratch_mm, (adapted_mm, scratch_mm)
    assert ad.choice in ad.cv_mae_mm and set(ad.cv_mae_mm) == {c.name for c in cfg.candidates}
    chosen = mean_mm(ad.cv_mae_mm[ad.choice])
    assert all(chosen <= mean_mm(m) for m in ad.cv_mae_mm.values())
    assert ad.model.meta["adapted"]["choice"] == ad.choice


def test_last_layer_ridge_limits(problem):
    pre, _, few, test, _ = problem
    stiff = adapt_last_layer(pre, few.features, few.targets_m, ridge=1e12)
    np.testing.assert_allclose(train.predict(stiff, test.features)[0], train.predict(pre, test.features)[0],
                               atol=1e-6)
    loose = adapt_last_layer(pre, few.features, few.targets_m, ridge=1e-3)
    fit_err = mean_mm(mae_mm(train.predict(loose, few.features)[0], few.targets_m))
    pre_err = mean_mm(mae_mm(train.predict(pre, few.features)[0], few.targets_m))
    assert fit_err < pre_err


def test_adapted_model_round_trips_through_the_numpy_runtime(problem, tmp_path):
    pre, _, few, test, _ = problem
    cfg = AdaptConfig(candidates=(AdaptCandidate("finetune", "finetune", lr=1e-3, epochs=20),
                                  AdaptCandidate("last", "last-layer", ridge=1.0)), folds=2)
    ad = adapt(pre, few.features, few.targets_m, few.rp_id, cfg)
    path = save_localiser(tmp_path / "m.json", ad.model)
    back = load_localiser(path)
    assert back.meta["adapted"]["choice"] == ad.choice
    np.testing.assert_allclose(Localiser.load(path).predict(test.features[:20]),
                               train.predict(ad.model, test.features[:20])[0], rtol=1e-9, atol=1e-12)


def test_recommendation_is_chosen_on_the_training_folds(problem):
    pre, _, few, _, _ = problem
    cfg = AdaptConfig(candidates=(AdaptCandidate("pretrained", "pretrained"),
                                  AdaptCandidate("last", "last-layer", ridge=1.0)), folds=3)
    rec = recommend(pre, few.features, few.targets_m, few.rp_id, "root", cfg)
    assert set(rec.cv_mae_mm) == {"adapted", "identified"}
    lower = min(rec.cv_mae_mm, key=lambda k: mean_mm(rec.cv_mae_mm[k]))
    assert rec.choice == lower


def test_simulated_labels_are_the_workcells_not_the_truth():
    inst = RobotInstance.sample(TEST_SEED)
    ds, truth = simulated_robot(inst, 40, 8, seed=3)
    err_mm = np.linalg.norm(ds.targets_m - truth, axis=1) * 1000
    assert np.all(err_mm > 0.5) and np.all(err_mm < 40.0), err_mm  # placer base, links, zeros, seat: mm
    label = workcell_label(inst, truth[0])
    np.testing.assert_allclose(block_position_root(inst, label), truth[0], atol=1e-6)


def test_pretraining_instances_exclude_the_test_robot():
    seeds = [i.seed for i in pretraining_instances(4, seed0=10, exclude=(11, 12))]
    assert seeds == [10, 13, 14, 15]


def test_concat_keeps_reference_points_apart(problem):
    _, _, few, test, _ = problem
    both = concat_datasets([few, test])
    assert both.n_reference_points == few.n_reference_points + test.n_reference_points
    np.testing.assert_array_equal(both.diagnostics["instance"], np.r_[np.zeros(len(few)), np.ones(len(test))])


def _main(module, argv) -> int:
    import importlib

    return importlib.import_module(module).main([str(a) for a in argv])


def test_cli_pretrain_then_adapt(problem, tmp_path, capsys):
    _, _, few, test, _ = problem
    folder = tmp_path / "robot"
    both = concat_datasets([few, test])
    write_dataset(folder, dataclasses.replace(both, diagnostics={}), {**few.meta, "frame": "root"})
    model = tmp_path / "pre.json"
    assert _main("tools.pretrain_localiser", ["--sim-instances", "2", "--sim-samples", "40", "--sim-rps", "8",
                                              "--epochs", "30", "--out", model]) == 0
    assert json.loads(model.read_text())["header"]["meta"]["pretrained"]["instances"] == 2
    out = tmp_path / "adapted"
    assert _main("tools.train_localiser", [folder, "--init", model, "--split", "rp", "--out", out]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["choice"] in m["cv_mae_mm"] and m["n_test"] > 0
    assert load_localiser(out / "model.json").meta["adapted"]["init_file"] == str(model)
    capsys.readouterr()


@pytest.mark.parametrize("argv, words", [
    (["--out", "{tmp}/m.json"], "nothing to pretrain on"),
    (["{tmp}/missing", "--out", "{tmp}/m.json"], "missing"),
    (["--sim-instances", "1", "--recipe", "paper", "--out", "{tmp}/m.json"], "torch recipe"),
])
def test_cli_pretrain_refuses_in_one_line(argv, words, tmp_path, capsys):
    rc = _main("tools.pretrain_localiser", [a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err and err.startswith("pretrain-localiser:")


def test_cli_adapt_refuses_a_missing_model_in_one_line(problem, tmp_path, capsys):
    _, _, few, _, _ = problem
    folder = tmp_path / "robot"
    write_dataset(folder, dataclasses.replace(few, diagnostics={}), {**few.meta, "frame": "root"})
    rc = _main("tools.train_localiser", [folder, "--init", tmp_path / "nope.json", "--out", tmp_path / "o"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "nope.json" in err


def test_input_correction_recovers_a_joint_zero_error(problem):
    from calibrationless.pretrain.correction import correct_inputs

    pre, _, _, test, _ = problem
    shifted = test.features.copy()
    shifted[:, 17] += 2.0  # eyes_vergence reads 2 deg off: the targets are what the model says for the truth
    targets = train.predict(pre, shifted)[0]
    before = mean_mm(mae_mm(train.predict(pre, test.features)[0], targets))
    fixed = correct_inputs(pre, test.features, targets, penalty=1e-4, steps=300)
    after = mean_mm(mae_mm(train.predict(fixed, test.features)[0], targets))
    assert after < 0.3 * before, (before, after)
