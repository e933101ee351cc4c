"""Loader for the authors' original CSV (``thingtolearn.csv``): 24 columns, no header.

Columns (data card): 0-3 left box x, y, w, h; 4-5 left centre x, y; 6-9 right box; 10-11 right
centre; 12-17 head encoders (neck pitch, roll, yaw, eyes tilt, version, vergence) in degrees;
18-20 torso (yaw, roll, pitch) in degrees; 21-23 target X, Y, Z in millimetres in the Katana frame.
The features are reordered to the paper's layout (centre first) and targets converted to metres.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from calibrationless.dataset.format import Dataset, DatasetError, csv_rows, parse_decimal
from calibrationless.dataset.splits import rp_ids_from_targets
from calibrationless.features import JOINT_NAMES

N_COLUMNS = 24
# original column of each of the paper's 21 features
_FEATURE_COLUMNS = (4, 5, 0, 1, 2, 3, 10, 11, 6, 7, 8, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20)
# a target farther than 1 km is no reference point a Katana placed
MAX_TARGET_MM = 1e6


def _parse_row(path: Path, lineno: int, row: list[str]) -> list[float] | None:
    """The 24 numbers of one row (``None`` for a blank row); DatasetError naming line and column."""
    if not row or all(not c.strip() for c in row):
        return None
    if len(row) != N_COLUMNS:
        raise DatasetError(f"{path}:{lineno}: {len(row)} columns, the original layout has {N_COLUMNS}")
    values = []
    for col, text in enumerate(row):
        v = parse_decimal(path, lineno, f"column {col}", text)
        if col >= 21 and abs(v) > MAX_TARGET_MM:
            raise DatasetError(f"{path}:{lineno}: column {col} target {v:g} mm is out of range "
                               f"(|value| <= {MAX_TARGET_MM:g} mm)")
        values.append(v)
    return values


# What the layout's content must look like (data card): 640x480 images, centres at box corner plus
# half the size (within 0.5 px there; 1 px here), the iCub's joint ranges (robot facts) widened by
# 10 deg, and targets in mm that vary in all three axes. A file of another kind with 24 numbers a
# row is refused here instead of being trained on.
IMAGE_W_PX, IMAGE_H_PX = 640.0, 480.0
EDGE_TOLERANCE_PX = 1.0
CENTRE_TOLERANCE_PX = 1.0
JOINT_MARGIN_DEG = 10.0
# columns 12-20: neck pitch, roll, yaw, eyes tilt, version, vergence, torso yaw, roll, pitch
JOINT_RANGES_DEG = ((-30.0, 22.0), (-20.0, 20.0), (-45.0, 45.0), (-30.0, 30.0), (-30.0, 30.0), (0.0, 45.0),
                    (-50.0, 50.0), (-30.0, 30.0), (-20.0, 70.0))
# the same ranges by joint name (other layouts holding these joints are checked against them)
JOINT_RANGES_BY_NAME: dict[str, tuple[float, float]] = dict(zip(JOINT_NAMES, JOINT_RANGES_DEG, strict=True))
MIN_TARGET_SPAN_MM = 10.0
_IMAGES = (("left", 0), ("right", 6))
COLUMN_NAMES = (
    *(f"{eye} {what}" for eye, _ in _IMAGES for what in ("box x", "box y", "box width", "box height",
                                                           "centre x", "centre y")),
    "neck pitch", "neck roll", "neck yaw", "eyes tilt", "eyes version", "eyes vergence",
    "torso yaw", "torso roll", "torso pitch", "target X", "target Y", "target Z",
)


def _content_problems(arr: np.ndarray) -> np.ndarray:
    """(rows, 24) bool: where a value does not fit the layout (targets are checked as a whole)."""
    bad = np.zeros(arr.shape, dtype=bool)
    tol = EDGE_TOLERANCE_PX
    for _, c in _IMAGES:
        x, y, w, h, cx, cy = (arr[:, c + k] for k in range(6))
        bad[:, c] |= (x < -tol) | (x > IMAGE_W_PX + tol)
        bad[:, c + 1] |= (y < -tol) | (y > IMAGE_H_PX + tol)
        bad[:, c + 2] |= (w < 0) | (x + w > IMAGE_W_PX + tol)
        bad[:, c + 3] |= (h < 0) | (y + h > IMAGE_H_PX + tol)
        bad[:, c + 4] |= np.abs(cx - (x + w / 2)) > CENTRE_TOLERANCE_PX
        bad[:, c + 5] |= np.abs(cy - (y + h / 2)) > CENTRE_TOLERANCE_PX
    for k, (lo, hi) in enumerate(JOINT_RANGES_DEG):
        q = arr[:, 12 + k]
        bad[:, 12 + k] |= (q < lo - JOINT_MARGIN_DEG) | (q > hi + JOINT_MARGIN_DEG)
    return bad


def _why(col: int, value: float) -> str:
    if col in (4, 5, 10, 11):
        return "is not the box's centre (corner + size / 2)"
    if col < 12:
        return f"lies outside the {IMAGE_W_PX:.0f}x{IMAGE_H_PX:.0f} image"
    lo, hi = JOINT_RANGES_DEG[col - 12]
    return f"is outside the joint's range ({lo:g}..{hi:g} deg, {JOINT_MARGIN_DEG:g} deg margin)"


def check_content(path: Path, arr: np.ndarray, linenos: list[int]) -> None:
    """Refuse, in one line naming the first offending row and column, a file that is not this layout."""
    bad = _content_problems(arr)
    rows = np.flatnonzero(bad.any(axis=1))
    if rows.size:
        r = int(rows[0])
        col = int(np.flatnonzero(bad[r])[0])
        raise DatasetError(f"{path}:{linenos[r]}: column {col} ({COLUMN_NAMES[col]}) value {arr[r, col]:g} "
                           f"{_why(col, arr[r, col])}: not the original layout")
    if len(arr) > 1:
        span = np.ptp(arr[:, 21:24], axis=0)
        for k in range(3):
            if span[k] < MIN_TARGET_SPAN_MM:
                raise DatasetError(f"{path}: column {21 + k} ({COLUMN_NAMES[21 + k]}) spans only {span[k]:g} over "
                                   f"{len(arr)} rows: the layout's targets are 3-D positions in mm that vary "
                                   f"(at least {MIN_TARGET_SPAN_MM:g} mm on every axis)")


def load_original_csv(path: str | os.PathLike) -> Dataset:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing file")
    rows: list[list[float]] = []
    linenos: list[int] = []
    with csv_rows(path) as reader:
        for lineno, row in enumerate(reader, start=1):
            values = _parse_row(path, lineno, row)
            if values is not None:
                rows.append(values)
                linenos.append(lineno)
    if not rows:
        raise DatasetError(f"{path}: no samples")
    arr = np.asarray(rows, dtype=np.float64)
    check_content(path, arr, linenos)
    features = arr[:, _FEATURE_COLUMNS]
    targets_m = arr[:, 21:24] / 1000.0
    n = arr.shape[0]
    return Dataset(
        features=features,
        targets_m=targets_m,
        rp_id=rp_ids_from_targets(targets_m),
        sample_id=np.arange(n, dtype=np.int64),
        t_s=np.full(n, np.nan),
        reachable=np.full(n, np.nan),
        meta={
            "format": "original",
            "frame": "katana",
            "units": {"features": "px and deg", "targets": "m"},
            "source_file": str(path),
        },
        source=str(path),
    )
