"""The images kept beside a dataset: codecs, crash safety on resume, and reprocessing into a new folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibrationless.dataset import load_folder
from calibrationless.dataset.format import DatasetError, DatasetWriter
from calibrationless.dataset.images import EYES, ROI_MARGIN_PX, ImageCodec, ImageStore, ImageStoreWriter
from calibrationless.dataset.reprocess import make_detector, reprocess
from calibrationless.features import FEATURE_NAMES, TARGET_NAMES
from calibrationless.vision import RedBlockDetector


def _scene(seed: int, w: int = 160, h: int = 120) -> tuple[np.ndarray, tuple[int, int]]:
    """A grey noisy table with a red block at a seeded place."""
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal(120, 4, (h, w, 3)), 0, 255).astype(np.uint8)
    x, y = int(rng.integers(20, w - 40)), int(rng.integers(20, h - 40))
    img[y:y + 15, x:x + 18] = (30, 30, 200)
    return img, (x, y)


@pytest.mark.parametrize("name", ["png", "webp-lossless"])
def test_lossless_codecs_give_back_the_same_pixels(name):
    img, _ = _scene(1)
    codec = ImageCodec(name)
    assert np.array_equal(codec.decode(codec.encode(img)), img)


def test_jpeg_roi_keeps_the_region_exactly_and_the_rest_close_and_a_bad_codec_is_one_clear_error():
    img, (x, y) = _scene(2)
    codec = ImageCodec("jpeg-roi")
    out = codec.decode(codec.encode(img, [(x, y, 18, 15)]))
    assert out.shape == img.shape and np.mean(np.abs(out.astype(int) - img)) < 10
    m = ROI_MARGIN_PX
    assert np.array_equal(out[y - m:y + 15 + m, x - m:x + 18 + m], img[y - m:y + 15 + m, x - m:x + 18 + m])
    assert not np.array_equal(out, img)
    with pytest.raises(DatasetError, match="unknown"):
        ImageCodec("gif")
    with pytest.raises(DatasetError, match="quality"):
        ImageCodec("jpeg", 0)


def _dataset_with_images(folder, n: int, codec: ImageCodec) -> list[tuple[int, int]]:
    det = RedBlockDetector()
    places = []
    with DatasetWriter.create(folder, {"kind": "test"}) as w, ImageStoreWriter.create(folder, codec) as st:
        for i in range(n):
            left, pl = _scene(10 + i)
            right, _ = _scene(100 + i)
            row = {"rp_id": i // 2, "t_s": float(i), "reachable": None}
            boxes = [*det.detect(left).box, *det.detect(right).box]
            row.update(zip(FEATURE_NAMES, boxes + [float(j) for j in range(9)], strict=True))
            row.update(zip(TARGET_NAMES, (0.1 * i, 0.2, 0.3), strict=True))
            st.append(w.next_sample_id, {"left": left, "right": right},
                      rois_px={"left": [det.detect(left).box[2:]], "right": [det.detect(right).box[2:]]})
            w.append(row)
            places.append(pl)
    return places


def test_a_resumed_store_cuts_torn_records_and_images_without_a_row(tmp_path):
    folder = tmp_path / "ds"
    _dataset_with_images(folder, 3, ImageCodec("png"))
    store = ImageStore(folder)
    assert store.sample_ids() == [0, 1, 2]
    # the collection died after storing sample 3's images but before its row, then mid-record of 4
    img, _ = _scene(50)
    with ImageStoreWriter.resume(folder, 3) as st:
        st.append(3, {"left": img, "right": img})
    for eye in EYES:
        with (folder / "images" / f"{eye}.stream").open("ab") as fh:
            fh.write(b"CLIM\x04\x00\x00\x00\x00\x00\x00\x00\xff\xff")
    size_before = {eye: (folder / "images" / f"{eye}.stream").stat().st_size for eye in EYES}
    with ImageStoreWriter.resume(folder, 3) as st:
        assert st.next_sample_id == 3
        for eye in EYES:
            assert (folder / "images" / f"{eye}.stream").stat().st_size < size_before[eye]
        other, _ = _scene(60)
        st.append(3, {"left": other, "right": other})
    store = ImageStore(folder)
    assert store.sample_ids() == [0, 1, 2, 3]
    assert np.array_equal(store.image(3, "left"), other)
    with pytest.raises(DatasetError, match="no left image of sample 9"):
        store.image(9, "left")


def test_a_corrupt_record_ends_the_stream_there(tmp_path):
    folder = tmp_path / "ds"
    _dataset_with_images(folder, 3, ImageCodec("png"))
    path = folder / "images" / "left.stream"
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF  # inside the last record's payload: its CRC no longer matches
    path.write_bytes(bytes(data))
    assert ImageStore(folder).sample_ids() == [0, 1]


@pytest.mark.parametrize("name", ["jpeg-roi", "png", "webp-lossless", "jpeg"])
def test_reprocess_with_the_same_detector_gives_the_same_features(tmp_path, name):
    src, out = tmp_path / "src", tmp_path / "out"
    _dataset_with_images(src, 6, ImageCodec(name, 90))
    rep = reprocess(src, out, "red-block", progress=False)
    a, b = load_folder(src), load_folder(out)
    assert rep.samples_out == len(b) == 6 and rep.dropped == {}
    np.testing.assert_array_equal(a.sample_id, b.sample_id)
    np.testing.assert_allclose(b.features[:, 12:], a.features[:, 12:])
    np.testing.assert_allclose(b.targets_m, a.targets_m)
    # jpeg-roi keeps the object's region losslessly: the same pixels; plain JPEG moves edges a little
    tol = 3.0 if name == "jpeg" else 0.1
    np.testing.assert_allclose(b.features[:, :12], a.features[:, :12], atol=tol)
    assert ImageStore(out).sample_ids() == list(range(6))
    meta = json.loads((out / "meta.json").read_text())
    assert meta["reprocessed"]["detector"]["name"] == "red-block"


def test_reprocess_with_another_detector_drops_what_it_cannot_find(tmp_path):
    src, out = tmp_path / "src", tmp_path / "out"
    _dataset_with_images(src, 4, ImageCodec("png"))
    with pytest.raises(DatasetError, match="no sample kept"):
        reprocess(src, out, "marker", progress=False)  # no green marker in these images
    out2 = tmp_path / "out2"
    rep = reprocess(src, out2, "red-block:min_area_px=200", progress=False)
    assert rep.samples_out == 4  # an 18x15 block is 270 px
    with pytest.raises(ValueError, match="option 'size=3'"):
        make_detector("red-block:size=3")
    with pytest.raises(ValueError, match="unknown"):
        make_detector("sift")
