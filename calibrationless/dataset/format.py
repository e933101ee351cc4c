"""The dataset folder: ``samples.csv`` (one sample a row) and ``meta.json``, with crash-safe appends.

``samples.csv`` has a header row. Core columns: ``sample_id``, ``rp_id``, ``t_s`` (sample time on
the collecting clock), the features by name (those of the ``feature_set`` ``meta.json`` declares;
without one the iCub's 21, ``calibrationless.features.ICUB_21``), the target ``x_m``, ``y_m``, ``z_m`` (metres, in
the frame named by ``meta.json``: the humanoid's root frame for collected data), and ``reachable``
(1/0, empty when unknown). Any further columns are diagnostics (stereo skew, encoder age, ...)
and are kept as floats. ``meta.json`` names the targets' frame (``label_frame``) and, for labels
that come from a placer, the ``registration`` that maps its frame to the root frame; the target in
the placer's own frame is then in the ``placer_x_m``, ``placer_y_m``, ``placer_z_m`` columns.

Appends are crash-safe: each row is written whole and flushed; on reopen a torn last line (the
sample in flight when the process died) is cut off, so a resumed collection loses at most it.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibrationless.features import DEFAULT_FEATURE_SET, FEATURE_NAMES, TARGET_NAMES, FeatureSet, feature_set_of
from calibrationless.files import write_atomic

SCHEMA_VERSION = 1
CORE_COLUMNS: tuple[str, ...] = ("sample_id", "rp_id", "t_s", *FEATURE_NAMES, *TARGET_NAMES, "reachable")
PLACER_TARGET_COLUMNS: tuple[str, ...] = ("placer_x_m", "placer_y_m", "placer_z_m")
LABEL_FRAMES: tuple[str, ...] = ("root", "placer")


def core_columns(feature_names: tuple[str, ...] = FEATURE_NAMES) -> tuple[str, ...]:
    """The core columns of a dataset holding these features."""
    return ("sample_id", "rp_id", "t_s", *feature_names, *TARGET_NAMES, "reachable")


class DatasetError(ValueError):
    """A dataset file is missing, malformed or of another schema; the message names file and line."""


@dataclass
class Dataset:
    features: np.ndarray  # (N, len(feature_set))
    targets_m: np.ndarray  # (N, 3)
    rp_id: np.ndarray  # (N,) int
    sample_id: np.ndarray  # (N,) int
    t_s: np.ndarray  # (N,) float, NaN when unknown
    reachable: np.ndarray  # (N,) float: 1, 0 or NaN
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    source: str = ""
    feature_set: FeatureSet = DEFAULT_FEATURE_SET

    @property
    def feature_names(self) -> tuple[str, ...]:
        return self.feature_set.names

    def __len__(self) -> int:
        return int(self.features.shape[0])

    @property
    def n_reference_points(self) -> int:
        return int(np.unique(self.rp_id).size)

    def subset(self, idx: np.ndarray) -> Dataset:
        return Dataset(
            features=self.features[idx],
            targets_m=self.targets_m[idx],
            rp_id=self.rp_id[idx],
            sample_id=self.sample_id[idx],
            t_s=self.t_s[idx],
            reachable=self.reachable[idx],
            diagnostics={k: v[idx] for k, v in self.diagnostics.items()},
            meta=self.meta,
            source=self.source,
            feature_set=self.feature_set,
        )

    @property
    def label_frame(self) -> str:
        """The frame of ``targets_m`` (``root`` unless ``meta.json`` says otherwise)."""
        return str(self.meta.get("label_frame", "root"))

    @property
    def registration(self) -> dict | None:
        """How placer-frame labels were put in the root frame (``method``, ``root_T_placer_base``, ...)."""
        reg = self.meta.get("registration")
        return reg if isinstance(reg, dict) else None

    def targets_in(self, frame: str) -> np.ndarray:
        """The targets (N,3) in ``frame``: ``root`` (the stored ``x_m``...) or ``placer`` (its columns)."""
        if frame not in LABEL_FRAMES:
            raise DatasetError(f"label frame must be one of {', '.join(LABEL_FRAMES)}, not {frame!r}")
        if frame == self.label_frame:
            return self.targets_m
        missing = [c for c in PLACER_TARGET_COLUMNS if c not in self.diagnostics]
        if frame == "placer" and not missing:
            return np.column_stack([self.diagnostics[c] for c in PLACER_TARGET_COLUMNS])
        raise DatasetError(f"{self.source or 'dataset'}: no targets in the {frame} frame "
                           f"(columns {', '.join(PLACER_TARGET_COLUMNS)} needed)")

    def fingerprint(self) -> str:
        """SHA-256 of the features and targets (what a model was trained on)."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.features, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.targets_m, dtype="<f8").tobytes())
        return h.hexdigest()


# Python's float()/int() also read '1_0' (as 10), non-ASCII digits and 'infinity'; a CSV of numbers
# holds plain decimal numbers only
_FLOAT_RE = re.compile(r"\s*[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?\s*", re.ASCII)
_NONFINITE_RE = re.compile(r"\s*[+-]?(inf|infinity|nan)\s*", re.ASCII | re.IGNORECASE)
_INT_RE = re.compile(r"\s*[+-]?\d+\s*", re.ASCII)
# diagnostics may be infinite or NaN (repr() writes them as 'inf' / 'nan')
_DIAG_RE = re.compile(r"\s*[+-]?((\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?|inf|nan)\s*", re.ASCII)
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _parse_int(path: Path, line: int, name: str, text: str) -> int:
    if not _INT_RE.fullmatch(text):
        raise DatasetError(f"{path}:{line}: field '{name}' must be an integer ({text[:40]!r})")
    if len(text.strip().lstrip("+-").lstrip("0")) > 19:  # beyond int64, and maybe beyond int()'s digit limit
        raise DatasetError(f"{path}:{line}: field '{name}' out of range ({text[:40]!r})")
    value = int(text)
    if not _INT64_MIN <= value <= _INT64_MAX:
        raise DatasetError(f"{path}:{line}: field '{name}' out of range ({text[:40]!r})")
    return value


def _read_meta(meta_path: Path) -> dict:
    """``meta.json`` as a dict; DatasetError naming the file when it is not UTF-8 JSON holding an object."""
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{meta_path}: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{meta_path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except ValueError as exc:  # e.g. an integer beyond Python's int/str conversion limit
        raise DatasetError(f"{meta_path}: not valid JSON ({exc})") from None
    except OSError as exc:
        raise DatasetError(f"{meta_path}: cannot read ({exc.strerror})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{meta_path}: expected a JSON object, got {type(meta).__name__}")
    return meta


def parse_decimal(path: Path, line: int, what: str, text: str) -> float:
    """A plain finite decimal number; DatasetError naming file, line and ``what`` (the field or column)."""
    if not _FLOAT_RE.fullmatch(text):
        if _NONFINITE_RE.fullmatch(text):
            raise DatasetError(f"{path}:{line}: {what} is not finite ({text.strip()})")
        raise DatasetError(f"{path}:{line}: {what} is not a number ({text.strip()[:40]!r})")
    value = float(text)
    if not math.isfinite(value):  # a decimal beyond the float range (1e999)
        raise DatasetError(f"{path}:{line}: {what} is not finite ({text.strip()[:40]})")
    return value


def _parse_float(path: Path, line: int, name: str, text: str) -> float:
    return parse_decimal(path, line, f"field '{name}'", text)


def _read_rows(csv_path: Path, reader, feature_names: tuple[str, ...] = FEATURE_NAMES) -> tuple:
    """Header and checked columns of ``samples.csv`` (``reader``: a ``csv.reader`` over it)."""
    try:
        header = next(reader)
    except StopIteration:
        raise DatasetError(f"{csv_path}:1: empty file, expected a header row") from None
    core = core_columns(feature_names)
    missing = [c for c in core if c not in header]
    if missing:
        raise DatasetError(f"{csv_path}:1: header lacks columns {missing}")
    col = {name: i for i, name in enumerate(header)}
    extra = [c for c in header if c not in core]
    feats, targets, rp, sid, ts, reach = [], [], [], [], [], []
    diag: dict[str, list[float]] = {c: [] for c in extra}
    for lineno, row in enumerate(reader, start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise DatasetError(f"{csv_path}:{lineno}: {len(row)} fields, header has {len(header)}")
        sid.append(_parse_int(csv_path, lineno, "sample_id", row[col["sample_id"]]))
        rp.append(_parse_int(csv_path, lineno, "rp_id", row[col["rp_id"]]))
        t_text = row[col["t_s"]]
        ts.append(_parse_float(csv_path, lineno, "t_s", t_text) if t_text else math.nan)
        feats.append([_parse_float(csv_path, lineno, n, row[col[n]]) for n in feature_names])
        targets.append([_parse_float(csv_path, lineno, n, row[col[n]]) for n in TARGET_NAMES])
        r_text = row[col["reachable"]]
        if r_text not in ("", "0", "1"):
            raise DatasetError(f"{csv_path}:{lineno}: field 'reachable' must be 0, 1 or empty ({r_text[:40]!r})")
        reach.append(float(r_text) if r_text else math.nan)
        for c in extra:
            text = row[col[c]]
            if text and not _DIAG_RE.fullmatch(text):
                raise DatasetError(f"{csv_path}:{lineno}: field '{c}' is not a number ({text[:40]!r})")
            diag[c].append(float(text) if text else math.nan)
    return header, feats, targets, rp, sid, ts, reach, diag


def load_folder(folder: str | os.PathLike) -> Dataset:
    """Read a dataset folder, validating every row."""
    folder = Path(folder)
    csv_path = folder / "samples.csv"
    meta_path = folder / "meta.json"
    if not csv_path.is_file():
        raise DatasetError(f"{csv_path}: missing file")
    meta: dict = {}
    if meta_path.is_file():
        meta = _read_meta(meta_path)
        version = meta.get("schema_version")
        if version != SCHEMA_VERSION:
            raise DatasetError(f"{meta_path}: schema_version {version!r:.40}, this toolkit reads {SCHEMA_VERSION}")
    feature_set = _declared_feature_set(meta_path, meta)
    with csv_rows(csv_path) as reader:
        header, feats, targets, rp, sid, ts, reach, diag = _read_rows(csv_path, reader, feature_set.names)
    if not feats:
        raise DatasetError(f"{csv_path}: no samples")
    sample_id = np.asarray(sid, dtype=np.int64)
    if np.unique(sample_id).size != sample_id.size:
        raise DatasetError(f"{csv_path}: duplicate sample_id values")
    return Dataset(
        features=np.asarray(feats, dtype=np.float64),
        targets_m=np.asarray(targets, dtype=np.float64),
        rp_id=np.asarray(rp, dtype=np.int64),
        sample_id=sample_id,
        t_s=np.asarray(ts, dtype=np.float64),
        reachable=np.asarray(reach, dtype=np.float64),
        diagnostics={k: np.asarray(v, dtype=np.float64) for k, v in diag.items()},
        meta=meta,
        source=str(folder),
        feature_set=feature_set,
    )


def _declared_feature_set(meta_path: Path, meta: dict) -> FeatureSet:
    try:
        return feature_set_of(meta)
    except ValueError as exc:
        raise DatasetError(f"{meta_path}: 'feature_set' is not valid ({exc})") from None


@contextlib.contextmanager
def csv_rows(path: Path, delimiter: str = ",") -> Iterator:
    """A ``csv.reader`` over ``path`` (UTF-8); a read or CSV error in the body becomes one ``DatasetError`` line
    naming the file and the line."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh, delimiter=delimiter)
            try:
                yield reader
            except csv.Error as exc:  # e.g. a field over the csv module's size limit
                raise DatasetError(f"{path}:{reader.line_num}: {exc}") from None
            except UnicodeDecodeError as exc:
                raise DatasetError(f"{path}:{reader.line_num + 1}: not UTF-8 text (byte {exc.start} of the "
                                   "block read)") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc.strerror})") from None


def _atomic_write_text(path: Path, text: str) -> None:
    write_atomic(path, text, fsync=True)


def _format_value(v: float | int | None) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    fv = float(v)
    if math.isnan(fv):
        return ""
    return repr(fv)


class DatasetWriter:
    """Appends samples to a dataset folder, crash-safely.

    ``DatasetWriter.create(folder, meta, extra_columns)`` refuses a folder that already holds
    samples (its features: the ``feature_set`` the meta declares, else the default);
    ``DatasetWriter.resume(folder)`` reopens one, cutting a torn last line.
    """

    def __init__(self, folder: Path, header: list[str], meta: dict, next_sample_id: int, rows: int) -> None:
        self.folder = folder
        self.header = header
        self.meta = meta
        self.next_sample_id = next_sample_id
        self.rows = rows
        self._fh = (folder / "samples.csv").open("a", newline="")

    @classmethod
    def create(cls, folder: str | os.PathLike, meta: dict, extra_columns: tuple[str, ...] = ()) -> DatasetWriter:
        folder = Path(folder)
        csv_path = folder / "samples.csv"
        if csv_path.exists() and csv_path.stat().st_size > 0:
            raise DatasetError(f"{csv_path}: already holds samples (use --resume, or another folder)")
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe = folder / ".write_probe"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise DatasetError(f"{folder}: output folder is not writable ({exc.strerror})") from None
        feature_set = _declared_feature_set(folder / "meta.json", meta)
        core = core_columns(feature_set.names)
        header = list(core) + [c for c in extra_columns if c not in core]
        meta = {**meta, "schema_version": SCHEMA_VERSION, "columns": header}
        if feature_set != DEFAULT_FEATURE_SET:
            meta["feature_set"] = feature_set.to_dict()
        _atomic_write_text(folder / "meta.json", json.dumps(meta, indent=2, sort_keys=True))
        with csv_path.open("w", newline="") as fh:
            fh.write(",".join(header) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        return cls(folder, header, meta, next_sample_id=0, rows=0)

    @classmethod
    def resume(cls, folder: str | os.PathLike) -> DatasetWriter:
        folder = Path(folder)
        csv_path = folder / "samples.csv"
        meta_path = folder / "meta.json"
        if not csv_path.is_file() or not meta_path.is_file():
            raise DatasetError(f"{folder}: nothing to resume (samples.csv and meta.json needed)")
        meta = _read_meta(meta_path)
        if meta.get("schema_version") != SCHEMA_VERSION:
            raise DatasetError(
                f"{meta_path}: schema_version {meta.get('schema_version')!r}, this toolkit writes {SCHEMA_VERSION}"
            )
        data = csv_path.read_bytes()
        if data and not data.endswith(b"\n"):
            # The row in flight when the writer died: cut it, keep every whole row.
            cut = data.rfind(b"\n") + 1
            with csv_path.open("r+b") as fh:
                fh.truncate(cut)
                fh.flush()
                os.fsync(fh.fileno())
            data = data[:cut]
        try:
            lines = data.decode("utf-8").splitlines()
        except UnicodeDecodeError as exc:
            raise DatasetError(f"{csv_path}: not UTF-8 text (byte {exc.start})") from None
        if not lines:
            raise DatasetError(f"{csv_path}:1: empty file, expected a header row")
        header = next(csv.reader([lines[0]]))
        if header != meta.get("columns", header):
            raise DatasetError(f"{csv_path}:1: header does not match meta.json columns")
        next_id = 0
        rows = 0
        for lineno, row in enumerate(csv.reader(lines[1:]), start=2):
            if row:
                rows += 1
                next_id = max(next_id, _parse_int(csv_path, lineno, header[0], row[0]) + 1)
        return cls(folder, header, meta, next_sample_id=next_id, rows=rows)

    def append(self, row: dict, sample_id: int | None = None) -> int:
        """Write one sample; ``sample_id`` is assigned here (the next one), or given (a copy that keeps
        another dataset's ids: it must not be below the next one). Returns it."""
        sid = self.next_sample_id if sample_id is None else int(sample_id)
        if sid < self.next_sample_id:
            raise DatasetError(f"{self.folder / 'samples.csv'}: sample_id {sid} below the next free one "
                               f"({self.next_sample_id})")
        values = {**row, "sample_id": sid}
        unknown = set(values) - set(self.header)
        if unknown:
            raise DatasetError(f"{self.folder / 'samples.csv'}: unknown columns {sorted(unknown)}")
        buf = io.StringIO()
        buf.write(",".join(_format_value(values.get(c)) for c in self.header))
        buf.write("\n")
        self._fh.write(buf.getvalue())
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.next_sample_id = sid + 1
        self.rows += 1
        return sid

    def update_meta(self, **fields) -> None:
        self.meta.update(fields)
        _atomic_write_text(self.folder / "meta.json", json.dumps(self.meta, indent=2, sort_keys=True))

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_dataset(folder: str | os.PathLike, ds: Dataset, meta: dict) -> None:
    """Write a whole in-memory dataset as a folder (used by converters and the direct sampler)."""
    extra = tuple(ds.diagnostics)
    if ds.feature_set != DEFAULT_FEATURE_SET:
        meta = {**meta, "feature_set": ds.feature_set.to_dict()}
    with DatasetWriter.create(folder, meta, extra) as w:
        for i in range(len(ds)):
            row = {
                "rp_id": int(ds.rp_id[i]),
                "t_s": float(ds.t_s[i]),
                "reachable": None if math.isnan(ds.reachable[i]) else int(ds.reachable[i]),
            }
            row.update(zip(ds.feature_names, ds.features[i].tolist(), strict=True))
            row.update(zip(TARGET_NAMES, ds.targets_m[i].tolist(), strict=True))
            row.update({k: float(v[i]) for k, v in ds.diagnostics.items()})
            w.append(row)
