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
    np.testing.assert_allclose(out["members_m"], loc.predict_members(x), atol=1e-12)
    assert out["extrapolated"].tolist() == est.extrapolated.tolist()
    if loc.is_ensemble:
        np.testing.assert_allclose(out["std_m"], est.std_m, atol=1e-12)
    else:
        assert "std_m" not in out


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


def test_onnx_piecewise_transform_starts_from_the_transformed_input(tmp_path):
    from calibrationless.onnx_export import export_onnx
    from calibrationless.runtime import _affine_fit, _resolve_transform
    from calibrationless.transforms import INPUT_TRANSFORMS

    name = "stereo_edge"
    if name not in INPUT_TRANSFORMS or _affine_fit(_resolve_transform(name), SCALING) is not None:
        pytest.skip("no piecewise input transform registered")
    fn = INPUT_TRANSFORMS[name]
    x = inside_features(200)
    x[:20, 2] = 0.0  # left boxes cut by the image border
    n_in = fn(x[:1], SCALING).shape[1]
    model = paper_like_model(3, members=3, transform=name, n_in=n_in)
    ex = export_onnx(model, tmp_path / "p.onnx")
    assert ex.input_name == "transformed_features" and ex.n_inputs == n_in
    out = _run(ex.path, ex.input_name, fn(x, SCALING))
    assert "extrapolated" not in out
    np.testing.assert_allclose(out["position_m"], Localiser.from_model(model).predict(x), atol=1e-12)
