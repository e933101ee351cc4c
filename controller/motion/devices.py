"""What a guarded motion drives: the humanoid's joints (whole and per bus), the placer and a clock.

A small structural interface, so the collection's device set and the reach demo's workcell both
serve; nothing here knows whether a device is simulated.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from drivers.base import Clock


class MotionDevices(Protocol):
    """``joints``: the humanoid's joints (``positions``, ``move_to``, ``motion_done``, ``stop``,
    ``wait_until_done``, ``joint_names``); ``buses``: the same joints per bus (set points without a
    read-back, the motion interlock); ``placer``: a :class:`drivers.katana.PlacerArm`."""

    clock: Clock
    joints: Any
    buses: Mapping[str, Any]
    placer: Any

    def devices(self) -> list[Any]:
        """Every motion driver (each bus, then the placer)."""
        ...


@dataclass
class DeviceSet:
    """A :class:`MotionDevices` built from the parts of a workcell."""

    clock: Clock
    joints: Any
    buses: Mapping[str, Any]
    placer: Any

    @classmethod
    def from_workcell(cls, wc: Any) -> DeviceSet:
        return cls(clock=wc.clock, joints=wc.humanoid.joints, buses=dict(wc.humanoid.buses), placer=wc.placer)

    def devices(self) -> list[Any]:
        return [*self.buses.values(), self.placer]
