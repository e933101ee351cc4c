"""Small 3-vector helpers for the reach: the root frame's up, a fast cross product, the angle of two units.

Shared by the arm model, the solver and the phase machine; plain numpy, no robot in it.
"""

from __future__ import annotations

import math

import numpy as np

UP = np.array([0.0, 0.0, 1.0])  # +z of the root frame


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of 3-vectors (or rows of (N, 3) arrays); ``np.cross`` is slow on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """The angle (deg) between two unit vectors."""
    return math.degrees(math.acos(float(np.clip(np.dot(u, v), -1.0, 1.0))))
