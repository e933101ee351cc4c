"""Small 3-vector helpers for the reach: the root frame's up, a fast cross product, the angle of two units.

Shared by the arm model, the solver and the phase machine; plain numpy, no robot in it.
"""

from __future__ import annotations

import math

import numpy as np

UP = np.array([0.0, 0.0, 1.0])  # +z of the root frame


def angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """The angle (deg) between two unit vectors."""
    return math.degrees(math.acos(float(np.clip(np.dot(u, v), -1.0, 1.0))))
