"""Object detection in camera images: what one camera sees of the object, as the features need it.

More in ``docs/modules.md`` (section ``calibrationless.vision``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np


class DetectionStatus(enum.StrEnum):
    FOUND = "found"
    NOT_FOUND = "not_found"
    TRUNCATED = "truncated"


@dataclass(frozen=True)
class Detection:
    """One camera's view of the object. Geometry fields are NaN unless a blob was seen."""

    status: DetectionStatus
    cx_px: float = float("nan")
    cy_px: float = float("nan")
    x_px: float = float("nan")
    y_px: float = float("nan")
    w_px: float = float("nan")
    h_px: float = float("nan")
    area_px: float = 0.0

    @property
    def found(self) -> bool:
        return self.status is DetectionStatus.FOUND

    @property
    def box(self) -> tuple[float, float, float, float, float, float]:
        """``(cx, cy, x, y, w, h)`` in pixels, the per-image part of the feature vector."""
        return (self.cx_px, self.cy_px, self.x_px, self.y_px, self.w_px, self.h_px)


NOT_FOUND = Detection(DetectionStatus.NOT_FOUND)


@runtime_checkable
class Detector(Protocol):
    """Anything that finds the object in one BGR image (uint8, shape (H, W, 3))."""

    def detect(self, image_bgr: np.ndarray) -> Detection: ...


def _check_blob_config(cfg: Any) -> None:
    """The checks a colour-blob detector's settings share (saturation, value, area, morphology)."""
    what = type(cfg).__name__
    for name in ("sat_min", "val_min"):
        v = getattr(cfg, name)
        if not 0 <= v <= 255:
            raise ValueError(f"{what}: {name} must be within 0..255 (got {v})")
    if cfg.min_area_px < 1:
        raise ValueError(f"{what}: min_area_px must be >= 1 (got {cfg.min_area_px})")
    if cfg.morph_kernel_px < 0 or cfg.border_margin_px < 0:
        raise ValueError(f"{what}: morph_kernel_px and border_margin_px must be >= 0")


@dataclass(frozen=True)
class RedBlockConfig:
    """Thresholds of the red-block detector.

    OpenCV's 8-bit hue runs 0..179; red sits at both ends, so two hue bands are kept:
    ``[0, hue_low_max]`` and ``[hue_high_min, 179]``. Saturation and value minima reject the grey
    table, white highlights and dark shadows.
    """

    hue_low_max: int = 10
    hue_high_min: int = 170
    sat_min: int = 120
    val_min: int = 60
    min_area_px: float = 30.0
    morph_kernel_px: int = 3  # opening then closing with this square kernel; 0 or 1 turns it off
    border_margin_px: int = 0  # a blob within this many pixels of the border is truncated

    def __post_init__(self) -> None:
        if not (0 <= self.hue_low_max < self.hue_high_min <= 179):
            raise ValueError("RedBlockConfig: need 0 <= hue_low_max < hue_high_min <= 179")
        _check_blob_config(self)


class RedBlockDetector:
    """The red block's centre and bounding box from colour segmentation and contours."""

    def __init__(self, config: RedBlockConfig | None = None) -> None:
        self.config = config or RedBlockConfig()
        c = self.config
        self._lo1 = np.array([0, c.sat_min, c.val_min], dtype=np.uint8)
        self._hi1 = np.array([c.hue_low_max, 255, 255], dtype=np.uint8)
        self._lo2 = np.array([c.hue_high_min, c.sat_min, c.val_min], dtype=np.uint8)
        self._hi2 = np.array([179, 255, 255], dtype=np.uint8)
        k = c.morph_kernel_px
        self._kernel = np.ones((k, k), dtype=np.uint8) if k > 1 else None

    def mask(self, image_bgr: np.ndarray) -> np.ndarray:
        """The cleaned binary segmentation (uint8, 0 or 255): pixels taken to be red."""
        return hue_mask(image_bgr, [(self._lo1, self._hi1), (self._lo2, self._hi2)], self._kernel, "RedBlockDetector")

    def detect(self, image_bgr: np.ndarray) -> Detection:
        return blob_detection(self.mask(image_bgr), self.config.min_area_px, self.config.border_margin_px)


def hue_mask(
    image_bgr: np.ndarray, bands: list[tuple[np.ndarray, np.ndarray]], kernel: np.ndarray | None, who: str
) -> np.ndarray:
    """Pixels inside any of the HSV ``bands`` (uint8, 0 or 255), cleaned by opening then closing."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
        raise ValueError(
            f"{who}: expected a uint8 BGR image of shape (H, W, 3), got {image_bgr.dtype} {image_bgr.shape}"
        )
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    m = cv2.inRange(hsv, *bands[0])
    for lo, hi in bands[1:]:
        m = cv2.bitwise_or(m, cv2.inRange(hsv, lo, hi))
    if kernel is not None:
        # Opening drops isolated noisy pixels; closing fills specular pinholes. Both are symmetric,
        # so they do not move the centroid of a symmetric blob.
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, kernel)
    return m


def blob_detection(mask: np.ndarray, min_area_px: float, border_margin_px: int) -> Detection:
    """The largest external blob of a binary mask as a ``Detection`` (centre from its pixels'
    moments, bounding box, ``truncated`` when it touches the border)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return NOT_FOUND
    # The contour area (polygon through boundary pixel centres) under-counts a blob by about half
    # its perimeter; it is only used to rank blobs, the blob's own pixels give area and moments.
    best = max(contours, key=cv2.contourArea)
    x, y, w, h = cv2.boundingRect(best)
    roi = np.zeros((h, w), dtype=np.uint8)
    cv2.drawContours(roi, [best], -1, 255, thickness=cv2.FILLED, offset=(-x, -y))
    # Holes inside the outer contour that the segmentation really left out stay out.
    roi = cv2.bitwise_and(roi, mask[y : y + h, x : x + w])
    mom = cv2.moments(roi, binaryImage=True)
    area = float(mom["m00"])
    if area < min_area_px:
        return NOT_FOUND
    cx = x + mom["m10"] / area
    cy = y + mom["m01"] / area
    height, width = mask.shape
    b = border_margin_px
    touches = x <= b or y <= b or x + w >= width - b or y + h >= height - b
    status = DetectionStatus.TRUNCATED if touches else DetectionStatus.FOUND
    return Detection(status, float(cx), float(cy), float(x), float(y), float(w), float(h), area)


@dataclass(frozen=True)
class MarkerConfig:
    """Thresholds of the hand-marker detector: one hue band ``[hue_min, hue_max]`` (OpenCV's 0..179;
    the default is the green of the simulated marker, far from the block's red at both ends)."""

    hue_min: int = 45
    hue_max: int = 80
    sat_min: int = 120
    val_min: int = 50
    min_area_px: float = 30.0
    morph_kernel_px: int = 3
    border_margin_px: int = 0

    def __post_init__(self) -> None:
        if not (0 <= self.hue_min <= self.hue_max <= 179):
            raise ValueError("MarkerConfig: need 0 <= hue_min <= hue_max <= 179")
        _check_blob_config(self)


class MarkerDetector:
    """The hand marker's centre and bounding box: the block detector's pipeline (segmentation,
    opening and closing, largest blob, moments) on the marker's hue band, so its detections have
    the block's layout and feed the same localiser."""

    def __init__(self, config: MarkerConfig | None = None) -> None:
        self.config = config or MarkerConfig()
        c = self.config
        self._lo = np.array([c.hue_min, c.sat_min, c.val_min], dtype=np.uint8)
        self._hi = np.array([c.hue_max, 255, 255], dtype=np.uint8)
        k = c.morph_kernel_px
        self._kernel = np.ones((k, k), dtype=np.uint8) if k > 1 else None

    def mask(self, image_bgr: np.ndarray) -> np.ndarray:
        """The cleaned binary segmentation (uint8, 0 or 255): pixels taken to be the marker."""
        return hue_mask(image_bgr, [(self._lo, self._hi)], self._kernel, "MarkerDetector")

    def detect(self, image_bgr: np.ndarray) -> Detection:
        return blob_detection(self.mask(image_bgr), self.config.min_area_px, self.config.border_margin_px)


def draw_detection(image_bgr: np.ndarray, det: Detection, color: tuple[int, int, int] = (0, 255, 0)) -> np.ndarray:
    """A copy of the image with the box and centre drawn (for videos and reports)."""
    out = image_bgr.copy()
    if det.status is DetectionStatus.NOT_FOUND:
        return out
    x, y, w, h = (int(round(v)) for v in (det.x_px, det.y_px, det.w_px, det.h_px))
    cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), color, 1)
    cv2.drawMarker(out, (int(round(det.cx_px)), int(round(det.cy_px))), color, cv2.MARKER_CROSS, 8, 1)
    return out
