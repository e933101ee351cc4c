"""``import-dataset``: a foreign CSV into a dataset folder by a declared layout, its content checked;
then ``train-localiser`` and ``evaluate-localiser`` on the imported 13 features."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from import_fixtures import rows_from_dataset, rows_from_original, write_rows
from runtime_fixtures import synthetic_dataset

from calibrationless.dataset import DatasetError, load_folder
from calibrationless.dataset.imported import LayoutError, layout_from_dict, load_layout, read_csv
from calibrationless.features import JOINT_NAMES
from tools import evaluate_localiser, import_dataset, train_localiser

RED_DOT_13 = ("left_cx_px", "left_cy_px", "right_cx_px", "right_cy_px", *(f"{j}_deg" for j in JOINT_NAMES))
RED_DOT_COLUMNS = [*RED_DOT_13, "x_mm", "y_mm", "z_mm"]


def _red_dot_file(tmp_path, n: int = 200, seed: int = 0):
    ds = synthetic_dataset(n=n, n_rp=25, seed=seed)
    rows = rows_from_dataset(ds)
    rows[:12, 8] = 20.0  # eyes version 20 deg: inside the joint's range, outside the 'paper' limits (-15..15)
    path = write_rows(tmp_path / "red_dot.csv", rows)
    return path, np.loadtxt(path, delimiter=",")  # what the file holds (fixed precision)


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_import_the_red_dot_layout_then_train_and_evaluate_on_13_features(tmp_path, capsys, caplog):
    src, rows = _red_dot_file(tmp_path)
    out = tmp_path / "ds"
    assert import_dataset.main([str(src), "--layout", "icub-red-dot", "--target-frame", "root", "--scaling", "paper",
                                "--out", str(out)]) == 0
    assert "200 samples at 25 reference points, 13 features (layout icub-red-dot" in capsys.readouterr().out
    ds = load_folder(out)
    assert ds.feature_names == RED_DOT_13 and ds.features.shape == (200, 13)
    np.testing.assert_allclose(ds.features, rows[:, :13], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.targets_m, rows[:, 13:] / 1000.0, rtol=0, atol=1e-15)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["format"] == "imported" and meta["layout"] == "icub-red-dot" and meta["frame"] == "root"
    assert [f["kind"] for f in meta["feature_set"]["features"][:4]] == ["centre_x", "centre_y"] * 2
    assert meta["scaling"]["feature_names"] == list(RED_DOT_13) and meta["scaling"]["name"] == "paper"

    model_dir = tmp_path / "m"
    caplog.set_level(logging.INFO)
    assert train_localiser.main([str(out), "--split", "rp", "--epochs", "150", "--no-report",
                                 "--calibration-folds", "0", "--out", str(model_dir)]) == 0
    printed = capsys.readouterr().out
    assert "best (stereo-ensemble), rp split" in printed and "MAE X:" in printed
    logged = caplog.text
    assert "recipe best (edge-ensemble) reads left_x_px" in logged  # it says why it took another recipe
    assert "training on 13 features (icub-red-dot)" in logged
    # extrapolation said out loud: 12 rows beyond the 'paper' limit of the eyes' version
    assert "12 of 200 samples (6%) lie outside the 'paper' scaling limits: eyes_version_deg 12" in logged
    metrics = json.loads((model_dir / "metrics.json").read_text())
    assert metrics["extrapolation"]["n_outside"] == 12
    assert all(np.isfinite(metrics["mae_mm"][a]) for a in "xyz")
    header = json.loads((model_dir / "model.json").read_text())["header"]
    assert header["feature_names"] == list(RED_DOT_13)

    assert evaluate_localiser.main([str(model_dir / "model.json"), str(out), "--no-report",
                                    "--out", str(tmp_path / "e")]) == 0
    assert "on 200 samples (all)" in capsys.readouterr().out
    # the 21-feature data is not what this model was trained on: refused, the difference named
    d21 = tmp_path / "d21"
    from calibrationless.dataset.format import write_dataset

    write_dataset(d21, synthetic_dataset(30), meta={})
    assert evaluate_localiser.main([str(model_dir / "model.json"), str(d21), "--out", str(tmp_path / "e2")]) == 2
    assert "model takes 13 features, the caller's feature vector has 21" in _one_line_error(capsys)


def test_a_named_recipe_that_needs_boxes_is_refused_in_one_line(tmp_path, capsys):
    src, _ = _red_dot_file(tmp_path, n=60)
    out = tmp_path / "ds"
    assert import_dataset.main([str(src), "--layout", "icub-red-dot", "--out", str(out)]) == 0
    capsys.readouterr()
    assert train_localiser.main([str(out), "--recipe", "edge-ensemble", "--out", str(tmp_path / "m")]) == 2
    assert _one_line_error(capsys) == (
        "train-localiser: input transform 'stereo_edge' needs features the feature set 'icub-red-dot' lacks: "
        "left_x_px, left_y_px, left_w_px, left_h_px, right_x_px, right_y_px, right_w_px, right_h_px")


def _write(tmp_path, rows, name="f.csv"):
    path = tmp_path / name
    path.write_text("\n".join(",".join(f"{v:g}" for v in r) for r in rows) + "\n")
    return path


@pytest.mark.parametrize(("change", "columns", "message"), [
    # commanded joints where the image columns should be: negative 'pixels'
    (lambda r: r.__setitem__((slice(None), slice(0, 4)), -12.5), None,
     r"f\.csv:1: column 0 \(left_cx_px\) value -12\.5 lies outside the 640x480 image: not the layout 'icub-red-dot'"),
    (lambda r: r.__setitem__((5, 4), 75.0), None,
     r"f\.csv:6: column 4 \(neck_pitch_deg\) value 75 is outside the joint's range \(-30\.\.22 deg"),
    (lambda r: r.__setitem__((slice(None), 15), 143.0), None,
     r"f\.csv: column 15 \(z_mm\) spans only 0 mm over 40 rows: the targets of layout 'icub-red-dot' are 3-D"),
    # a joints + table-grid file declared with targets in metres: grid cells are whole numbers
    (lambda r: r.__setitem__((slice(None), slice(13, 16)), np.arange(120).reshape(40, 3) % 7), "m",
     r"column 13 \(x_m\) and the other target columns hold whole numbers only: grid cells or indices"),
    # the same file's millimetres declared as metres
    (lambda r: None, "m", r"f\.csv:1: column 13 \(x_m\) value \d.* is farther than 10 m from the origin"),
])
def test_a_file_that_does_not_fit_the_layout_is_refused(tmp_path, change, columns, message):
    rows = rows_from_dataset(synthetic_dataset(n=40, n_rp=10))
    rows[:, 13:] += 1000.0  # targets well away from the origin, in mm
    change(rows)
    path = _write(tmp_path, rows)
    overrides = {"columns": [*RED_DOT_13, "x_m", "y_m", "z_m"]} if columns == "m" else {}
    with pytest.raises(DatasetError, match=message) as exc:
        read_csv(path, load_layout("icub-red-dot", **overrides))
    assert "\n" not in str(exc.value)


def test_bad_cells_and_widths_name_file_line_and_column(tmp_path):
    rows = [list(r) for r in rows_from_dataset(synthetic_dataset(n=30, n_rp=10))]
    text = [",".join(f"{v:g}" for v in r) for r in rows]
    text[3] = text[3].replace(",", ",x", 1)  # column 1 of line 4
    (tmp_path / "a.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(DatasetError, match=r"a\.csv:4: column 1 \(left_cy_px\) is not a number"):
        read_csv(tmp_path / "a.csv", load_layout("icub-red-dot"))
    (tmp_path / "b.csv").write_text("\n".join(text[:2] + [text[2] + ",1"]) + "\n")
    with pytest.raises(DatasetError, match=r"b\.csv:3: 17 columns, the layout 'icub-red-dot' declares 16"):
        read_csv(tmp_path / "b.csv", load_layout("icub-red-dot"))


@pytest.mark.parametrize(("patch", "message"), [
    ({"colour": 1}, "unknown keys colour"),
    ({"columns": ["left_cx_px", "lefty", "x_mm", "y_mm", "z_mm"]}, "column 1 'lefty': feature name 'lefty' is neither"),
    ({"columns": ["left_cx_px", "x_mm", "y_mm"]}, "the target's three axes"),
    ({"columns": ["left_cx_px", "x_mm", "y_mm", "z_m"]}, r"the target axes mix units \(m, mm\)"),
    ({"columns": ["left_cx_px", "left_cx_px", "x_mm", "y_mm", "z_mm"]}, "columns 0 and 1 both hold 'left_cx_px'"),
    ({"columns": ["head_pan_deg", "x_mm", "y_mm", "z_mm"]}, r"joints head_pan have no known range"),
    ({"columns": ["head_pan_deg", "x_mm", "y_mm", "z_mm"], "joint_ranges_deg": {"head_pan": [-90, 90]}},
     r"feature 'head_pan_deg' has no scaling limits in preset 'paper'"),
    ({"target_frame": ""}, "'target_frame'"),
    ({"scaling": "nope"}, "unknown scaling preset 'nope'"),
])
def test_a_bad_layout_is_refused_in_one_line(patch, message):
    base = {"name": "t", "target_frame": "root", "columns": ["left_cx_px", "x_mm", "y_mm", "z_mm"]}
    with pytest.raises(LayoutError, match=message) as exc:
        layout_from_dict({**base, **patch}, "my.toml")
    assert str(exc.value).startswith("my.toml: ") and "\n" not in str(exc.value)


def test_a_json_layout_by_header_names_with_a_joint_of_its_own(tmp_path):
    """Columns found by the file's header; a pan joint in radians stored in degrees, with its own limits."""
    layout = {
        "name": "pan-tilt", "header": True, "target_frame": "root", "scaling": "paper",
        "columns": {"u_left": "left_cx_px", "v_left": "left_cy_px", "u_right": "right_cx_px",
                    "v_right": "right_cy_px", "pan": "head_pan_rad", "X": "x_m", "Y": "y_m", "Z": "z_m"},
        "joint_ranges_deg": {"head_pan": [-90, 90]},
        "feature_limits": {"head_pan_deg": [-90, 90]},
    }
    (tmp_path / "pan.json").write_text(json.dumps(layout))
    rng = np.random.default_rng(0)
    lines = ["note,Z,pan,u_left,v_left,u_right,v_right,X,Y"]
    truth = []
    for i in range(30):
        pan = rng.uniform(-1.2, 1.2)
        xyz = rng.uniform(-0.5, 0.5, 3) + [0.6, 0.0, 0.2]
        u = rng.uniform(50, 590, 2)
        v = rng.uniform(50, 430, 2)
        truth.append([u[0], v[0], u[1], v[1], np.degrees(pan), *xyz])
        cells = (xyz[2], pan, u[0], v[0], u[1], v[1], xyz[0], xyz[1])
        lines.append(f"s{i}," + ",".join(repr(float(c)) for c in cells))
    (tmp_path / "pan.csv").write_text("\n".join(lines) + "\n")
    ds = read_csv(tmp_path / "pan.csv", load_layout(tmp_path / "pan.json"))
    truth = np.array(truth)
    assert ds.feature_names == ("left_cx_px", "left_cy_px", "right_cx_px", "right_cy_px", "head_pan_deg")
    np.testing.assert_allclose(ds.features, truth[:, :5], rtol=1e-14)
    np.testing.assert_allclose(ds.targets_m, truth[:, 5:], rtol=1e-14)
    assert ds.meta["scaling"]["feature_min"][4] == -90.0 and ds.meta["label_frame"] == "root"
    assert ds.n_reference_points == 30


def test_the_authors_first_file_as_the_red_dot_layout(original_csv, tmp_path, capsys):
    """The fixture from the authors' 24 columns (centres from the boxes) imports as 13 features; the
    24-column file itself is refused by the 16-column layout and read whole by its own."""
    src = write_rows(tmp_path / "red_dot.csv", rows_from_original(original_csv))
    ds = read_csv(src, load_layout("icub-red-dot"))
    assert len(ds) == 1037 and ds.n_reference_points == 45 and ds.features.shape[1] == 13
    arr = np.loadtxt(original_csv, delimiter=",")
    assert np.abs(ds.features[:, 0] - arr[:, 4]).max() <= 0.5  # the recorded centres agree with the boxes'
    with pytest.raises(DatasetError, match=r":1: 24 columns, the layout 'icub-red-dot' declares 16"):
        read_csv(original_csv, load_layout("icub-red-dot"))
    full = read_csv(original_csv, load_layout("icub-katana-boxes"))
    assert full.features.shape == (1037, 21) and full.n_reference_points == 45


def test_resuming_a_model_on_data_of_other_features_is_refused(tmp_path, capsys):
    from calibrationless.dataset.format import write_dataset
    from calibrationless.dataset.scaling import choose_scaling
    from calibrationless.modelfile import save_localiser
    from calibrationless.train import fit

    src, _ = _red_dot_file(tmp_path, n=60)
    out = tmp_path / "ds"
    assert import_dataset.main([str(src), "--layout", "icub-red-dot", "--out", str(out)]) == 0
    ds = load_folder(out)
    (model,) = fit("mlp-adam", ds.features, ds.targets_m, choose_scaling(ds, None), seed=0, epochs=5)
    path = save_localiser(tmp_path / "m.json", model)
    d21 = tmp_path / "d21"
    write_dataset(d21, synthetic_dataset(30), meta={})
    capsys.readouterr()
    assert train_localiser.main(["--resume", str(path), str(d21), "--out", str(tmp_path / "r")]) == 2
    assert "m.json: model takes 13 features, the caller's feature vector has 21" in _one_line_error(capsys)


def test_a_layout_from_options_alone(tmp_path, capsys):
    """No layout file: columns, header, separator, frame, a joint's range and its limits as options;
    reference points from an rp_id column, times from t_s, radians stored as degrees."""
    rng = np.random.default_rng(1)
    lines = ["rp;t;lcx;lcy;rcx;rcy;pan;X;Y;Z"]
    pans = rng.uniform(-0.5, 0.5, 40)
    for i in range(40):
        rp = i // 4
        cells = (rp, i * 0.1, 300 + rp, 200 + rp, 280 + rp, 201 + rp, pans[i], 0.3 + 0.02 * rp, -0.1 + 0.015 * rp,
                 0.05 * (rp % 3))
        lines.append(";".join(repr(float(v)) if isinstance(v, float) else str(v) for v in cells))
    (tmp_path / "semi.csv").write_text("\n".join(lines) + "\n")
    argv = [str(tmp_path / "semi.csv"), "--columns",
            "rp_id,t_s,left_cx_px,left_cy_px,right_cx_px,right_cy_px,head_pan_rad,x_m,y_m,z_m",
            "--header", "--delimiter", ";", "--target-frame", "root", "--out", str(tmp_path / "ds")]
    assert import_dataset.main(argv) == 2  # the pan joint has no known range
    assert "joints head_pan have no known range" in _one_line_error(capsys)
    assert import_dataset.main([*argv, "--joint-range", "head_pan=-90,90", "--limits", "head_pan_deg=-90,90"]) == 0
    ds = load_folder(tmp_path / "ds")
    assert ds.feature_names[-1] == "head_pan_deg" and ds.n_reference_points == 10
    np.testing.assert_allclose(ds.features[:, -1], np.degrees(pans), rtol=1e-14)
    np.testing.assert_allclose(ds.t_s, np.arange(40) * 0.1, rtol=1e-14)
    assert ds.rp_id.tolist() == [i // 4 for i in range(40)]
