"""The toolkit's files on disk: written atomically, and JSON read back with one-line errors.

A write goes to a temporary file beside the target that is then renamed over it, so a reader (or a crash) never
sees half a file; a read names the file, and the line where the JSON breaks, in the error it raises.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def write_atomic(path: str | os.PathLike, data: str | bytes, fsync: bool = False) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` through ``path.tmp`` renamed over it; ``fsync``: flush to disk
    before the rename, so that after a power cut the file is the old one or the new one, whole."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
        if fsync:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def read_json(path: str | os.PathLike, error: type[Exception], what: str = "file") -> Any:
    """The JSON document at ``path``; raises ``error`` with one line naming the file (and line) on any failure."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except ValueError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None


def check_header(raw: Any, source: str, error: type[Exception], expected: Mapping[str, Any]) -> dict:
    """``raw`` as a JSON object whose ``expected`` fields (format name, version, ...) hold exactly these values;
    raises ``error`` naming the source and the first field that does not."""
    if not isinstance(raw, dict):
        raise error(f"{source}: top level must be a JSON object")
    for key, want in expected.items():
        if raw.get(key) != want:
            raise error(f"{source}: field '{key}' must be {want!r}, got {raw.get(key)!r}")
    return raw
