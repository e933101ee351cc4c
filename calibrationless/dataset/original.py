"""Loader for the authors' original CSV (``thingtolearn.csv``): 24 columns, no header.

Columns (data card): 0-3 left box x, y, w, h; 4-5 left centre x, y; 6-9 right box; 10-11 right
centre; 12-17 head encoders (neck pitch, roll, yaw, eyes tilt, version, vergence) in degrees;
18-20 torso (yaw, roll, pitch) in degrees; 21-23 target X, Y, Z in millimetres in the Katana frame.
The features are reordered to the paper's layout (centre first) and targets converted to metres.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from calibrationless.dataset.format import Dataset, DatasetError
from calibrationless.dataset.splits import rp_ids_from_targets

N_COLUMNS = 24
# original column of each of the paper's 21 features
_FEATURE_COLUMNS = (4, 5, 0, 1, 2, 3, 10, 11, 6, 7, 8, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20)


def load_original_csv(path: str | os.PathLike) -> Dataset:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing file")
    rows: list[list[float]] = []
    with path.open(newline="") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != N_COLUMNS:
                raise DatasetError(f"{path}:{lineno}: {len(row)} columns, the original layout has {N_COLUMNS}")
            values = []
            for col, text in enumerate(row):
                try:
                    v = float(text)
                except ValueError:
                    raise DatasetError(f"{path}:{lineno}: column {col} is not a number ({text.strip()!r})") from None
                if not math.isfinite(v):
                    raise DatasetError(f"{path}:{lineno}: column {col} is not finite ({text.strip()})")
                values.append(v)
            rows.append(values)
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
