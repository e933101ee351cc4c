"""Fault settings of an emulated device, read from a profile table with one-line errors.

A device's faults are a frozen dataclass (seeded rates, scheduled events); this module checks the
rates and turns a profile table (``[sim.faults.<device>]``) into one, naming the field at fault.
"""

from __future__ import annotations

from dataclasses import fields
from typing import ClassVar, Self


class FaultTable:
    """Mixin for a frozen fault dataclass: ``RATES`` are probabilities in [0, 1], ``TABLE`` names
    the profile table in errors."""

    RATES: ClassVar[tuple[str, ...]] = ()
    TABLE: ClassVar[str] = "faults"

    def __post_init__(self) -> None:
        for name in self.RATES:
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{type(self).__name__}.{name} must be within [0, 1], got {v}")

    @classmethod
    def from_dict(cls, table: dict, where: str | None = None) -> Self:
        """From a profile table (``[sim.faults.<device>]``); errors name the field."""
        return cls(**fault_kwargs(cls, table, where or cls.TABLE))


def fault_kwargs(cls, table: dict, where: str) -> dict:
    """Checked keyword arguments for a frozen fault dataclass from a profile table."""
    if not isinstance(table, dict):
        raise ValueError(f"{where}: must be a table, got {type(table).__name__}")
    types = {f.name: str(f.type) for f in fields(cls)}
    out = {}
    for key, value in table.items():
        if key not in types:
            raise ValueError(f"{where}.{key}: unknown field (known: {', '.join(types)})")
        kind = types[key]
        if "tuple" in kind:
            if not isinstance(value, (list, tuple)):
                raise ValueError(f"{where}.{key}: must be a list, got {value!r}")
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        elif value is None and "None" in kind:
            pass
        elif "float" in kind:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{where}.{key}: must be a number, got {value!r}")
            value = float(value)
        elif "int" in kind and (isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"{where}.{key}: must be an integer, got {value!r}")
        out[key] = value
    try:
        cls(**out)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return out


