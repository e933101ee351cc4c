"""Every fuzz target by name, imported lazily (a target's module may need optional parts)."""

from __future__ import annotations

import importlib

from tools.fuzzing.engine import Target

# module -> the TARGETS tuple it defines
MODULES = (
    "tools.fuzzing.wire_can",
    "tools.fuzzing.wire_katana",
    "tools.fuzzing.wire_dynamixel",
    "tools.fuzzing.files",
    "tools.fuzzing.cli",
)


def target_classes() -> dict[str, type[Target]]:
    out: dict[str, type[Target]] = {}
    for mod_name in MODULES:
        mod = importlib.import_module(mod_name)
        for cls in mod.TARGETS:
            out[cls.name] = cls
    return out


def select(names: list[str] | None) -> dict[str, type[Target]]:
    """Targets by exact name or group prefix (``slcan`` selects ``slcan.parse``, ``slcan.host``, ...)."""
    every = target_classes()
    if not names:
        return every
    out: dict[str, type[Target]] = {}
    for n in names:
        hits = {k: v for k, v in every.items() if k == n or k.startswith(n + ".") or k.startswith(n)}
        if not hits:
            raise KeyError(f"no fuzz target {n!r} (known: {', '.join(every)})")
        out.update(hits)
    return out
