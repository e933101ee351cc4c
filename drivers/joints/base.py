"""``JointsBase``: the part of every joint bus that does not depend on its wire.

It holds the joint specs, the reading cache and staleness, the limit policy, the checks before a move
(faults, activation, interlock, stale joints) and waiting; a driver adds only its transport.
"""

from __future__ import annotations

import enum
import logging
from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any

from drivers.base import Clock, Device, DeviceError, LimitError, MonotonicClock, MotionInterlock, StaleReadingError
from drivers.joints.limits import LimitPolicy
from drivers.joints.readings import ReadingCache
from drivers.joints.waiting import DoneWaiting

log = logging.getLogger(__name__)


class JointsBase(ReadingCache, LimitPolicy, DoneWaiting, MotionInterlock, Device):
    """Named joints with specs (``min_deg``, ``max_deg``, ``max_speed_deg_s``) behind the ``Joints`` protocol.

    Subclasses implement the transport: ``_open``/``_close`` (and the other lifecycle hooks),
    ``_service()`` (bring the readings up to date), ``move_to``, ``move_direct``, ``motion_done``,
    ``stop``; they may refuse faulted joints in :meth:`_refuse_faulted` and finish the checks before a
    move in :meth:`_before_move`.
    """

    #: the enum of control modes the driver's ``set_control_mode`` takes (with ``POSITION`` and ``DIRECT``)
    control_modes: type[enum.IntEnum]

    def __init__(self, config: Any, specs: Mapping[str, Any], clock: Clock | None, name: str) -> None:
        super().__init__()
        self.config = config
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.name = name
        self._specs: dict[str, Any] = dict(specs)
        self._inhibit: str | None = None
        self._direct_last: dict[str, tuple[float, float]] = {}
        self.stats: Counter[str] = Counter()
        self._init_readings()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self._specs)

    def spec(self, name: str) -> Any:
        try:
            return self._specs[name]
        except KeyError:
            raise KeyError(f"{self.name}: no joint named '{name}' (known: {', '.join(self._specs)})") from None

    def limits_deg(self, name: str) -> tuple[float, float]:
        s = self.spec(name)
        return (s.min_deg, s.max_deg)

    def max_speed_deg_s(self, name: str) -> float:
        return self.spec(name).max_speed_deg_s

    def _service(self) -> None:
        """Bring the reading cache up to date (a driver that receives in a thread has nothing to do)."""

    def _deactivate(self) -> None:
        # the joints keep their position loop (an idle head would fall): stop them where they are,
        # and the driver refuses commands from now on
        try:
            self.stop()  # type: ignore[attr-defined]
        except DeviceError as exc:
            log.warning("%s: stop on deactivate failed: %s", self.name, exc)

    # ------------------------------------------------------------ checks before a move
    def _refuse_faulted(self, names: list[str]) -> None:
        """Raise ``DeviceFault`` when one of ``names`` is in a fault state the device reports."""

    def _before_move(self, names: list[str]) -> None:
        """The driver's last word before a move of ``names`` goes out (all other checks passed)."""

    def _check_can_move(self, names: Iterable[str]) -> None:
        names = list(names)
        self._refuse_faulted(names)
        self.require_active()
        if self._inhibit is not None:
            self.stats["inhibited_refusals"] += 1
            raise LimitError(f"{self.name}: motion is inhibited ({self._inhibit})")
        self._service()
        stale = self._stale_among(names)
        if stale:
            self.stats["stale_refusals"] += 1
            raise StaleReadingError(f"{self.name}: refusing to move joint(s) with stale positions: {', '.join(stale)}")
        self._before_move(names)

    def _control_mode_of(self, mode: Any) -> Any:
        try:
            return self.control_modes(mode)
        except ValueError:
            raise ValueError(f"{self.name}: unknown control mode {mode!r}") from None

    def _checked_direct(
        self, targets_deg: Mapping[str, float], modes: Mapping[str, Any], resolution_deg: Mapping[str, float]
    ) -> list[tuple[str, float]]:
        """The checked set points of a ``move_direct``: every joint in DIRECT mode (per ``modes``), able
        to move, each step inside its limits and speed."""
        if not isinstance(targets_deg, Mapping):
            raise TypeError(f"{self.name}: move_direct takes a mapping of joint name -> degrees")
        names = list(targets_deg)
        for n in names:
            self.spec(n)
            if modes.get(n) is not self.control_modes.DIRECT:
                raise DeviceError(f"{self.name}: joint '{n}' is not in DIRECT mode; set_control_mode(DIRECT) first")
        self._check_can_move(names)
        return self._checked_steps(targets_deg, self.clock.now(), resolution_deg)
