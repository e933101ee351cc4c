"""The model file: round trip, and a clear one-line refusal of anything else."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from runtime_fixtures import SCALING, inside_features, mixed_model, paper_like_model

from calibrationless.features import FEATURE_NAMES, ScalingLimits
from calibrationless.model import LocaliserModel
from calibrationless.modelfile import (
    FORMAT_NAME,
    FORMAT_VERSION,
    ModelFileError,
    load_localiser,
    read_document,
    save_localiser,
)
from calibrationless.runtime import Localiser


def _rewrite(path, edit):
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize("make", [lambda: paper_like_model(0, members=3), mixed_model])
def test_modelfile_round_trip(tmp_path, make):
    model = make()
    model.meta = {"numpy_value": np.float64(1.5), "nested": {"list": (1, 2)}}
    path = save_localiser(tmp_path / "m.json", model)
    back = load_localiser(path)
    assert back.input_transform == model.input_transform
    assert back.recipe == model.recipe
    assert back.data_fingerprint == model.data_fingerprint
    assert back.meta == {"numpy_value": 1.5, "nested": {"list": [1, 2]}}
    assert back.scaling == model.scaling
    assert len(back.members) == len(model.members)
    for ma, mb in zip(model.members, back.members, strict=True):
        for ha, hb in zip(ma, mb, strict=True):
            assert ha.axes == hb.axes and ha.activations == hb.activations
            for wa, wb in zip(ha.weights + ha.biases, hb.weights + hb.biases, strict=True):
                assert wa.shape == wb.shape and np.array_equal(wa, wb)  # bit-exact
    x = inside_features(100)
    assert np.array_equal(Localiser.from_model(model).predict(x), Localiser.load(path).predict(x))


def test_modelfile_is_plain_json_with_format_version_and_fingerprint(tmp_path):
    path = save_localiser(tmp_path / "m.json", paper_like_model(1))
    doc = json.loads(path.read_text())
    assert doc["format"] == FORMAT_NAME and doc["version"] == FORMAT_VERSION
    assert doc["kind"] == "localiser"
    assert len(doc["sha256"]) == 64
    h = doc["header"]
    assert h["feature_names"] == list(FEATURE_NAMES)
    assert h["scaling"]["name"] == SCALING.name
    assert h["input_transform"] == "scaled21"
    assert h["data_fingerprint"] == "0" * 64
    assert all(spec["dtype"] == "<f8" for spec in doc["arrays"].values())
    assert read_document(path).kind == "localiser"


def test_modelfile_missing(tmp_path):
    with pytest.raises(ModelFileError, match=r"nope\.json: missing file$"):
        Localiser.load(tmp_path / "nope.json")


def test_modelfile_tampered_weight_is_refused(tmp_path):
    path = save_localiser(tmp_path / "m.json", paper_like_model(2))

    def bump_weight(doc):
        name = sorted(doc["arrays"])[0]
        spec = doc["arrays"][name]
        arr = np.frombuffer(base64.b64decode(spec["data"]), dtype="<f8").copy()
        arr[0] += 1e-9
        spec["data"] = base64.b64encode(arr.tobytes()).decode()

    _rewrite(path, bump_weight)
    with pytest.raises(ModelFileError, match=r"m\.json: integrity check failed \(sha256") as exc:
        Localiser.load(path)
    assert "\n" not in str(exc.value)


def test_modelfile_tampered_header_is_refused(tmp_path):
    path = save_localiser(tmp_path / "m.json", paper_like_model(3))
    _rewrite(path, lambda d: d["header"]["scaling"]["feature_max"].__setitem__(0, 1000.0))
    with pytest.raises(ModelFileError, match="integrity check failed"):
        Localiser.load(path)


def test_modelfile_wrong_version_is_refused(tmp_path):
    path = save_localiser(tmp_path / "m.json", paper_like_model(4))
    _rewrite(path, lambda d: d.__setitem__("version", FORMAT_VERSION + 1))
    with pytest.raises(ModelFileError, match=rf"model file version {FORMAT_VERSION + 1}, this toolkit reads "
                                             rf"version {FORMAT_VERSION}"):
        Localiser.load(path)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "not a model file"),
        (b"\x80\x04\x95 pickle bytes", "not a model file"),
        (b'{"format": "calibrationless-model", "version": 1', "not a model file"),
        (b'{"format": "something-else"}', "not a calibrationless-model file"),
        (b"[1, 2, 3]", "not a calibrationless-model file"),
        (b'{"format": "calibrationless-model", "version": 1}', "no integrity fingerprint"),
    ],
)
def test_modelfile_garbage_is_refused(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(ModelFileError, match=message):
        Localiser.load(path)


def test_modelfile_other_feature_layout_is_refused(tmp_path):
    names = list(FEATURE_NAMES)
    names[0], names[1] = names[1], names[0]
    d = SCALING.to_dict()
    d["feature_names"] = names
    model = paper_like_model(5, scaling=ScalingLimits.from_dict(d))
    path = save_localiser(tmp_path / "m.json", model)
    with pytest.raises(ModelFileError, match=r"feature layout differs .*feature 0 is 'left_cy_px', expected "
                                             r"'left_cx_px'"):
        Localiser.load(path)


def test_modelfile_reachability_file_is_not_a_localiser(tmp_path):
    from runtime_fixtures import random_head

    from calibrationless.reachability import ReachabilityModel, save_reachability

    rng = np.random.default_rng(0)
    rm = ReachabilityModel(members=[random_head(rng, [0], [21, 10, 1], ["sigmoid", "sigmoid"])], scaling=SCALING)
    path = save_reachability(tmp_path / "r.json", rm)
    with pytest.raises(ModelFileError, match="holds a reachability model, expected a localiser model"):
        Localiser.load(path)


def test_modelfile_inconsistent_layers_are_refused(tmp_path):
    path = save_localiser(tmp_path / "m.json", paper_like_model(6))

    def drop_array(doc):
        del doc["arrays"]["m0.h0.l1.W"]

    _rewrite(path, drop_array)
    # re-sign so that only the structure is wrong
    doc = json.loads(path.read_text())
    doc.pop("sha256")
    import hashlib

    doc["sha256"] = hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    path.write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="arrays of layer 'm0.h0.l1' missing"):
        Localiser.load(path)


def test_modelfile_refuses_non_finite_weights(tmp_path):
    model = paper_like_model(7)
    model.members[0][0].weights[0][0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite"):
        save_localiser(tmp_path / "m.json", model)


def test_modelfile_unknown_transform_is_refused(tmp_path):
    model = LocaliserModel(members=paper_like_model(8).members, scaling=SCALING, input_transform="fisheye")
    path = save_localiser(tmp_path / "m.json", model)
    with pytest.raises(ModelFileError, match="unknown input transform 'fisheye'"):
        Localiser.load(path)


def test_modelfile_random_corruption_only_raises_model_file_errors(tmp_path):
    path = save_localiser(tmp_path / "m.json", paper_like_model(9))
    good = path.read_bytes()
    rng = np.random.default_rng(0)
    x = inside_features(5)
    want = Localiser.load(path).predict(x)
    bad = tmp_path / "bad.json"
    for i in range(200):
        data = bytearray(good)
        if i % 3 == 0:
            data = data[: int(rng.integers(0, len(data)))]
        else:
            for _ in range(int(rng.integers(1, 4))):
                data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        bad.write_bytes(bytes(data))
        try:
            loc = Localiser.load(bad)
        except ModelFileError as exc:
            assert str(bad) in str(exc) and "\n" not in str(exc)
            continue
        # a change that survives the checks (e.g. in whitespace) must not change the model
        assert np.array_equal(loc.predict(x), want)
