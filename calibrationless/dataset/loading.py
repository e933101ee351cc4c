"""Load a dataset from a path, whichever format it is in: a dataset folder or the authors' CSV.

The one entry point the commands use; it picks the loader by the path (or ``fmt``), so neither
format module needs to know of the other.
"""

from __future__ import annotations

import os
from pathlib import Path

from calibrationless.dataset.format import Dataset, DatasetError, load_folder
from calibrationless.dataset.original import load_original_csv

FORMATS = ("auto", "folder", "original")


def load_dataset(path: str | os.PathLike, fmt: str = "auto") -> Dataset:
    """A dataset folder, or a CSV in the authors' original layout (``fmt`` 'auto', 'folder', 'original')."""
    p = Path(path)
    if fmt not in FORMATS:
        raise DatasetError(f"{p}: unknown format '{fmt}' ({', '.join(FORMATS)})")
    if not p.exists():
        raise DatasetError(f"{p}: missing file or folder")
    if fmt == "folder" or (fmt == "auto" and p.is_dir()):
        return load_folder(p)
    if fmt == "auto" and p.name == "samples.csv":
        return load_folder(p.parent)
    return load_original_csv(p)
