"""Feature sets as data: declared in meta.json and model files, read by kind by the transforms, the
scaling, training, the model file and the numpy runtime, with the iCub's 21 as the default."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from runtime_fixtures import synthetic_dataset

from calibrationless.dataset import load_folder
from calibrationless.dataset.format import write_dataset
from calibrationless.dataset.scaling import choose_scaling, scaling_candidates
from calibrationless.features import (
    FEATURE_NAMES,
    ICUB_21,
    JOINT_NAMES,
    PAPER_TABLE_I,
    FeatureSet,
    FeatureSpec,
    feature_set_of,
)
from calibrationless.modelfile import ModelFileError, load_localiser, save_localiser
from calibrationless.runtime import Localiser
from calibrationless.transforms import INPUT_TRANSFORMS, apply_transform, check_transform, missing_features

CENTRES_13 = FeatureSet.from_names(
    ("left_cx_px", "left_cy_px", "right_cx_px", "right_cy_px", *(f"{j}_deg" for j in JOINT_NAMES)), name="centres-13"
)


def _centres_dataset(n: int = 160, seed: int = 0):
    """The synthetic stereo data with its boxes dropped: 4 centre coordinates + 9 encoders."""
    ds = synthetic_dataset(n=n, n_rp=min(20, n), seed=seed)
    keep = [FEATURE_NAMES.index(name) for name in CENTRES_13.names]
    return dataclasses.replace(ds, features=ds.features[:, keep], feature_set=CENTRES_13)


def test_default_set_is_the_papers_21_and_round_trips():
    assert ICUB_21.names == FEATURE_NAMES and len(ICUB_21) == 21
    assert ICUB_21.cameras == ("left", "right") and ICUB_21.joints == JOINT_NAMES
    spec = ICUB_21.features[2]
    assert (spec.kind, spec.unit, spec.camera, spec.frame) == ("box_x", "px", "left", "left_image")
    assert ICUB_21.features[12] == FeatureSpec("neck_pitch_deg", "joint", "deg", "joint", joint="neck_pitch")
    assert FeatureSet.from_dict(json.loads(json.dumps(ICUB_21.to_dict()))) == ICUB_21
    assert feature_set_of({}) is ICUB_21
    assert feature_set_of({"feature_set": CENTRES_13.to_dict()}) == CENTRES_13


@pytest.mark.parametrize(("declared", "message"), [
    ({"features": [{"name": "left_cx_px", "kind": "joint"}]}, "declared as joint in px, its name says centre_x"),
    ({"features": ["left_cx_px", "left_cx_px"]}, "'left_cx_px' declared twice"),
    ({"features": ["left_centre"]}, "entry 0: feature name 'left_centre' is neither"),
    ({"features": []}, "non-empty list"),
    ({"features": ["left_cx_px"], "image_width_px": -5}, "image size must be positive"),
])
def test_a_bad_declaration_is_refused_in_one_line(declared, message):
    with pytest.raises(ValueError, match=message) as exc:
        FeatureSet.from_dict(declared)
    assert "\n" not in str(exc.value)


def test_transforms_needing_boxes_refuse_a_set_without_them_naming_what_is_missing():
    assert missing_features("stereo", CENTRES_13) == []
    assert missing_features("stereo_edge", CENTRES_13) == [
        "left_x_px", "left_y_px", "left_w_px", "left_h_px", "right_x_px", "right_y_px", "right_w_px", "right_h_px"]
    scaling = PAPER_TABLE_I.select(CENTRES_13)
    x = _centres_dataset(20).features
    with pytest.raises(ValueError, match=r"^input transform 'stereo_edge' needs features the feature set "
                                         r"'centres-13' lacks: left_x_px, left_y_px, left_w_px") as exc:
        apply_transform("stereo_edge", x, scaling)
    assert "\n" not in str(exc.value)
    mono = FeatureSet.from_names(("left_cx_px", "left_cy_px", "neck_pitch_deg"))
    with pytest.raises(ValueError, match="lacks: right_cx_px, right_cy_px$"):
        check_transform("stereo", mono)
    no_torso = FeatureSet.from_names(FEATURE_NAMES[:18])
    with pytest.raises(ValueError, match="lacks: torso_yaw_deg, torso_pitch_deg$"):
        check_transform("gaze_sum", no_torso)


def test_transforms_read_columns_by_kind_not_by_position():
    """The 21 in another order (joints first, right camera before left) give the same network inputs."""
    order = [*range(12, 21), *range(6, 12), *range(0, 6)]
    shuffled = FeatureSet.from_names([FEATURE_NAMES[i] for i in order], name="shuffled")
    x = synthetic_dataset(50).features
    x[0, 2] = 0.5  # the left box cut by the image border: the edge correction moves its centre
    base, other = PAPER_TABLE_I, PAPER_TABLE_I.select(shuffled)
    np.testing.assert_array_equal(other.feature_min, np.asarray(PAPER_TABLE_I.feature_min)[order])
    for name in INPUT_TRANSFORMS:
        want = apply_transform(name, x, base)
        got = apply_transform(name, x[:, order], other)
        n = len(FEATURE_NAMES)
        # the scaled features come out in the set's order; the derived columns are per (camera 0, camera 1),
        # and camera 0 is the set's first: right here, so disparities change sign and pairs swap
        if name in ("scaled21", "stereo", "stereo_edge"):
            np.testing.assert_allclose(got[:, :n], want[:, :n][:, order], rtol=0, atol=1e-12)
        if name == "stereo":
            np.testing.assert_allclose(got[:, n:], -want[:, n:], rtol=0, atol=1e-12)
        if name == "stereo_edge":
            np.testing.assert_allclose(got[:, n:n + 2], -want[:, n:n + 2], rtol=0, atol=1e-12)
            np.testing.assert_allclose(got[:, n + 2:], want[:, [n + 4, n + 5, n + 2, n + 3]], rtol=0, atol=1e-12)
            one = apply_transform(name, x[:1, order], other)  # the single-row path agrees with the batched one
            np.testing.assert_allclose(one, got[:1], rtol=0, atol=1e-12)


def test_scaling_presets_apply_to_another_set_by_name():
    ds = _centres_dataset(40)
    s = choose_scaling(ds, None)
    assert s.feature_names == CENTRES_13.names and s.features == CENTRES_13
    assert s.feature_min[:4] == (0.0, 0.0, 0.0, 0.0) and s.feature_max[:4] == (640.0, 480.0, 640.0, 480.0)
    assert s.feature_min[4:] == PAPER_TABLE_I.feature_min[12:]
    assert choose_scaling(synthetic_dataset(30), None) is PAPER_TABLE_I  # the default set: the preset itself
    assert [name for name, _ in scaling_candidates(ds)] == ["paper", "authors"]
    strange = dataclasses.replace(ds, features=ds.features[:, :1], feature_set=FeatureSet.from_names(["head_pan_deg"]))
    with pytest.raises(ValueError, match="has no limits for head_pan_deg"):
        choose_scaling(strange, None)


def test_a_dataset_folder_declares_its_feature_set(tmp_path):
    ds = _centres_dataset(30)
    write_dataset(tmp_path / "d", ds, meta={"frame": "root"})
    meta = json.loads((tmp_path / "d" / "meta.json").read_text())
    assert FeatureSet.from_dict(meta["feature_set"]) == CENTRES_13
    header = (tmp_path / "d" / "samples.csv").read_text().splitlines()[0].split(",")
    assert header[3:16] == list(CENTRES_13.names) and "left_x_px" not in header
    back = load_folder(tmp_path / "d")
    assert back.feature_set == CENTRES_13
    np.testing.assert_allclose(back.features, ds.features, rtol=1e-15)
    # a default dataset keeps its meta.json as before: no declaration needed
    write_dataset(tmp_path / "d21", synthetic_dataset(30), meta={})
    assert "feature_set" not in json.loads((tmp_path / "d21" / "meta.json").read_text())
    assert load_folder(tmp_path / "d21").feature_set is ICUB_21


def test_train_save_and_run_on_13_features(tmp_path):
    from calibrationless.train import fit

    ds = _centres_dataset(160)
    scaling = choose_scaling(ds, None)
    with pytest.raises(ValueError, match="lacks: left_x_px"):
        fit("edge-ensemble", ds.features, ds.targets_m, scaling, seed=0, epochs=2)
    (model,) = fit("stereo-ensemble", ds.features, ds.targets_m, scaling, seed=0, epochs=300)
    path = save_localiser(tmp_path / "m.json", model)
    header = json.loads(path.read_text())["header"]
    assert header["feature_names"] == list(CENTRES_13.names)
    assert FeatureSet.from_dict(header["feature_set"]) == CENTRES_13
    loc = Localiser.load(path, feature_names=CENTRES_13.names)
    assert loc.n_features == 13 and loc.feature_set == CENTRES_13
    pred = loc.predict(ds.features)
    mae_mm = 1000 * np.abs(pred - ds.targets_m).mean(axis=0)
    spread_mm = 1000 * np.abs(ds.targets_m - ds.targets_m.mean(axis=0)).mean(axis=0)
    assert np.all(mae_mm < 0.5 * spread_mm)  # it learned: well below guessing the mean
    np.testing.assert_allclose(loc.predict_one(ds.features[3]), pred[3], rtol=0, atol=1e-12)
    # a caller with the 21 is refused, the difference named
    with pytest.raises(ModelFileError, match=r"model takes 13 features, the caller's feature vector has 21 \(the "
                                             r"model was not trained on left_x_px, left_y_px"):
        Localiser.load(path)
    with pytest.raises(ModelFileError, match=r"feature 0 is 'left_cx_px', expected 'left_cy_px'"):
        loc.check_features(("left_cy_px", "left_cx_px", *CENTRES_13.names[2:]))
    assert Localiser.load(path, feature_names=None).feature_names == CENTRES_13.names


def test_model_files_without_a_declared_set_still_load(tmp_path):
    """Files written before feature sets were declared hold only the 21 names."""
    import hashlib

    from runtime_fixtures import paper_like_model

    path = save_localiser(tmp_path / "m.json", paper_like_model(0))
    doc = json.loads(path.read_text())
    assert "feature_set" in doc["header"]
    del doc["header"]["feature_set"]
    doc.pop("sha256")
    doc["sha256"] = hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    model = load_localiser(old)
    assert model.scaling.features == ICUB_21
    x = synthetic_dataset(30).features[:5]
    np.testing.assert_allclose(Localiser.load(old).predict(x), Localiser.load(path).predict(x), rtol=0, atol=1e-15)


def test_onnx_export_of_a_13_feature_model(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from runtime_fixtures import paper_like_model

    from calibrationless.onnx_export import export_onnx

    scaling = PAPER_TABLE_I.select(CENTRES_13)
    n_in = apply_transform("stereo", _centres_dataset(2).features, scaling).shape[1]
    model = paper_like_model(3, members=2, scaling=scaling, transform="stereo", n_in=n_in)
    ex = export_onnx(model, tmp_path / "m.onnx")
    assert ex.n_inputs == 13
    x = _centres_dataset(50).features
    sess = ort.InferenceSession(str(ex.path), providers=["CPUExecutionProvider"])
    got = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {ex.input_name: x}), strict=True))
    np.testing.assert_allclose(got["position_m"], Localiser.from_model(model).predict(x), rtol=0, atol=1e-12)


def test_onnx_export_of_the_border_correction_on_a_reordered_set(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from runtime_fixtures import paper_like_model

    from calibrationless.onnx_export import export_onnx

    order = [*range(12, 21), *range(6, 12), *range(0, 6)]
    scaling = PAPER_TABLE_I.select(FeatureSet.from_names([FEATURE_NAMES[i] for i in order], name="shuffled"))
    x = synthetic_dataset(60).features[:, order]
    x[:5, FeatureSet.from_names(scaling.feature_names).index("left_x_px")] = 0.5  # boxes cut by the border
    n_in = apply_transform("stereo_edge", x[:2], scaling).shape[1]
    model = paper_like_model(4, members=2, scaling=scaling, transform="stereo_edge", n_in=n_in)
    ex = export_onnx(model, tmp_path / "m.onnx")
    sess = ort.InferenceSession(str(ex.path), providers=["CPUExecutionProvider"])
    got = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {ex.input_name: x}), strict=True))
    np.testing.assert_allclose(got["position_m"], Localiser.from_model(model).predict(x), rtol=0, atol=1e-9)
