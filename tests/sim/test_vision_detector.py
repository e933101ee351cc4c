"""The red-block detector on synthetic images: accuracy, status, robustness to noise and distractors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibrationless.vision import (
    Detection,
    DetectionStatus,
    Detector,
    RedBlockConfig,
    RedBlockDetector,
    draw_detection,
)

W, H = 640, 480
GREY = (90, 90, 90)
RED = (30, 25, 200)  # BGR, hue near 0
CRIMSON = (70, 0, 210)  # BGR, hue near 179 (the other end of the hue circle)

SUPERSAMPLE = 4


def draw_rect(
    img: np.ndarray, center_px: tuple[float, float], size_px: tuple[float, float], angle_deg: float, color
) -> np.ndarray:
    """Draw an anti-aliased filled rotated rectangle with an exact sub-pixel centre (OpenCV pixel-centre
    convention), by rasterising at 4x and area-averaging."""
    s = SUPERSAMPLE
    big = cv2.resize(img, (img.shape[1] * s, img.shape[0] * s), interpolation=cv2.INTER_NEAREST)
    c = ((center_px[0] + 0.5) * s - 0.5, (center_px[1] + 0.5) * s - 0.5)
    pts = cv2.boxPoints((c, (size_px[0] * s, size_px[1] * s), angle_deg))
    cv2.fillPoly(big, [np.round(pts * 16).astype(np.int32)], color, shift=4)
    return cv2.resize(big, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)


def background() -> np.ndarray:
    return np.full((H, W, 3), GREY, dtype=np.uint8)


def add_noise(img: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(img.astype(np.float64) + rng.normal(0.0, sigma, img.shape), 0, 255).astype(np.uint8)


def test_detector_protocol() -> None:
    assert isinstance(RedBlockDetector(), Detector)


def test_empty_image_is_not_found() -> None:
    det = RedBlockDetector().detect(add_noise(background(), 4.0, 0))
    assert det.status is DetectionStatus.NOT_FOUND
    assert not det.found
    assert all(np.isnan(v) for v in det.box)


@pytest.mark.parametrize("color", [RED, CRIMSON], ids=["hue_low", "hue_high"])
def test_axis_aligned_square_centre_and_box(color) -> None:
    # Edges on pixel boundaries: columns 301..340 (pixel 301 spans 300.5..301.5), rows 221..260.
    img = draw_rect(background(), (320.5, 240.5), (40.0, 40.0), 0.0, color)
    det = RedBlockDetector().detect(img)
    assert det.status is DetectionStatus.FOUND
    assert det.cx_px == pytest.approx(320.5, abs=0.05)
    assert det.cy_px == pytest.approx(240.5, abs=0.05)
    # The box is first column/row and counts, so x + w/2 is the centre plus half a pixel.
    assert (det.x_px, det.y_px, det.w_px, det.h_px) == (301.0, 221.0, 40.0, 40.0)
    assert det.area_px == pytest.approx(1600, rel=0.01)


def test_rotated_rectangles_subpixel_with_noise() -> None:
    rng = np.random.default_rng(7)
    det = RedBlockDetector()
    errors = []
    for i in range(15):
        c = tuple(rng.uniform([80, 80], [560, 400]))
        size = tuple(rng.uniform(12, 70, 2))
        img = draw_rect(background(), c, size, float(rng.uniform(0, 90)), RED)
        d = det.detect(add_noise(img, 5.0, i))
        assert d.status is DetectionStatus.FOUND
        errors.append((d.cx_px - c[0], d.cy_px - c[1]))
        # The box encloses the centre and the centre of the box is near the centroid.
        assert d.x_px <= d.cx_px <= d.x_px + d.w_px and d.y_px <= d.cy_px <= d.y_px + d.h_px
        assert abs(d.x_px + d.w_px / 2 - d.cx_px) < 1.5 and abs(d.y_px + d.h_px / 2 - d.cy_px) < 1.5
    err = np.abs(np.asarray(errors))
    assert err.max() < 0.3, err.max()


def test_largest_blob_wins_and_speckles_are_ignored() -> None:
    img = draw_rect(background(), (150.0, 300.0), (12.0, 12.0), 0.0, RED)
    img = draw_rect(img, (420.5, 130.25), (50.0, 30.0), 10.0, RED)
    rng = np.random.default_rng(3)
    ys, xs = rng.integers(0, H, 200), rng.integers(0, W, 200)
    img[ys, xs] = RED  # isolated red pixels (salt noise)
    d = RedBlockDetector().detect(img)
    assert d.status is DetectionStatus.FOUND
    assert d.cx_px == pytest.approx(420.5, abs=0.2)
    assert d.cy_px == pytest.approx(130.25, abs=0.2)


def test_blob_below_minimum_area_is_not_found() -> None:
    img = draw_rect(background(), (200.0, 200.0), (5.0, 5.0), 0.0, RED)
    assert RedBlockDetector(RedBlockConfig(min_area_px=30)).detect(img).status is DetectionStatus.NOT_FOUND
    assert RedBlockDetector(RedBlockConfig(min_area_px=10)).detect(img).status is DetectionStatus.FOUND


@pytest.mark.parametrize(
    "center", [(5.0, 240.0), (635.0, 240.0), (320.0, 3.0), (320.0, 478.0)], ids=["left", "right", "top", "bottom"]
)
def test_blob_touching_border_is_truncated(center) -> None:
    img = draw_rect(background(), center, (30.0, 30.0), 0.0, RED)
    d = RedBlockDetector().detect(img)
    assert d.status is DetectionStatus.TRUNCATED
    assert not d.found


def test_border_margin() -> None:
    img = draw_rect(background(), (30.0, 240.0), (30.0, 30.0), 0.0, RED)  # 15 px from the left border
    assert RedBlockDetector().detect(img).status is DetectionStatus.FOUND
    assert RedBlockDetector(RedBlockConfig(border_margin_px=20)).detect(img).status is DetectionStatus.TRUNCATED


def test_non_red_objects_are_ignored() -> None:
    img = draw_rect(background(), (320.0, 240.0), (60.0, 60.0), 0.0, (200, 40, 40))  # blue
    img = draw_rect(img, (100.0, 100.0), (60.0, 60.0), 0.0, (40, 200, 40))  # green
    img = draw_rect(img, (500.0, 100.0), (60.0, 60.0), 0.0, (245, 245, 245))  # white
    img = draw_rect(img, (500.0, 380.0), (60.0, 60.0), 0.0, (10, 10, 40))  # very dark red (shadow)
    assert RedBlockDetector().detect(img).status is DetectionStatus.NOT_FOUND


def test_shaded_faces_still_one_blob() -> None:
    # A cube seen at an angle: two faces of different brightness, one blob.
    img = draw_rect(background(), (300.5, 240.5), (30.0, 40.0), 0.0, (30, 25, 200))
    img = draw_rect(img, (325.5, 240.5), (20.0, 40.0), 0.0, (20, 15, 120))
    d = RedBlockDetector().detect(img)
    assert d.status is DetectionStatus.FOUND
    assert (d.x_px, d.w_px, d.h_px) == (286.0, 50.0, 40.0)


def test_bad_images_raise() -> None:
    det = RedBlockDetector()
    with pytest.raises(ValueError, match="uint8 BGR"):
        det.detect(np.zeros((H, W), dtype=np.uint8))
    with pytest.raises(ValueError, match="uint8 BGR"):
        det.detect(np.zeros((H, W, 3), dtype=np.float32))


def test_bad_config_raises() -> None:
    with pytest.raises(ValueError, match="hue"):
        RedBlockConfig(hue_low_max=175, hue_high_min=170)
    with pytest.raises(ValueError, match="min_area_px"):
        RedBlockConfig(min_area_px=0)


def test_draw_detection_marks_box() -> None:
    img = draw_rect(background(), (320.0, 240.0), (40.0, 40.0), 0.0, RED)
    d = RedBlockDetector().detect(img)
    out = draw_detection(img, d)
    assert out.shape == img.shape and not np.array_equal(out, img)
    assert np.array_equal(draw_detection(img, Detection(DetectionStatus.NOT_FOUND)), img)
