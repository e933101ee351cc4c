"""Dataset folder format, crash-safe appends, the original CSV loader and the splits."""

import json

import numpy as np
import pytest

from calibrationless.dataset import (
    Dataset,
    DatasetError,
    DatasetWriter,
    load_dataset,
    load_folder,
    load_original_csv,
    make_split,
    rp_ids_from_targets,
)
from calibrationless.dataset.format import write_dataset
from calibrationless.features import FEATURE_NAMES


def _synthetic(n=20, n_rp=4, seed=0) -> Dataset:
    rng = np.random.default_rng(seed)
    rp = np.arange(n) % n_rp
    targets = rng.uniform(-0.3, 0.3, (n_rp, 3))[rp]
    return Dataset(
        features=rng.uniform(0, 400, (n, 21)),
        targets_m=targets,
        rp_id=rp,
        sample_id=np.arange(n),
        t_s=np.arange(n) * 0.5,
        reachable=(np.arange(n) % 2).astype(float),
        diagnostics={"skew_s": rng.uniform(0, 0.01, n)},
    )


def test_folder_round_trip(tmp_path):
    ds = _synthetic()
    write_dataset(tmp_path / "d", ds, {"frame": "root"})
    back = load_folder(tmp_path / "d")
    np.testing.assert_array_equal(back.features, ds.features)
    np.testing.assert_array_equal(back.targets_m, ds.targets_m)
    np.testing.assert_array_equal(back.rp_id, ds.rp_id)
    np.testing.assert_array_equal(back.reachable, ds.reachable)
    np.testing.assert_array_equal(back.diagnostics["skew_s"], ds.diagnostics["skew_s"])
    assert back.meta["frame"] == "root" and back.meta["schema_version"] == 1
    assert back.fingerprint() == ds.fingerprint()
    assert load_dataset(tmp_path / "d").n_reference_points == 4


def test_torn_last_row_is_cut_on_resume(tmp_path):
    ds = _synthetic(n=5)
    folder = tmp_path / "d"
    write_dataset(folder, ds, {})
    with (folder / "samples.csv").open("a") as fh:
        fh.write("5,1,0.1,12.5,3")  # the sample in flight when the writer died
    w = DatasetWriter.resume(folder)
    assert w.rows == 5 and w.next_sample_id == 5
    row = {n: 1.0 for n in FEATURE_NAMES} | {"rp_id": 9, "t_s": 1.0, "x_m": 0.1, "y_m": 0.2, "z_m": 0.3}
    assert w.append(row) == 5
    w.close()
    back = load_folder(folder)
    assert len(back) == 6 and back.sample_id.tolist() == [0, 1, 2, 3, 4, 5]


def test_create_refuses_existing_samples_and_other_schema(tmp_path):
    folder = tmp_path / "d"
    write_dataset(folder, _synthetic(n=3), {})
    with pytest.raises(DatasetError, match="already holds samples"):
        DatasetWriter.create(folder, {})
    meta = json.loads((folder / "meta.json").read_text())
    meta["schema_version"] = 99
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="schema_version 99"):
        load_folder(folder)
    with pytest.raises(DatasetError, match="schema_version 99"):
        DatasetWriter.resume(folder)


@pytest.mark.parametrize(
    "line, message",
    [
        ("1,2,3\n", "24"),
        (",".join(["1"] * 23 + ["abc"]) + "\n", "column 23 is not a number"),
        (",".join(["1"] * 23 + ["nan"]) + "\n", "column 23 is not finite"),
        (",".join(["1"] * 22 + ["inf", "1"]) + "\n", "column 22 is not finite"),
    ],
)
def test_original_csv_bad_rows_name_file_and_line(tmp_path, line, message):
    good = ",".join(["1"] * 24) + "\n"
    path = tmp_path / "bad.csv"
    path.write_text(good + line)
    with pytest.raises(DatasetError, match=message) as info:
        load_original_csv(path)
    assert str(info.value).startswith(f"{path}:2:")


def test_missing_files(tmp_path):
    with pytest.raises(DatasetError, match="missing"):
        load_dataset(tmp_path / "nope.csv")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="samples.csv: missing file"):
        load_dataset(tmp_path / "empty")


def test_bad_folder_value_names_field(tmp_path):
    folder = tmp_path / "d"
    write_dataset(folder, _synthetic(n=2), {})
    text = (folder / "samples.csv").read_text().splitlines()
    cells = text[2].split(",")
    cells[5] = "nan"
    text[2] = ",".join(cells)
    (folder / "samples.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(DatasetError, match=r"samples.csv:3: field 'left_x_px' is not finite"):
        load_folder(folder)


def test_rp_ids_and_splits():
    targets = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [2, 0, 0], [1, 0, 0]], dtype=float)
    assert rp_ids_from_targets(targets).tolist() == [0, 1, 0, 2, 1]
    s1, s2 = make_split("random", 100, seed=3), make_split("random", 100, seed=3)
    assert np.array_equal(s1.test, s2.test) and len(s1.test) == 20
    assert not np.array_equal(s1.test, make_split("random", 100, seed=4).test)
    rp = np.repeat(np.arange(10), 7)
    s = make_split("rp", rp, seed=1)
    assert set(rp[s.test]).isdisjoint(rp[s.train]) and len(set(rp[s.test])) == 2
    with pytest.raises(ValueError, match="unknown split"):
        make_split("nope", 10, 0)


def test_original_dataset(original_csv):
    ds = load_original_csv(original_csv)
    assert len(ds) == 1037 and ds.n_reference_points == 45
    # first row: left box (250, 9, 55, 46) with centre (277, 32); target in metres
    np.testing.assert_allclose(ds.features[0, :6], [277, 32, 250, 9, 55, 46])
    np.testing.assert_allclose(ds.targets_m[0], [0.405411750078201, 0.00372043834067881, 0.143696308135986])
    assert ds.targets_m[:, 0].min() > 0.13 and ds.targets_m[:, 0].max() < 0.531


def _original_row(x=250.0, y=9.0, w=55.0, h=46.0, joints=(-20.0, 0, 0, -10.0, -20.0, 0, 0, -10.0, 20.0),
                  target=(405.4, 3.7, 143.7)) -> list[float]:
    left = [x, y, w, h, x + w / 2, y + h / 2]
    right = [x - 10, y + 2, w, h, x - 10 + w / 2, y + 2 + h / 2]
    return [*left, *right, *joints, *target]


def _write_rows(path, rows) -> None:
    path.write_text("".join(",".join(f"{v:g}" for v in r) + "\n" for r in rows))


def test_original_layout_checks_content_not_just_width(tmp_path):
    good = [_original_row(target=(400 + 30 * k, -100 + 40 * k, 50 - 25 * k)) for k in range(4)]
    path = tmp_path / "good.csv"
    _write_rows(path, good)
    assert len(load_original_csv(path)) == 4

    def refused(rows, pattern):
        p = tmp_path / "bad.csv"
        _write_rows(p, rows)
        with pytest.raises(DatasetError, match=pattern) as info:
            load_original_csv(p)
        assert "\n" not in str(info.value)

    # commanded joints where the image values belong: the first offending row and column are named
    joints_file = [list(good[0]), [-25.0, 3.0] + list(good[1][2:])]
    refused(joints_file, r"bad.csv:2: column 0 \(left box x\) value -25 lies outside the 640x480 image")
    centre_off = [list(r) for r in good]
    centre_off[2][10] += 4.0
    refused(centre_off, r"bad.csv:3: column 10 \(right centre x\) value .* is not the box's centre")
    joint_off = [list(r) for r in good]
    joint_off[1][20] = 95.0
    refused(joint_off, r"bad.csv:2: column 20 \(torso pitch\) value 95 is outside the joint's range")
    # targets in metres, or table grid cells, do not vary by millimetres in 3-D
    metres = [r[:21] + [v / 1000 for v in r[21:]] for r in good]
    refused(metres, r"column 21 \(target X\) spans only 0.09 over 4 rows")
    cells = [r[:21] + [k % 3, k // 3, 0.0] for k, r in enumerate(good)]
    refused(cells, r"column 21 \(target X\) spans only 2 over 4 rows")
