"""Datasets on disk: the folder format (``samples.csv`` + ``meta.json``), the authors' original CSV
layout, and seeded splits (by sample, or holding out whole reference points)."""

from calibrationless.dataset.format import (
    CORE_COLUMNS,
    SCHEMA_VERSION,
    Dataset,
    DatasetError,
    DatasetWriter,
    load_folder,
)
from calibrationless.dataset.loading import load_dataset
from calibrationless.dataset.original import load_original_csv
from calibrationless.dataset.splits import Split, make_split, rp_ids_from_targets

__all__ = [
    "CORE_COLUMNS",
    "SCHEMA_VERSION",
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "Split",
    "load_dataset",
    "load_folder",
    "load_original_csv",
    "make_split",
    "rp_ids_from_targets",
]
