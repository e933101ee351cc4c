"""Loader for the authors' original CSV (``thingtolearn.csv``): 24 columns, no header.

Columns (data card): 0-3 left box x, y, w, h; 4-5 left centre x, y; 6-9 right box; 10-11 right
centre; 12-17 head encoders (neck pitch, roll, yaw, eyes tilt, version, vergence) in degrees;
18-20 torso (yaw, roll, pitch) in degrees; 21-23 target X, Y, Z in millimetres in the Katana frame.
The features are reordered to the paper's layout (centre first) and targets converted to metres.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from calibrationless.dataset.format import Dataset, DatasetError, parse_decimal
from calibrationless.dataset.splits import rp_ids_from_targets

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


def load_original_csv(path: str | os.PathLike) -> Dataset:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing file")
    rows: list[list[float]] = []
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            try:
                for lineno, row in enumerate(reader, start=1):
                    values = _parse_row(path, lineno, row)
                    if values is not None:
                        rows.append(values)
            except csv.Error as exc:  # e.g. a field over the csv module's size limit
                raise DatasetError(f"{path}:{reader.line_num}: {exc}") from None
            except UnicodeDecodeError as exc:
                raise DatasetError(f"{path}:{reader.line_num + 1}: not UTF-8 text (byte {exc.start} of the "
                                   "block read)") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc.strerror})") from None
    if not rows:
        raise DatasetError(f"{path}: no samples")
    arr = np.asarray(rows, dtype=np.float64)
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
