"""Bringing motion devices back after a fault: stop every robot, clear crashes, recover, re-activate.

Used after a device error and before a motion starts; waits on the clock (a bus-off or a crash
passes) and for fresh joint readings, and gives up with a :class:`MotionError` after a timeout.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from controller.motion.devices import MotionDevices
from controller.motion.errors import MotionError
from controller.motion.sections import Sections, untimed
from controller.motion.settings import MotionCounts, MotionSettings, MotionTally
from drivers.base import Clock, DeviceError, DeviceState, StaleReadingError

log = logging.getLogger(__name__)


def crashed(placer: Any) -> bool:
    fn = getattr(placer, "crashed", None)
    return bool(fn()) if callable(fn) else False


class DeviceRecovery:
    """Stops and recovers the devices of a :class:`MotionDevices`."""

    def __init__(self, devices: MotionDevices, clock: Clock, settings: MotionSettings | None = None, *,
                 counts_of: Callable[[], MotionCounts] | None = None, section: Sections = untimed) -> None:
        self.dev = devices
        self.clock = clock
        self.settings = settings or MotionSettings()
        own = MotionTally()
        self.counts_of = counts_of or (lambda: own)  # where recoveries are counted (the owner's record)
        self.section = section

    def stop_all(self) -> None:
        """Stop every robot where it is (a failing stop is logged: the others still stop)."""
        for what, fn in (("joints", self.dev.joints.stop), ("placer", self.dev.placer.stop)):
            try:
                fn()
            except DeviceError as exc:
                log.warning("stopping the %s failed: %s", what, exc)

    def recover(self) -> None:
        """Bring every faulted device back (waiting out a bus-off or a crash), re-activate it, and wait
        for fresh joint readings."""
        clock, s = self.clock, self.settings
        deadline = clock.now() + s.recover_timeout_s
        with self.section("bus"):
            for dev in self.dev.devices():
                while True:
                    try:
                        if dev is self.dev.placer and crashed(dev):
                            dev.clear_crash()
                        if getattr(dev, "state", DeviceState.ACTIVE) is DeviceState.FAULT:
                            dev.recover()
                        if getattr(dev, "state", DeviceState.ACTIVE) is not DeviceState.ACTIVE:
                            dev.activate()
                            self.counts_of().recoveries += 1
                        break
                    except DeviceError as exc:
                        if clock.now() >= deadline:
                            raise MotionError(f"{getattr(dev, 'name', dev)}: did not recover: {exc}") from None
                        clock.sleep(s.recover_poll_s)
            while True:
                try:
                    self.dev.joints.positions()
                    break
                except StaleReadingError as exc:
                    if clock.now() >= deadline:
                        raise MotionError(f"joint readings stay stale: {exc}") from None
                    clock.sleep(s.fresh_poll_s)

    def ensure_active(self) -> None:
        """Every device connected, and active (recovered where it is not)."""
        for dev in self.dev.devices():
            state = getattr(dev, "state", DeviceState.ACTIVE)
            if state is DeviceState.DISCONNECTED:
                raise MotionError(f"{getattr(dev, 'name', dev)}: not connected")
        self.recover()
