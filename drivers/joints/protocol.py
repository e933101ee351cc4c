"""``Joints``: what a controller may ask of a joint bus (CAN boards, a Dynamixel chain, or several).

Positions are timestamped :class:`~drivers.base.Reading` s in degrees; a stale one raises instead of
being handed back. Moves are checked against the joint limits before anything reaches the wire.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Protocol, runtime_checkable

from drivers.base import Reading

Listener = Callable[[str, Reading], None]


class JointLimitsLike(Protocol):
    """The part of a joint spec that the limit policy reads (degrees, degrees per second)."""

    min_deg: float
    max_deg: float
    max_speed_deg_s: float


@runtime_checkable
class Joints(Protocol):
    """A set of named joints: latest positions, limit-checked moves, waiting and stopping."""

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    def limits_deg(self, name: str) -> tuple[float, float]: ...

    def max_speed_deg_s(self, name: str) -> float: ...

    def position(self, name: str) -> Reading[float]: ...

    def positions(self, names: Iterable[str] | None = None) -> dict[str, Reading[float]]: ...

    def latest(self, name: str) -> Reading[float] | None: ...

    def is_stale(self, name: str) -> bool: ...

    def move_to(
        self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None = None
    ) -> None: ...

    def motion_done(self, names: Iterable[str] | None = None) -> bool: ...

    def wait_until_done(
        self, names: Iterable[str] | None = None, timeout_s: float = 10.0, poll_s: float = 0.01
    ) -> bool: ...

    def stop(self, names: Iterable[str] | None = None) -> None: ...
