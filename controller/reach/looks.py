"""Looking again before a reach commits: the looks of one target and their inverse-variance fusion.

``Look`` is one steady estimate from one head pose with its calibrated sigma and 95 % radius; ``fuse_looks``
weighs the looks' estimates per axis by 1 / sigma^2 and gives the fused estimate with its sigma and radius.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Look:
    """One look at the target: the steady estimate (root, m), its calibrated per-axis sigma (m) and the
    radius holding 95 % of the localiser's errors (m), when, and the head's joints (deg)."""

    position_m: np.ndarray
    sigma_m: np.ndarray
    radius_m: float
    t_s: float
    head_deg: dict[str, float] = field(default_factory=dict)

    def brief(self) -> dict:
        return {"position_m": [float(v) for v in self.position_m],
                "sigma_mm": [1000.0 * float(v) for v in self.sigma_m],
                "radius_mm": 1000.0 * self.radius_m, "t_s": self.t_s, "head_deg": dict(self.head_deg)}


@dataclass(frozen=True)
class FusedLooks:
    """The looks' estimates fused by inverse-variance weighting per axis."""

    position_m: np.ndarray
    sigma_m: np.ndarray
    radius_m: float
    looks: int


def fuse_looks(looks: Sequence[Look]) -> FusedLooks:
    """Per axis ``p = sum(w_i p_i) / sum(w_i)``, ``w_i = 1 / sigma_i^2``, ``sigma = 1 / sqrt(sum(w_i))``; the
    radius scales with ``|sigma|`` as each look's does (its radius over its ``|sigma|``, the calibration's
    factor, averaged).

    This treats the looks' errors as independent. Errors of one model from nearby head poses are partly
    shared, so the fused sigma is a lower bound of the truth: the looks are made from head poses far
    enough apart to decorrelate them as far as the workspace allows (``VisionConfig.relook_neck_shares``).
    """
    if not looks:
        raise ValueError("fuse_looks: no looks")
    p = np.array([lk.position_m for lk in looks], dtype=float)
    s = np.array([lk.sigma_m for lk in looks], dtype=float)
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"fuse_looks: every sigma must be finite and > 0 (got {s.tolist()})")
    w = 1.0 / (s * s)
    sigma = 1.0 / np.sqrt(w.sum(axis=0))
    position = (w * p).sum(axis=0) / w.sum(axis=0)
    factor = float(np.mean([lk.radius_m / float(np.linalg.norm(lk.sigma_m)) for lk in looks]))
    return FusedLooks(position, sigma, factor * float(np.linalg.norm(sigma)), len(looks))
