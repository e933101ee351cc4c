"""Test files in the layout of the authors' second iCub dataset (not on this machine): 16 columns, no
header: the red dot's centre x, y in the left and right image (px), the 9 encoders (deg) in the
first dataset's order, the target X, Y, Z (mm).

Made from the authors' 24-column file (each centre computed from its box: corner + size / 2) or
from any 21-feature dataset (a simulated one: its detected centres). Also runnable:
``python tests/learning/import_fixtures.py SOURCE OUT.csv`` (SOURCE: the authors' CSV or a dataset folder).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from calibrationless.features import FEATURE_NAMES

N_COLUMNS = 16
_CENTRES = ("left_cx_px", "left_cy_px", "right_cx_px", "right_cy_px")


def rows_from_original(path: Path) -> np.ndarray:
    """(N, 16) from the authors' 24-column file: centres from the boxes, the encoders, the targets in mm."""
    arr = np.loadtxt(path, delimiter=",", ndmin=2)
    centres = [arr[:, b] + arr[:, b + 2] / 2 for b in (0, 1, 6, 7)]  # x + w/2, y + h/2 per image
    return np.column_stack([*centres, arr[:, 12:21], arr[:, 21:24]])


def rows_from_dataset(ds) -> np.ndarray:
    """(N, 16) from a 21-feature dataset: its centres and encoders, its targets in mm."""
    cols = [FEATURE_NAMES.index(n) for n in _CENTRES] + list(range(12, 21))
    return np.column_stack([ds.features[:, cols], 1000.0 * ds.targets_m])


def write_rows(path: Path, rows: np.ndarray) -> Path:
    """Fixed precision (3 decimals for pixels and mm, 4 for degrees), as the authors' files hold them."""
    fmt = ["%.3f"] * 4 + ["%.4f"] * 9 + ["%.3f"] * 3
    np.savetxt(path, rows, delimiter=",", fmt=fmt)
    return path


if __name__ == "__main__":
    src, out = Path(sys.argv[1]), Path(sys.argv[2])
    if src.is_dir():
        from calibrationless.dataset import load_folder

        rows = rows_from_dataset(load_folder(src))
    else:
        rows = rows_from_original(src)
    write_rows(out, rows)
    print(f"{out}: {len(rows)} rows, {rows.shape[1]} columns")
