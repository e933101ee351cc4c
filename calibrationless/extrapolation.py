"""How far a dataset's features fall outside a model's scaling limits, said out loud.

A localiser scales every feature with fixed limits; a row outside them is extrapolation. This
counts such rows, says which features are out and by how much, and names the preset that fits.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from calibrationless.features import ScalingLimits


@dataclass(frozen=True)
class FeatureExcess:
    """One feature's rows outside the limits, and the farthest one's distance past them."""

    name: str
    n_rows: int
    max_excess: float  # in the feature's own unit (px or deg)
    max_excess_of_span: float  # the same, as a share of the limits' span


@dataclass(frozen=True)
class ExtrapolationReport:
    scaling: str
    n_rows: int
    n_outside: int
    features: tuple[FeatureExcess, ...]  # most rows first
    recommended: str | None = None  # the candidate preset with the fewest rows outside, where better
    recommended_outside: int | None = None
    candidates: dict[str, int] = field(default_factory=dict)

    @property
    def share(self) -> float:
        return self.n_outside / self.n_rows if self.n_rows else 0.0

    def lines(self, what: str = "rows", *, trained: bool = False) -> list[str]:
        """The console text: empty when nothing is outside (``trained``: the limits are a model's)."""
        if not self.n_outside:
            return []
        worst = ", ".join(
            f"{f.name} {f.n_rows} (up to {f.max_excess:.3g} past, {100 * f.max_excess_of_span:.1f}% of its span)"
            for f in self.features[:4]
        )
        more = f" and {len(self.features) - 4} more features" if len(self.features) > 4 else ""
        out = [
            f"{self.n_outside} of {self.n_rows} {what} ({100 * self.share:.0f}%) lie outside the '{self.scaling}' "
            f"scaling limits: {worst}{more}"
        ]
        if self.recommended is not None:
            advice = "a model trained with --scaling" if trained else "--scaling"
            out.append(f"{advice} {self.recommended} fits better: {self.recommended_outside} of {self.n_rows} "
                       f"{what} outside")
        return out

    def to_dict(self) -> dict:
        return {
            "scaling": self.scaling,
            "n_rows": self.n_rows,
            "n_outside": self.n_outside,
            "features": [f.__dict__ for f in self.features],
            "recommended": self.recommended,
            "candidates": dict(self.candidates),
        }


def _outside(limits: ScalingLimits, features: np.ndarray) -> np.ndarray:
    return limits.extrapolation_mask(features) if len(features) else np.zeros(0, dtype=bool)


def extrapolation_report(
    limits: ScalingLimits, features: np.ndarray, candidates: Iterable[tuple[str, ScalingLimits]] = ()
) -> ExtrapolationReport:
    """Rows of ``features`` outside ``limits``, per feature; the best of ``candidates`` (by name, as
    ``--scaling`` takes it) is recommended only where it leaves fewer rows outside."""
    f = np.atleast_2d(np.asarray(features, dtype=np.float64))
    lo = np.asarray(limits.feature_min, dtype=np.float64)
    hi = np.asarray(limits.feature_max, dtype=np.float64)
    below = np.where(f < lo, lo - f, 0.0)
    above = np.where(f > hi, f - hi, 0.0)
    excess = np.maximum(below, above)
    per_feature = []
    for j, name in enumerate(limits.feature_names):
        n = int(np.count_nonzero(excess[:, j] > 0))
        if n:
            worst = float(excess[:, j].max())
            per_feature.append(FeatureExcess(name, n, worst, worst / float(hi[j] - lo[j])))
    per_feature.sort(key=lambda e: (-e.n_rows, -e.max_excess_of_span))
    n_outside = int(np.count_nonzero(_outside(limits, f)))
    counts: dict[str, int] = {}
    for name, cand in candidates:
        if len(cand.feature_names) == f.shape[1]:
            counts[name] = int(np.count_nonzero(_outside(cand, f)))
    best = min(counts, key=lambda k: counts[k]) if counts else None
    recommended = best if best is not None and counts[best] < n_outside else None
    return ExtrapolationReport(
        scaling=limits.name,
        n_rows=int(f.shape[0]),
        n_outside=n_outside,
        features=tuple(per_feature),
        recommended=recommended,
        recommended_outside=counts[recommended] if recommended is not None else None,
        candidates=counts,
    )
