"""The faults an emulated CAN bus of MC4 boards can be given: silent boards, bus-off, lost and late frames."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


class FaultConfigError(ValueError):
    """A fault-injection field is invalid; the message names it."""


@dataclass(frozen=True)
class CanFaultConfig:
    """What goes wrong on the emulated bus, reproducibly for a seed.

    ``bus_off`` and ``silent`` are explicit schedules (clock seconds); the ``*_mean_interval_s``
    fields add random events at exponentially distributed intervals (None = none).
    """

    seed: int = 0
    frame_loss: float = 0.0
    delay_s: float = 0.0
    delay_jitter_s: float = 0.0
    bus_off: tuple[tuple[float, float], ...] = ()
    bus_off_mean_interval_s: float | None = None
    bus_off_duration_s: float = 0.2
    silent: tuple[tuple[int, float, float], ...] = ()
    silent_mean_interval_s: float | None = None
    silent_duration_s: float = 0.2

    def __post_init__(self) -> None:
        _check_faults(self, "can_faults")

    @property
    def any(self) -> bool:
        return bool(
            self.frame_loss
            or self.delay_s
            or self.delay_jitter_s
            or self.bus_off
            or self.silent
            or self.bus_off_mean_interval_s
            or self.silent_mean_interval_s
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "can_faults") -> CanFaultConfig:
        if not isinstance(data, Mapping):
            raise FaultConfigError(f"{where}: must be a table")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise FaultConfigError(f"{where}.{unknown[0]}: unknown field (known: {', '.join(sorted(known))})")
        kw = dict(data)
        try:
            if "bus_off" in kw:
                kw["bus_off"] = tuple((float(a), float(b)) for a, b in kw["bus_off"])
            if "silent" in kw:
                kw["silent"] = tuple((int(a), float(b), float(c)) for a, b, c in kw["silent"])
        except (TypeError, ValueError) as exc:
            raise FaultConfigError(f"{where}: bad schedule ({exc})") from None
        try:
            return cls(**kw)
        except FaultConfigError as exc:
            msg = str(exc)
            if msg.startswith("can_faults."):
                msg = where + msg[len("can_faults") :]
            raise FaultConfigError(msg) from None


def _check_faults(f: CanFaultConfig, where: str) -> None:
    def num(name: str, lo: float, hi: float = math.inf, optional: bool = False) -> None:
        v = getattr(f, name)
        if optional and v is None:
            return
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi) or not math.isfinite(v):
            raise FaultConfigError(f"{where}.{name}: must be a number in [{lo}, {hi}], got {v!r}")

    if isinstance(f.seed, bool) or not isinstance(f.seed, int):
        raise FaultConfigError(f"{where}.seed: must be an integer, got {f.seed!r}")
    num("frame_loss", 0.0, 1.0)
    num("delay_s", 0.0, 10.0)
    num("delay_jitter_s", 0.0, 10.0)
    num("bus_off_duration_s", 0.0, 3600.0)
    num("silent_duration_s", 0.0, 3600.0)
    num("bus_off_mean_interval_s", 1e-3, optional=True)
    num("silent_mean_interval_s", 1e-3, optional=True)
    for i, item in enumerate(f.bus_off):
        if len(item) != 2 or item[1] < 0:
            raise FaultConfigError(f"{where}.bus_off[{i}]: must be (start_s, duration_s >= 0), got {item!r}")
    for i, item in enumerate(f.silent):
        if len(item) != 3 or not 1 <= item[0] <= 15 or item[2] < 0:
            raise FaultConfigError(f"{where}.silent[{i}]: must be (address 1..15, start_s, duration_s), got {item!r}")
