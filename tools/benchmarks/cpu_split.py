"""Where a benchmark's CPU goes: exclusive CPU seconds per part, from wrapping the functions of each part.

``CpuSplit(PARTS)`` wraps the named functions (``module:Class.method``) for the duration of a
``with`` block; a call charges its CPU time (``time.process_time``: every thread of this process,
so the renderer's own threads count) to its part, minus what nested wrapped calls charged to
theirs. What no part claims is ``other``. The wrapping costs about a microsecond a call.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import time
from collections.abc import Iterable


class CpuSplit:
    def __init__(self, parts: Iterable[tuple[str, str]]) -> None:
        self.parts = list(parts)  # (part, "module:Qualified.name")
        self.cpu_s: dict[str, float] = {part: 0.0 for part, _ in self.parts}
        self.calls: dict[str, int] = {part: 0 for part, _ in self.parts}
        self._undo: list[tuple[object, str, object]] = []
        self._stack: list[float] = []  # CPU time charged by nested calls, per open frame
        self._t0 = 0.0
        self.total_s = 0.0

    def _wrap(self, part: str, fn):
        split = self

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            t0 = time.process_time()
            split._stack.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                nested = split._stack.pop()
                dt = time.process_time() - t0
                split.cpu_s[part] += dt - nested
                split.calls[part] += 1
                if split._stack:
                    split._stack[-1] += dt

        return wrapper

    def __enter__(self) -> CpuSplit:
        for part, target in self.parts:
            mod_name, _, qual = target.partition(":")
            owner = importlib.import_module(mod_name)
            *path, attr = qual.split(".")
            for name in path:
                owner = getattr(owner, name)
            # a method a class inherits is wrapped on that class only (its bases and siblings keep theirs)
            inherited = isinstance(owner, type) and attr not in owner.__dict__
            original = inspect.getattr_static(owner, attr) if isinstance(owner, type) else getattr(owner, attr)
            fn = original.__func__ if isinstance(original, staticmethod) else original
            wrapped = self._wrap(part, fn)
            setattr(owner, attr, staticmethod(wrapped) if isinstance(original, staticmethod) else wrapped)
            self._undo.append((owner, attr, None if inherited else original))
        self._t0 = time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.total_s += time.process_time() - self._t0
        for owner, attr, original in reversed(self._undo):
            if original is None:
                delattr(owner, attr)  # it was inherited: the base's shows through again
            else:
                setattr(owner, attr, original)
        self._undo.clear()

    def split(self) -> dict[str, float]:
        """CPU seconds per part and ``other`` (the rest of the block's CPU time)."""
        out = {part: 0.0 for part, _ in self.parts}
        for part, _ in self.parts:
            out[part] = self.cpu_s[part]
        out["other"] = max(0.0, self.total_s - sum(self.cpu_s.values()))
        return out
