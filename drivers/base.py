"""Device lifecycle, error hierarchy, the Clock protocol and timestamped readings.

Every driver in the toolkit shares these: a device is connected, made active (allowed to move),
and falls into ``FAULT`` when its transport or the device itself reports a problem. Time is a
dependency: drivers and controllers wait only through a ``Clock``, so a simulation can advance
its world in lockstep while hardware uses the monotonic clock.
"""

from __future__ import annotations

import enum
import logging
import threading
import time
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar, runtime_checkable

log = logging.getLogger(__name__)

T = TypeVar("T")


class DeviceError(Exception):
    """Base of every error a device or its driver raises."""


class DeviceTimeout(DeviceError):
    """The device did not answer within the allowed time."""


class ProtocolError(DeviceError):
    """Bytes or frames on the wire do not follow the protocol (bad CRC, bad length, bad field)."""


class DeviceFault(DeviceError):
    """The device reports a fault (crash, bus-off, hardware error) or is in the FAULT state."""


class StaleReadingError(DeviceTimeout):
    """A reading is missing or older than the allowed age: never handed back as if fresh."""


class LimitError(DeviceError):
    """A command lies outside the limits of the device profile and was refused."""


class NotConnectedError(DeviceError):
    """The device must be connected (or active) for this call."""


class DeviceState(enum.Enum):
    DISCONNECTED = "disconnected"
    CONNECTED = "connected"
    ACTIVE = "active"
    FAULT = "fault"


@runtime_checkable
class Clock(Protocol):
    """Where time comes from. ``now()`` is monotonic seconds; ``sleep(dt)`` waits ``dt`` seconds."""

    def now(self) -> float: ...

    def sleep(self, dt_s: float) -> None: ...


class MonotonicClock:
    """The wall clock of a real robot: ``time.monotonic`` and ``time.sleep``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s)


class ManualClock:
    """A clock that only moves when told to: for tests, and as the base of lockstep simulation.

    ``sleep`` advances the time and runs the registered tick callbacks, so a simulated world
    stepped by the callbacks advances exactly as much as the caller waited.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)
        self._lock = threading.RLock()
        self._listeners: list = []

    def now(self) -> float:
        return self._t

    def add_listener(self, fn) -> None:
        """``fn(t_now_s)`` is called after every advance."""
        self._listeners.append(fn)

    def advance(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot advance a clock by a negative time ({dt_s} s)")
        with self._lock:
            self._t += dt_s
            t = self._t
        for fn in list(self._listeners):
            fn(t)

    def sleep(self, dt_s: float) -> None:
        self.advance(max(0.0, dt_s))


@dataclass(frozen=True, slots=True)
class Reading(Generic[T]):
    """A value with the time it was measured (``Clock`` seconds) and a per-source sequence number."""

    value: T
    timestamp: float
    sequence: int

    def age(self, now_s: float) -> float:
        return now_s - self.timestamp


class Device:
    """Lifecycle shared by drivers: ``connect()`` / ``activate()`` / ``close()`` and a context manager.

    Subclasses implement ``_open()`` and ``_close()``; ``_activate()`` is optional (power on, enable
    torque). A fault moves the device to ``FAULT``; ``recover()`` tries to go back to ``CONNECTED``.
    """

    name: str = "device"

    def __init__(self) -> None:
        self._state = DeviceState.DISCONNECTED
        self._fault_reason: str | None = None

    @property
    def state(self) -> DeviceState:
        return self._state

    @property
    def fault_reason(self) -> str | None:
        return self._fault_reason

    @property
    def is_connected(self) -> bool:
        return self._state in (DeviceState.CONNECTED, DeviceState.ACTIVE, DeviceState.FAULT)

    def connect(self) -> None:
        if self.is_connected:
            return
        self._open()
        self._state = DeviceState.CONNECTED
        log.debug("%s connected", self.name)

    def activate(self) -> None:
        self.require_connected()
        if self._state is DeviceState.FAULT:
            raise DeviceFault(f"{self.name}: cannot activate while in fault ({self._fault_reason})")
        self._activate()
        self._state = DeviceState.ACTIVE

    def deactivate(self) -> None:
        if self._state is DeviceState.ACTIVE:
            self._deactivate()
            self._state = DeviceState.CONNECTED

    def close(self) -> None:
        if self._state is DeviceState.DISCONNECTED:
            return
        try:
            if self._state is DeviceState.ACTIVE:
                self._deactivate()
        finally:
            self._close()
            self._state = DeviceState.DISCONNECTED
            log.debug("%s closed", self.name)

    def fault(self, reason: str) -> None:
        if self._state is not DeviceState.FAULT:
            log.warning("%s fault: %s", self.name, reason)
        self._state = DeviceState.FAULT
        self._fault_reason = reason

    def recover(self) -> None:
        """Clear a fault once its cause is gone; subclasses check the device in ``_recover``."""
        if self._state is DeviceState.FAULT:
            self._recover()
            self._state = DeviceState.CONNECTED
            self._fault_reason = None

    def require_connected(self) -> None:
        if not self.is_connected:
            raise NotConnectedError(f"{self.name}: not connected")

    def require_active(self) -> None:
        if self._state is DeviceState.FAULT:
            raise DeviceFault(f"{self.name}: in fault ({self._fault_reason})")
        if self._state is not DeviceState.ACTIVE:
            raise NotConnectedError(f"{self.name}: not active (state {self._state.value})")

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # hooks
    def _open(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError

    def _activate(self) -> None:
        pass

    def _deactivate(self) -> None:
        pass

    def _recover(self) -> None:
        pass


class MotionInterlock:
    """The collision guard's interlock at a motion driver: while inhibited, every move is refused.

    Mixed into a :class:`Device` that has ``stop()``; its move methods check ``_inhibit`` before
    anything reaches the wire, so a tripped guard blocks the robot whatever the caller does.
    """

    name: str
    _inhibit: str | None = None

    @property
    def motion_inhibited(self) -> str | None:
        """Why every move is refused (``None``: motion allowed)."""
        return self._inhibit

    def inhibit_motion(self, reason: str, stop: bool = True) -> None:
        """Refuse every move until :meth:`release_motion`; with ``stop`` the robot is held where it is."""
        self._inhibit = str(reason) or "inhibited"
        log.warning("%s: motion inhibited: %s", self.name, self._inhibit)
        if stop and self.is_connected:  # type: ignore[attr-defined]
            self.stop()  # type: ignore[attr-defined]

    def release_motion(self) -> None:
        if self._inhibit is not None:
            log.info("%s: motion released (was: %s)", self.name, self._inhibit)
        self._inhibit = None
