"""What the collection loop may use of a workcell: its drivers and configuration, nothing simulated.

:class:`CollectionDevices` is built from an opened workcell and is also the guarded motion's
device set (clock, joints, buses, placer).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.collect.config import CollectError
from drivers.base import Clock


@dataclass
class CollectionDevices:
    """The drivers and configuration the loop uses: nothing else of a workcell (no simulated host).

    ``joints``: the humanoid's joints (``positions``, ``move_to``, ``motion_done``, ``stop``,
    ``joint_names``); ``buses``: the same joints per bus (for streaming set points without a
    read-back); ``placer``: a :class:`drivers.katana.PlacerArm`; ``stereo``: a
    :class:`drivers.camera.StereoCamera`; ``limits``: the profile's joint limits.
    """

    clock: Clock
    joints: Any
    buses: Mapping[str, Any]
    placer: Any
    stereo: Any
    limits: Mapping[str, Any]
    root_T_placer_base: np.ndarray
    model: str
    placer_model: str
    profile_name: str
    image_size_px: tuple[int, int] = (640, 480)

    @classmethod
    def from_workcell(cls, wc: Any) -> CollectionDevices:
        if wc.placer is None:
            raise CollectError(f"profile {wc.profile.name!r} has no [placer]: a collection needs one")
        if wc.stereo is None:
            raise CollectError(f"profile {wc.profile.name!r} has no [stereo] camera pair")
        size = (640, 480)
        fmt = getattr(wc, "granted_formats", {}).get(getattr(wc.profile.stereo, "left", "left"))
        if fmt is not None:
            size = (int(fmt.width_px), int(fmt.height_px))
        return cls(
            clock=wc.clock,
            joints=wc.humanoid.joints,
            buses=dict(wc.humanoid.buses),
            placer=wc.placer,
            stereo=wc.stereo,
            limits=dict(wc.limits),
            root_T_placer_base=np.asarray(wc.root_T_placer_base, dtype=float).copy(),
            model=wc.model,
            placer_model=wc.placer_model,
            profile_name=wc.profile.name,
            image_size_px=size,
        )

    def devices(self) -> list[Any]:
        return [*self.buses.values(), self.placer]

