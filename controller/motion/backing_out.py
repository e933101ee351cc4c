"""Watching a move that starts inside a collision margin: it may back out, but never close in.

A move away from a near body (a retreat, a retrace) starts inside its margin; the guard then stops
it only on a pair that gets closer than it started, by more than a small tolerance.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from controller.safety import START_VIOLATION_TOLERANCE_M, CollisionGuard


class BackingOutWatch:
    """The clearances (distance less margin, m) a move started with, and which pair closes in since."""

    def __init__(self, guard: CollisionGuard, humanoid_deg: Mapping[str, float], placer_deg: Mapping[str, float],
                 tolerance_m: float = START_VIOLATION_TOLERANCE_M) -> None:
        self.guard = guard
        self.tolerance_m = float(tolerance_m)
        self.start_clearance_m = self.clearance_m(humanoid_deg, placer_deg)

    def clearance_m(self, humanoid_deg: Mapping[str, float], placer_deg: Mapping[str, float]) -> np.ndarray:
        return self.guard.distances(humanoid_deg, placer_deg)[0] - self.guard.margins_m

    def closing_pair(self, humanoid_deg: Mapping[str, float], placer_deg: Mapping[str, float]
                     ) -> tuple[str, str] | None:
        """The pair, inside its margin, nearest to closing in more than it started (None: backing out)."""
        d = self.clearance_m(humanoid_deg, placer_deg)
        bad = (d < 0.0) & (d < np.minimum(self.start_clearance_m, 0.0) - self.tolerance_m)
        if not np.any(bad):
            return None
        k = int(np.argmin(np.where(bad, d, np.inf)))
        return tuple(self.guard.pairs[k])  # type: ignore[return-value]
