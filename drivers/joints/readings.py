"""The reading cache of a joint bus: the latest timestamped position of every joint, and staleness.

A joint whose latest position is older than ``config.stale_after_s`` (or that has none) is stale:
:meth:`ReadingCache.positions` raises :class:`~drivers.base.StaleReadingError` rather than hand it back.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any

from drivers.base import Clock, Reading, StaleReadingError
from drivers.joints.protocol import Listener


class ReadingCache:
    """Latest positions per joint, their sequence numbers, the listeners, and the staleness rule.

    The host class provides ``name``, ``clock``, ``config.stale_after_s``, ``_specs``, ``stats``,
    ``spec(name)``, ``require_connected()`` and ``_service()`` (bring the cache up to date).
    """

    name: str
    clock: Clock
    config: Any
    stats: Counter[str]
    _specs: Mapping[str, Any]
    #: how a position reaches the cache, for the "no position ... yet" message ("received", "read")
    reading_verb = "received"

    def _init_readings(self) -> None:
        self._lock = threading.RLock()
        self._latest: dict[str, Reading[float]] = {}
        self._seq: dict[str, int] = dict.fromkeys(self._specs, 0)
        self._listeners: list[Listener] = []

    def _reset_readings(self) -> None:
        self._latest.clear()
        self._seq = dict.fromkeys(self._specs, 0)

    def _store(self, name: str, value_deg: float, t_s: float) -> Reading[float]:
        """A new position of ``name`` (call with ``_lock`` held where threads receive)."""
        seq = self._seq[name] + 1
        self._seq[name] = seq
        r = Reading(value_deg, t_s, seq)
        self._latest[name] = r
        return r

    def _publish(self, updates: Iterable[tuple[str, Reading[float]]]) -> None:
        updates = list(updates)
        for fn in self._listeners:
            for name, r in updates:
                fn(name, r)

    def add_listener(self, fn: Listener) -> None:
        """``fn(name, reading)`` runs for every new joint position (in the thread that received it)."""
        self._listeners.append(fn)

    def _check_names(self, names: Iterable[str] | None) -> list[str]:
        if names is None:
            return list(self._specs)
        if isinstance(names, str):
            names = [names]
        out = list(names)
        for n in out:
            self.spec(n)  # type: ignore[attr-defined]
        return out

    def _age_ok(self, name: str, now: float) -> bool:
        r = self._latest.get(name)
        return r is not None and now - r.timestamp <= self.config.stale_after_s

    def latest(self, name: str) -> Reading[float] | None:
        """The latest position of ``name``, however old (diagnostics)."""
        self.spec(name)  # type: ignore[attr-defined]
        self._service()  # type: ignore[attr-defined]
        with self._lock:
            return self._latest.get(name)

    def is_stale(self, name: str) -> bool:
        self.require_connected()  # type: ignore[attr-defined]
        self.spec(name)  # type: ignore[attr-defined]
        self._service()  # type: ignore[attr-defined]
        with self._lock:
            return not self._age_ok(name, self.clock.now())

    def position(self, name: str) -> Reading[float]:
        """The latest position of ``name`` in degrees; :class:`StaleReadingError` if it is too old."""
        return self.positions([name])[name]

    def positions(self, names: Iterable[str] | None = None) -> dict[str, Reading[float]]:
        self.require_connected()  # type: ignore[attr-defined]
        wanted = self._check_names(names)
        self._service()  # type: ignore[attr-defined]
        now = self.clock.now()
        limit_s = self.config.stale_after_s
        out: dict[str, Reading[float]] = {}
        with self._lock:
            for n in wanted:
                r = self._latest.get(n)
                if r is None:
                    self.stats["stale_reads"] += 1
                    raise StaleReadingError(f"{self.name}: no position {self.reading_verb} yet for joint '{n}'")
                age = now - r.timestamp
                if age > limit_s:
                    self.stats["stale_reads"] += 1
                    raise StaleReadingError(
                        f"{self.name}: joint '{n}' position is {age * 1e3:.1f} ms old (limit {limit_s * 1e3:.0f} ms)"
                    )
                out[n] = r
        return out

    def _stale_among(self, names: Iterable[str]) -> list[str]:
        now = self.clock.now()
        with self._lock:
            return [n for n in names if not self._age_ok(n, now)]
