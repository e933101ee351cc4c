"""ONNX export: onnxruntime gives what the numpy runtime gives (float64 throughout)."""

from __future__ import annotations

import numpy as np
import pytest
from runtime_fixtures import SCALING, inside_features, mixed_model, paper_like_model

from calibrationless.runtime import Localiser

ort = pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")


def _run(path, name, x):
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    return dict(zip(names, sess.run(None, {name: x}), strict=True))


@pytest.mark.parametrize(
    "make",
    [lambda: paper_like_model(0), lambda: paper_like_model(1, members=5), mixed_model],
    ids=["paper", "ensemble", "mixed"],
)
def test_onnx_equals_runtime(tmp_path, make):
    from calibrationless.onnx_export import export_onnx

    model = make()
    ex = export_onnx(model, tmp_path / "m.onnx")
    assert ex.input_name == "features" and ex.n_inputs == 21
    x = inside_features(400)
    x[0, 3] = 1000.0  # outside the limits: flagged by both
    loc = Localiser.from_model(model)
    est = loc.predict_full(x)
    out = _run(ex.path, ex.input_name, x)
    assert out["position_m"].dtype == np.float64
    np.testing.assert_allclose(out["position_m"], est.position_m, rtol=0, atol=1e-6)
    assert np.abs(out["position_m"] - est.position_m).max() < 1e-12
    assert out["extrapolated"].tolist() == est.extrapolated.tolist()
    if loc.is_ensemble:
        np.testing.assert_allclose(out["members_m"], loc.predict_members(x), atol=1e-12)
        np.testing.assert_allclose(out["std_m"], est.std_m, atol=1e-12)
    else:
        assert "std_m" not in out and "members_m" not in out
    assert "sigma_m" not in out  # not calibrated


def test_onnx_includes_derived_transforms(tmp_path):
    from calibrationless.onnx_export import export_onnx
    from calibrationless.transforms import INPUT_TRANSFORMS

    n_in = INPUT_TRANSFORMS["gaze_sum"](inside_features(1), SCALING).shape[1]
    model = paper_like_model(2, members=2, transform="gaze_sum", n_in=n_in)
    ex = export_onnx(model, tmp_path / "g.onnx")
    assert ex.input_name == "features"  # affine in the raw features: folded into the graph
    x = inside_features(100)
    np.testing.assert_allclose(_run(ex.path, ex.input_name, x)["position_m"], Localiser.from_model(model).predict(x),
                               atol=1e-12)


def test_onnx_trained_model(tmp_path):
    from runtime_fixtures import synthetic_dataset

    from calibrationless.onnx_export import export_onnx
    from calibrationless.train import fit

    ds = synthetic_dataset(n=80, n_rp=8)
    model = fit("paper-sigmoid-out", ds.features, ds.targets_m, SCALING, seed=0, epochs=2)[0]
    ex = export_onnx(model, tmp_path / "t.onnx")
    np.testing.assert_allclose(_run(ex.path, ex.input_name, ds.features)["position_m"],
                               Localiser.from_model(model).predict(ds.features), atol=1e-12)


def test_onnx_metadata_names_the_features(tmp_path):
    import json

    import onnx

    from calibrationless.features import FEATURE_NAMES
    from calibrationless.onnx_export import export_onnx

    ex = export_onnx(paper_like_model(0), tmp_path / "m.onnx")
    meta = {p.key: p.value for p in onnx.load(str(ex.path)).metadata_props}
    assert json.loads(meta["feature_names"]) == list(FEATURE_NAMES)
    units = json.loads(meta["feature_units"])
    assert units[0] == "pixel" and units[-1] == "degree" and len(units) == 21
    assert json.loads(meta["feature_min"]) == list(SCALING.feature_min)
    assert meta["output_units"] == "metres"


def _edge_rows(scaling, n: int = 400) -> np.ndarray:
    """Rows inside the limits, at them, beyond them, NaN, and boxes cut by each image border."""
    x = inside_features(n, seed=7, scaling=scaling)
    lo, hi = np.array(scaling.feature_min), np.array(scaling.feature_max)
    x[0], x[1] = lo, hi
    x[2], x[3] = lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo)
    x[4, 5] = np.nan
    for r, (col, val) in enumerate(((2, 0.0), (3, 1.0), (8, 0.0), (9, 2.0)), start=10):
        x[r, col] = val  # box starting at the left/top border
    x[20, 2], x[20, 4] = 600.0, 40.0  # box reaching the right border
    x[21, 3], x[21, 5] = 450.0, 30.0  # ... the bottom border
    x[22, 2], x[22, 4] = 0.0, 640.0  # cut on both sides
    return x


def test_onnx_piecewise_transform_reads_the_raw_features(tmp_path):
    from calibrationless.onnx_export import export_onnx
    from calibrationless.transforms import INPUT_TRANSFORMS
    from calibrationless.uncertainty import fit_calibration

    x = _edge_rows(SCALING)
    n_in = INPUT_TRANSFORMS["stereo_edge"](x[:1], SCALING).shape[1]
    model = paper_like_model(3, members=3, transform="stereo_edge", n_in=n_in)
    rng = np.random.default_rng(0)
    model.calibration = fit_calibration(rng.normal(0, 0.01, (200, 3)), rng.uniform(0.001, 0.01, (200, 3)))
    ex = export_onnx(model, tmp_path / "p.onnx")
    assert ex.input_name == "features" and ex.n_inputs == 21
    out = _run(ex.path, ex.input_name, x)
    est = Localiser.from_model(model).predict_full(x)
    finite = ~np.isnan(x).any(axis=1)
    for key, want in (("position_m", est.position_m), ("sigma_m", est.sigma_m), ("radius_m", est.radius_m)):
        assert np.abs(out[key][finite] - want[finite]).max() <= 1e-9, key
    assert out["extrapolated"].tolist() == est.extrapolated.tolist()


def _dataset_for_recipes():
    """The authors' data where present (a slice of it), else a synthetic robot's."""
    import os
    from pathlib import Path

    from runtime_fixtures import synthetic_dataset

    from calibrationless.dataset import load_dataset
    from calibrationless.features import preset

    root = Path(__file__).resolve().parents[2]
    csv = Path(os.environ.get("ICUB_KATANA_CSV", root.parent / "shared" / "datasets" / "icub-katana-2012"
                              / "thingtolearn.csv"))
    if csv.is_file():
        ds = load_dataset(csv)
        return ds.subset(np.arange(0, len(ds), 3)), preset("authors")
    return synthetic_dataset(n=160, n_rp=16), SCALING


@pytest.mark.parametrize("recipe", ["paper", "paper-sigmoid-out", "mlp-adam", "stereo-ensemble", "edge-ensemble"])
def test_onnx_every_recipe_equals_runtime_on_real_rows(tmp_path, recipe):
    """Trained (briefly) and calibrated models of every recipe: the exported graph, fed raw features,
    gives the numpy runtime's position, sigma and flags to 1e-9 m on dataset rows, edge rows, and
    batches of 1 and (for the paper's and the best recipe) 100,000."""
    from calibrationless.onnx_export import export_onnx
    from calibrationless.train import fit
    from calibrationless.uncertainty import fit_calibration

    ds, scaling = _dataset_for_recipes()
    (model,) = fit(recipe, ds.features, ds.targets_m, scaling, seed=0, epochs=3)
    loc = Localiser.from_model(model)
    est = loc.predict_full(ds.features)  # a calibration from these residuals: any valid one will do here
    model.calibration = fit_calibration(est.position_m - ds.targets_m, est.std_m)
    ex = export_onnx(model, tmp_path / f"{recipe}.onnx")
    loc = Localiser.from_model(model)
    sess = ort.InferenceSession(str(ex.path), providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    rng = np.random.default_rng(0)
    batches = [ds.features, _edge_rows(scaling, 40), ds.features[:1]]
    if recipe in ("paper", "edge-ensemble"):
        batches.append(ds.features[rng.integers(0, len(ds), 100_000)])
    for x in batches:
        out = dict(zip(names, sess.run(None, {"features": np.ascontiguousarray(x)}), strict=True))
        est = loc.predict_full(x)
        ok = ~np.isnan(x).any(axis=1)
        assert out["position_m"].shape == (len(x), 3) and out["sigma_m"].shape == (len(x), 3)
        assert np.abs(out["position_m"][ok] - est.position_m[ok]).max() <= 1e-9
        assert np.abs(out["sigma_m"][ok] - est.sigma_m[ok]).max() <= 1e-9
        assert np.abs(out["radius_m"][ok] - est.radius_m[ok]).max() <= 1e-9
        assert out["extrapolated"].tolist() == est.extrapolated.tolist()
        if loc.is_ensemble and len(x) < 1000:
            assert np.abs(out["members_m"][ok] - loc.predict_members(x)[ok]).max() <= 1e-9
