"""Waiting for a joint bus's motion to end: ``motion_done`` polled through the ``Clock``.

One unanswered poll is not the end of the wait: it is asked again until the deadline, and only then
does the timeout surface.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

from drivers.base import Clock, DeviceTimeout


class DoneWaiting:
    """``wait_until_done`` over the host's ``motion_done``, ``_check_names``, ``clock`` and ``stats``."""

    clock: Clock
    stats: Counter[str]

    def wait_until_done(
        self, names: Iterable[str] | None = None, timeout_s: float = 10.0, poll_s: float = 0.01
    ) -> bool:
        """Poll ``motion_done`` through the clock; False if ``timeout_s`` passes first."""
        wanted = self._check_names(names)  # type: ignore[attr-defined]
        deadline = self.clock.now() + timeout_s
        while True:
            try:
                if self.motion_done(wanted):  # type: ignore[attr-defined]
                    return True
                last_error: DeviceTimeout | None = None
            except DeviceTimeout as exc:
                last_error = exc
                self.stats["done_poll_timeouts"] += 1
            if self.clock.now() >= deadline:
                if last_error is not None:
                    raise last_error
                return False
            self.clock.sleep(poll_s)
