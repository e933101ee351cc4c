"""Why a guarded motion did not happen: a refused or unfinished move, or no safe way on.

``MoveRefused`` is an outcome the caller counts and gets over; ``MotionError`` means the robots
cannot be moved safely any more (no safe retreat, a device that does not come back).
"""

from __future__ import annotations


class MotionError(RuntimeError):
    """The robots cannot go on moving safely (no safe retreat, a device that does not recover)."""


class MoveRefused(Exception):
    """A move that did not happen or did not finish; ``reason`` names why (a rejection reason)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason
