"""The numpy runtime: equal to the torch model, equal to a plain evaluation of the heads, flags
extrapolation instead of clipping, and never imports torch."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from portable import assert_close_across_kernels
from runtime_fixtures import (
    SCALING,
    inside_features,
    mixed_model,
    paper_like_model,
    reference_members,
    synthetic_dataset,
)

from calibrationless.runtime import Estimate, Localiser


@pytest.fixture(scope="module")
def trained():
    """Tiny models of three recipes, trained for a few epochs through the training API."""
    from calibrationless.train import fit

    ds = synthetic_dataset(n=120, n_rp=12)
    out = {}
    for name, epochs in (("paper", 3), ("paper-sigmoid-out", 3), ("best", 5)):
        out[name] = fit(name, ds.features, ds.targets_m, SCALING, seed=1, runs=1, epochs=epochs)[0]
    return ds, out


@pytest.mark.parametrize("recipe", ["paper", "paper-sigmoid-out", "best"])
def test_runtime_equals_torch(trained, recipe):
    from calibrationless.train import predict_torch

    ds, models = trained
    model = models[recipe]
    loc = Localiser.from_model(model)
    x = _with_border_cut_boxes(ds.features)
    want = predict_torch(model, x)
    np.testing.assert_allclose(loc.predict(x), want, rtol=0, atol=1e-6)
    # and far tighter than that: the runtime only refolds the same float64 arithmetic
    assert np.abs(loc.predict(x) - want).max() < 1e-12
    single = np.stack([loc.predict_one(v) for v in x[:20]])
    np.testing.assert_allclose(single, want[:20], rtol=0, atol=1e-12)


def _with_border_cut_boxes(features: np.ndarray) -> np.ndarray:
    """The features plus rows whose boxes touch the image borders (where input transforms may be
    piecewise, e.g. correcting a cut box's centre)."""
    extra = features[:8].copy()
    for k, row in enumerate(extra):
        b = 6 * (k % 2)  # left or right image
        if k < 4:
            row[b + 2] = 0.0  # box starts at the left border
            row[b + 4] *= 0.5
        else:
            row[b + 3] = 480.0 - row[b + 5]  # box ends at the bottom border
        row[b] = row[b + 2] + row[b + 4] / 2
        row[b + 1] = row[b + 3] + row[b + 5] / 2
    return np.vstack([features, extra])


def test_runtime_ensemble_spread_matches_training_reference(trained):
    from calibrationless.train import predict

    ds, models = trained
    model = models["best"]
    assert len(model.members) > 1
    mean, std = Localiser.from_model(model).predict_with_uncertainty(ds.features)
    ref_mean, ref_std = predict(model, ds.features)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-12)
    np.testing.assert_allclose(std, ref_std, atol=1e-12)


@pytest.mark.parametrize("make", [lambda: paper_like_model(3), lambda: paper_like_model(4, members=10),
                                  mixed_model])
def test_runtime_equals_plain_head_evaluation(make):
    model = make()
    x = inside_features(3000)
    ref = reference_members(model, x)
    loc = Localiser.from_model(model)
    np.testing.assert_allclose(loc.predict_members(x), ref, atol=1e-12)
    np.testing.assert_allclose(loc.predict(x), ref.mean(axis=1), atol=1e-12)
    np.testing.assert_allclose(np.stack([loc.predict_one(v) for v in x[:30]]), ref[:30].mean(axis=1), atol=1e-12)


@pytest.mark.parametrize("transform", ["gaze", "gaze_sum"])
def test_runtime_derived_input_transforms(transform):
    from calibrationless.transforms import INPUT_TRANSFORMS

    n_in = INPUT_TRANSFORMS[transform](inside_features(1), SCALING).shape[1]
    model = paper_like_model(5, members=2, transform=transform, n_in=n_in)
    x = inside_features(500)
    np.testing.assert_allclose(Localiser.from_model(model).predict_members(x), reference_members(model, x),
                               atol=1e-11)


def test_runtime_single_vector_shapes():
    loc = Localiser.from_model(paper_like_model(0))
    x = inside_features(4)
    assert loc.predict(x[0]).shape == (1, 3)
    assert loc.predict_one(x[0]).shape == (3,)
    np.testing.assert_allclose(loc.predict(x[0])[0], loc.predict(x)[0], atol=1e-14)
    with pytest.raises(ValueError, match=r"expected shape \(N, 21\)"):
        loc.predict(np.zeros((3, 20)))
    with pytest.raises(ValueError, match=r"expected shape \(21,\)"):
        loc.predict_one(np.zeros(22))


def test_runtime_flags_extrapolation_and_does_not_clip():
    loc = Localiser.from_model(paper_like_model(1))
    x = inside_features(5)
    x[1, 0] = 700.0  # left centre x beyond the 640 px image
    x[2, 12] = -30.0  # neck pitch below the paper's -25 deg limit
    x[3, 5] = np.nan
    est = loc.predict_full(x)
    assert isinstance(est, Estimate)
    assert est.std_m is None
    assert est.extrapolated.tolist() == [False, True, True, True, False]
    assert loc.out_of_range(x)[1].nonzero()[0].tolist() == [0]
    clipped = x[1].copy()
    clipped[0] = 640.0
    assert not np.allclose(loc.predict_one(x[1]), loc.predict_one(clipped))
    assert np.all(np.isfinite(est.position_m[[0, 1, 2, 4]]))
    assert np.all(np.isnan(est.position_m[3]))


def test_runtime_uncertainty_needs_an_ensemble():
    single = Localiser.from_model(paper_like_model(2))
    with pytest.raises(ValueError, match="no uncertainty"):
        single.predict_with_uncertainty(inside_features(3))
    ens = Localiser.from_model(paper_like_model(2, members=4))
    x = inside_features(50)
    mean, std = ens.predict_with_uncertainty(x)
    members = ens.predict_members(x)
    np.testing.assert_allclose(std, members.std(axis=1, ddof=1), atol=1e-14)
    est = ens.predict_full(x)
    np.testing.assert_allclose(est.position_m, mean, atol=1e-14)
    np.testing.assert_allclose(est.std_m, std, atol=1e-14)


def test_runtime_float32_batches_are_close():
    model = paper_like_model(6, members=3)
    x = inside_features(2000)
    a = Localiser.from_model(model).predict(x)
    b = Localiser.from_model(model, batch_dtype="float32").predict(x)
    assert np.abs(a - b).max() < 1e-5  # metres
    with pytest.raises(ValueError, match="batch_dtype"):
        Localiser.from_model(model, batch_dtype="float16")


def test_runtime_refuses_heads_that_do_not_fit_the_transform():
    model = paper_like_model(0, n_in=17)  # 17 inputs, but 'scaled21' gives 21
    with pytest.raises(ValueError, match="takes 17 inputs"):
        Localiser.from_model(model)


def test_runtime_imports_and_runs_without_torch(tmp_path):
    from calibrationless.transforms import INPUT_TRANSFORMS

    n_in = INPUT_TRANSFORMS["gaze"](inside_features(1), SCALING).shape[1]
    path = Localiser.from_model(paper_like_model(7, members=2, transform="gaze", n_in=n_in)).save(
        tmp_path / "model.json"
    )
    x = inside_features(3).tolist()
    code = textwrap.dedent(
        f"""
        import json, sys
        import numpy as np
        from calibrationless.runtime import Localiser
        loc = Localiser.load({str(path)!r})
        x = np.array({x!r})
        mean, std = loc.predict_with_uncertainty(x)
        loc.predict_one(x[0])
        heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'scipy', 'matplotlib', 'sklearn'))
        print(json.dumps({{"heavy": heavy, "mean": mean.tolist()}}))
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    out = json.loads(res.stdout)
    assert out["heavy"] == []
    np.testing.assert_allclose(out["mean"], Localiser.load(path).predict(np.array(x)), atol=1e-14)


def test_runtime_threaded_batches_equal_serial():
    model = paper_like_model(8, members=3)
    x = inside_features(20000)
    one = Localiser.from_model(model, threads=1)
    two = Localiser.from_model(model, threads=2)
    assert one._chunk_rows * 8 <= len(x)  # enough chunks for the threaded path
    # threads may hand BLAS other chunk shapes: equal to a few ulp, not bit for bit
    assert_close_across_kernels(two.predict_members(x), one.predict_members(x))
    np.testing.assert_allclose(two.predict(x), reference_members(model, x).mean(axis=1), atol=1e-12)


def test_runtime_refuses_another_robot():
    from calibrationless.modelfile import ModelFileError

    model = paper_like_model(9)
    model.meta = {"robot": {"profile": "sim", "instance_seed": 7}}
    loc = Localiser.from_model(model)
    loc.check_robot(profile="sim", instance_seed=7)
    loc.check_robot(instance_fingerprint="abc")  # not recorded: nothing to compare
    with pytest.raises(ModelFileError, match="trained on robot instance_seed 7, this robot has 8"):
        loc.check_robot(profile="sim", instance_seed=8)
