"""A clock whose waits are cut into short steps, for moves watched on a lockstep clock.

Every guarded motion waits through a :class:`drivers.base.Clock`; this view keeps each single
wait no longer than the devices' reading period allows.
"""

from __future__ import annotations

from drivers.base import Clock


class SteppedClock:
    """A view of a clock whose ``sleep`` waits in steps of at most ``max_step_s``.

    On a lockstep simulated clock every ``sleep`` is one cycle of every device emulator: a 50 ms
    sleep would be a single CAN broadcast after 50 ms (the stale limit), so waits are cut into
    steps as short as a real board's broadcast period allows readings to be. On a real clock it
    only costs a few more wake-ups.
    """

    def __init__(self, clock: Clock, max_step_s: float) -> None:
        self.clock = clock
        self.max_step_s = float(max_step_s)

    def now(self) -> float:
        return self.clock.now()

    def sleep(self, dt_s: float) -> None:
        remaining = float(dt_s)
        while remaining > 1e-12:
            step = min(self.max_step_s, remaining)
            self.clock.sleep(step)
            remaining -= step
