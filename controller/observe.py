"""What the controller tells an onlooker while it works: a small observer protocol, no viewer in it.

The collection loop (and the reach demo) call these methods at the moments a person watching would
care about; a viewer, a recorder or a test implements the ones it needs (``Observer`` does nothing
for every event, so a subclass overrides only those). The same calls happen on hardware and in
simulation: nothing here knows what sits behind the drivers. Times are on the collecting clock.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ControllerObserver(Protocol):
    def on_move(self, t_s: float, moves: Sequence[Any]) -> None:
        """Trajectories (``PlannedMove``, humanoid then placer) about to be executed."""

    def on_tick(self, t_s: float, humanoid_deg: Mapping[str, float], placer_deg: Mapping[str, float] | None,
                guard: Any | None) -> None:
        """The measured encoders on a control tick, and the guard's verdict (``GuardStatus``) if it watched."""

    def on_stereo(self, t_s: float, images_bgr: Mapping[str, np.ndarray], detections: Mapping[str, Any]) -> None:
        """A stereo pair read for a sample, with the detections (``Detection`` per eye; missing if not run)."""

    def on_sample(self, t_s: float, sample: Any) -> None:
        """A stored sample (``controller.collect.Sample``): its row (features) and label."""

    def on_reject(self, t_s: float, reason: str) -> None:
        """An attempt that stored nothing, and why (one of ``REJECTION_REASONS``)."""

    def on_fault(self, t_s: float, message: str) -> None:
        """A device fault (the loop recovers from it)."""

    def on_estimate(self, t_s: float, position_m: np.ndarray, std_m: np.ndarray | None,
                    pixels: Mapping[str, tuple[float, float]] | None = None) -> None:
        """A localiser's estimate of the object (root frame), its spread, and where it falls in each image."""


class Observer:
    """A :class:`ControllerObserver` that ignores every event (subclass and override what you need)."""

    def on_move(self, t_s, moves) -> None:
        return None

    def on_tick(self, t_s, humanoid_deg, placer_deg, guard) -> None:
        return None

    def on_stereo(self, t_s, images_bgr, detections) -> None:
        return None

    def on_sample(self, t_s, sample) -> None:
        return None

    def on_reject(self, t_s, reason) -> None:
        return None

    def on_fault(self, t_s, message) -> None:
        return None

    def on_estimate(self, t_s, position_m, std_m, pixels=None) -> None:
        return None
