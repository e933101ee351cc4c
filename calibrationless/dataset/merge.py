"""Merge dataset folders (parts) into one dataset folder, each part once and in the order given.

Rows are copied as text, so every value keeps the bytes its part wrote; ``sample_id`` is renumbered from 0,
``rp_id`` is offset so that reference points of different parts stay apart, and per-part columns are appended.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from calibrationless.dataset.format import SCHEMA_VERSION, DatasetError, _parse_int, _read_meta, csv_rows
from calibrationless.files import write_atomic


@dataclass(frozen=True)
class DatasetPart:
    """One part to merge: its folder and the values of the columns it adds to every one of its rows."""

    folder: Path
    columns: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class MergedPart:
    """Where a part's rows landed: ``sample_id`` in [sample_lo, sample_hi), ``rp_id`` in [rp_lo, rp_hi)."""

    folder: Path
    sample_lo: int
    sample_hi: int
    rp_lo: int
    rp_hi: int


def _csv_line(values: Sequence[str]) -> str:
    # the parts hold numbers only (checked by the dataset writer), so no field needs quoting
    return ",".join(values) + "\n"


def merge_parts(
    parts: Sequence[DatasetPart],
    out_dir: str | os.PathLike,
    meta: Mapping,
    row_files: Sequence[str] = (),
) -> list[MergedPart]:
    """Write ``out_dir/samples.csv`` from ``parts`` (same header each), ``meta.json`` from ``meta`` (plus the schema
    version and columns), and each of ``row_files`` (a CSV with a header and one line per sample, e.g. the
    simulator's truth) concatenated in the same order. ``samples.csv`` is renamed into place last: a merge that
    dies leaves no dataset behind. Raises DatasetError naming the part and line that do not fit."""
    if not parts:
        raise DatasetError("merge: no parts")
    out_dir = Path(out_dir)
    target = out_dir / "samples.csv"
    if target.exists() and target.stat().st_size > 0:
        raise DatasetError(f"{target}: already holds samples (choose another output folder)")
    added = list(parts[0].columns)
    for part in parts:
        if list(part.columns) != added:
            raise DatasetError(f"{part.folder}: adds columns {list(part.columns)}, the first part {added}")
        meta_path = part.folder / "meta.json"
        if meta_path.is_file() and _read_meta(meta_path).get("schema_version") != SCHEMA_VERSION:
            raise DatasetError(f"{meta_path}: schema_version is not {SCHEMA_VERSION}")
    out_dir.mkdir(parents=True, exist_ok=True)
    header: list[str] | None = None
    merged: list[MergedPart] = []
    tmp = out_dir / "samples.csv.tmp"
    with tmp.open("w", encoding="utf-8", newline="") as fh:
        next_sid = 0
        next_rp = 0
        for part in parts:
            csv_path = part.folder / "samples.csv"
            if not csv_path.is_file():
                raise DatasetError(f"{csv_path}: missing file")
            with csv_rows(csv_path) as reader:
                part_header = next(reader, None)
                if part_header is None:
                    raise DatasetError(f"{csv_path}:1: empty file, expected a header row")
                if header is None:
                    header = part_header
                    clash = [c for c in added if c in header]
                    if clash:
                        raise DatasetError(f"{csv_path}:1: already has the columns {clash} a merge adds")
                    fh.write(_csv_line([*header, *added]))
                elif part_header != header:
                    raise DatasetError(f"{csv_path}:1: header differs from the first part's")
                i_sid, i_rp = header.index("sample_id"), header.index("rp_id")
                extra = [str(int(part.columns[c])) for c in added]
                lo, rp_max = next_sid, -1
                for lineno, row in enumerate(reader, start=2):
                    if not row:
                        continue
                    if len(row) != len(header):
                        raise DatasetError(f"{csv_path}:{lineno}: {len(row)} fields, header has {len(header)}")
                    rp = _parse_int(csv_path, lineno, "rp_id", row[i_rp])
                    if rp < 0:
                        raise DatasetError(f"{csv_path}:{lineno}: field 'rp_id' must be >= 0 ({rp})")
                    rp_max = max(rp_max, rp)
                    row[i_sid] = str(next_sid)
                    row[i_rp] = str(next_rp + rp)
                    fh.write(_csv_line([*row, *extra]))
                    next_sid += 1
            merged.append(MergedPart(part.folder, lo, next_sid, next_rp, next_rp + rp_max + 1))
            next_rp += rp_max + 1
        fh.flush()
        os.fsync(fh.fileno())
    for name in row_files:
        _concat_row_file(name, merged, out_dir)
    assert header is not None
    write_atomic(out_dir / "meta.json", json.dumps({**meta, "schema_version": SCHEMA_VERSION,
                                                    "columns": [*header, *added]}, indent=2, sort_keys=True),
                 fsync=True)
    os.replace(tmp, target)
    return merged


def _concat_row_file(name: str, merged: Sequence[MergedPart], out_dir: Path) -> None:
    """``name`` of every part concatenated under one header; each part must have one line per sample."""
    tmp = out_dir / f"{name}.tmp"
    header: str | None = None
    with tmp.open("w", encoding="utf-8", newline="") as fh:
        for part in merged:
            path = part.folder / name
            try:
                lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
            except FileNotFoundError:
                raise DatasetError(f"{path}: missing file") from None
            except (OSError, UnicodeDecodeError) as exc:
                raise DatasetError(f"{path}: cannot read ({exc})") from None
            if not lines:
                raise DatasetError(f"{path}:1: empty file, expected a header row")
            if header is None:
                header = lines[0]
                fh.write(header)
            elif lines[0] != header:
                raise DatasetError(f"{path}:1: header differs from the first part's")
            body = [ln for ln in lines[1:] if ln.strip()]
            if len(body) != part.sample_hi - part.sample_lo:
                raise DatasetError(f"{path}: {len(body)} rows for {part.sample_hi - part.sample_lo} samples")
            fh.writelines(ln if ln.endswith("\n") else ln + "\n" for ln in body)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, out_dir / name)
