"""A pyserial URL handler, ``fuzz://<key>``: an in-memory serial line whose far side is a Python object.

More in ``docs/modules.md`` (section ``tools.fuzzing.protocol_fuzz``).
"""

from __future__ import annotations

import itertools
import urllib.parse
from dataclasses import dataclass, field

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

_WIRES: dict[str, Wire] = {}
_keys = itertools.count(1)
_PACKAGE = "tools.fuzzing"


class Wire:
    """The device side of a ``fuzz://`` line. Subclasses answer in :meth:`on_write`."""

    def __init__(self) -> None:
        self.rx = bytearray()  # bytes waiting for the host
        self.url: str | None = None

    def on_write(self, data: bytes) -> None:
        pass

    def before_read(self) -> None:
        """Called before every host read (a wire may let late bytes arrive here)."""

    def after_reset(self) -> None:
        """Called after the host flushed its input buffer."""

    def take(self, size: int) -> bytes:
        self.before_read()
        if size is None or size <= 0:  # as pyserial: nothing is read for a size of 0 or less
            return b""
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out


@dataclass
class ReplyPlan:
    """What happens to each of the next replies: 'ok', 'drop', 'cut', 'corrupt', 'wide', 'split', 'pad'."""

    steps: list[str] = field(default_factory=list)

    def next(self) -> str:
        return self.steps.pop(0) if self.steps else "ok"


def register(wire: Wire) -> str:
    """Make ``wire`` reachable as ``fuzz://<key>``; returns the URL."""
    if _PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(_PACKAGE)
    key = f"w{next(_keys)}"
    _WIRES[key] = wire
    wire.url = f"fuzz://{key}"
    return wire.url


def unregister(wire: Wire) -> None:
    if wire.url is not None:
        _WIRES.pop(wire.url.split("://", 1)[1], None)


class Serial(SerialBase):
    """The host side of a ``fuzz://`` line (pyserial's ``SerialBase`` interface)."""

    def open(self) -> None:
        if self.is_open:
            raise SerialException("port is already open")
        if self._port is None:
            raise SerialException("port must be configured before it can be used")
        parts = urllib.parse.urlsplit(self._port)
        wire = _WIRES.get(parts.netloc)
        if parts.scheme != "fuzz" or wire is None:
            raise SerialException(f"no fuzz wire registered for {self._port!r}")
        self._wire = wire
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _reconfigure_port(self, *args, **kwargs) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self._wire.before_read()
        return len(self._wire.rx)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        return self._wire.take(size)

    def write(self, data) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        data = bytes(data)
        self._wire.on_write(data)
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        self._wire.rx.clear()
        self._wire.after_reset()

    def reset_output_buffer(self) -> None:
        pass
