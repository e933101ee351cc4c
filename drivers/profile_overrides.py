"""Profile overrides: changes to a profile's tables given as ``section.field = value`` pairs.

``load_profile(name, overrides={"joints.head.bitrate": 500000})`` and the commands' ``--set
joints.head.bitrate=500000`` both come here; a dotted key names nested tables, a mapping merges.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any


class OverrideError(ValueError):
    """An override that cannot apply; the message is one line naming the key."""


def parse_value(text: str) -> Any:
    """A ``--set`` value as TOML reads it (``500000``, ``true``, ``[1, 2]``, ``"x"``); else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignments(items: Iterable[str]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` -> ``{"a.b": 1, "c": "x"}`` (what ``--set`` collects)."""
    out: dict[str, Any] = {}
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise OverrideError(f"--set {item!r}: expected key=value (a dotted key such as joints.head.bitrate)")
        out[key] = parse_value(value.strip())
    return out


def _merge(base: dict, extra: Mapping[str, Any]) -> None:
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = copy.deepcopy(dict(v)) if isinstance(v, Mapping) else copy.deepcopy(v)


def apply_overrides(raw: Mapping[str, Any], overrides: Mapping[str, Any] | None) -> dict:
    """A copy of the parsed profile ``raw`` with ``overrides`` applied (dotted keys name nested tables)."""
    out = copy.deepcopy(dict(raw))
    for key, value in (overrides or {}).items():
        parts = str(key).split(".")
        if not all(parts):
            raise OverrideError(f"override {key!r}: empty part in the dotted key")
        table = out
        for i, part in enumerate(parts[:-1]):
            nxt = table.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise OverrideError(f"override {key!r}: {'.'.join(parts[: i + 1])} is a value, not a table")
            table = nxt
        last = parts[-1]
        if isinstance(value, Mapping) and isinstance(table.get(last), dict):
            _merge(table[last], value)
        else:
            table[last] = copy.deepcopy(dict(value)) if isinstance(value, Mapping) else copy.deepcopy(value)
    return out
