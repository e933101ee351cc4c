"""Where a benchmark's result goes: one JSON file per benchmark in the output folder.

Shared by ``bench`` (one benchmark) and the ``bench all`` summary, so neither imports the other.
"""

from __future__ import annotations

import json
from pathlib import Path


def write_json(out_dir: Path, name: str, result: dict) -> Path:
    """Write ``result`` to ``out_dir/<name>.json`` (sorted keys, numpy scalars as floats); returns the path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    path.write_text(json.dumps(result, indent=2, sort_keys=True, default=float))
    return path
