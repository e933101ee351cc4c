"""What the reach steers to: the target a source reports at each tick, a fixed target, and the estimate filter.

``TargetEstimate`` (status, position, the classifier's verdict, the hand's offset), the ``TargetSource``
protocol, ``FixedTarget`` (a point given directly) and ``TargetFilter`` (gate, median, alpha-beta tracker).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from controller.reach.config import ReachError


@dataclass(frozen=True)
class TargetEstimate:
    """What a target source says at one tick.

    ``status``: "ok" (``position_m`` usable), "not_seen", "extrapolation" (the localiser's input is
    outside its training range), "unsteady" (too few agreeing estimates yet). ``reachable``: the
    classifier's verdict (None: no classifier); ``probability``: its output; ``fresh``: a new
    measurement came in this tick; ``out_of_reach``: the classifier is below its abort threshold;
    ``hand_offset_m``: where the cameras see the hand less where the nominal arm model puts it
    (root frame, m; None until the hand has been seen steadily). ``sigma_m`` (3,) and ``radius_m``:
    the localiser's calibrated per-axis standard error and the radius holding 95 % of its errors
    for this estimate (None from a localiser without a calibration); ``look``: which look of the
    object (from which head pose) the estimate comes from, 0 the first.
    """

    status: str
    position_m: np.ndarray | None = None
    reachable: bool | None = None
    probability: float | None = None
    fresh: bool = False
    t_s: float = float("nan")
    out_of_reach: bool = False  # the classifier is sure enough that it is out of reach to stop a reach
    hand_offset_m: np.ndarray | None = None  # seen minus nominal hand position (HandCorrection), if known
    sigma_m: np.ndarray | None = None
    radius_m: float | None = None
    look: int = 0

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.position_m is not None


class TargetSource(Protocol):
    def poll(self, now_s: float, joints_deg: Mapping[str, float]) -> TargetEstimate: ...


class FixedTarget:
    """A target given directly (root frame, m): no vision, no classifier."""

    def __init__(self, position_m: Sequence[float]) -> None:
        p = np.asarray(position_m, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ReachError(f"target must be 3 finite coordinates in metres, got {list(position_m)!r}")
        self.position_m = p

    def poll(self, now_s: float, joints_deg: Mapping[str, float]) -> TargetEstimate:
        return TargetEstimate("ok", self.position_m.copy(), None, None, True, now_s)


class TargetFilter:
    """Robust tracking of a noisy position estimate.

    Each measurement first passes an outlier gate (farther than ``gate_m`` from the prediction is
    rejected, unless ``reset_after`` such rejections come in a row: the object really moved, and
    the filter restarts there); the median of the last ``window`` accepted measurements, each moved
    to the present with the tracked velocity (so that a moving object's median does not lag), then
    feeds an alpha-beta tracker (position and velocity), whose speed is capped at ``max_speed_m_s``.
    ``estimate(t)`` predicts to time ``t``.
    """

    def __init__(
        self,
        window: int = 5,
        gate_m: float = 0.03,
        reset_after: int = 4,
        alpha: float = 0.5,
        beta: float = 0.08,
        max_speed_m_s: float = 0.15,
        min_count: int = 3,
    ) -> None:
        if window < 1 or reset_after < 1 or min_count < 1:
            raise ReachError("TargetFilter: window, reset_after and min_count must be >= 1")
        if not (0 < alpha <= 1 and 0 <= beta < 2 and gate_m > 0 and max_speed_m_s >= 0):
            raise ReachError("TargetFilter: need 0 < alpha <= 1, 0 <= beta < 2, gate_m > 0, max_speed_m_s >= 0")
        self.window, self.gate_m, self.reset_after = int(window), float(gate_m), int(reset_after)
        self.alpha, self.beta = float(alpha), float(beta)
        self.max_speed_m_s, self.min_count = float(max_speed_m_s), int(min_count)
        self.reset()

    def reset(self) -> None:
        self._recent: deque[tuple[float, np.ndarray]] = deque(maxlen=self.window)
        self._rejected: list[tuple[float, np.ndarray]] = []
        self.x: np.ndarray | None = None
        self.v = np.zeros(3)
        self.t: float | None = None
        self.accepted = 0
        self.rejected = 0

    @property
    def count(self) -> int:
        return len(self._recent)

    @property
    def steady(self) -> bool:
        return self.x is not None and len(self._recent) >= self.min_count

    def estimate(self, t_s: float) -> np.ndarray | None:
        if self.x is None or self.t is None:
            return None
        return self.x + self.v * max(0.0, t_s - self.t)

    def update(self, p_m: np.ndarray, t_s: float) -> bool:
        """Feed a measurement; False if it was gated out."""
        p = np.asarray(p_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            return False
        pred = self.estimate(t_s)
        if pred is not None and float(np.linalg.norm(p - pred)) > self.gate_m:
            self._rejected.append((t_s, p))
            self.rejected += 1
            if len(self._rejected) < self.reset_after:
                return False
            # several in a row agree elsewhere: restart from them
            rejected = list(self._rejected)
            self.reset()
            for tq, q in rejected:
                self._recent.append((tq, q))
            self.x = np.median(np.array([q for _, q in rejected]), axis=0)
            self.t = t_s
            self.accepted = len(rejected)
            return True
        self._rejected.clear()
        self._recent.append((t_s, p))
        self.accepted += 1
        med = np.median(np.array([q + self.v * (t_s - tq) for tq, q in self._recent]), axis=0)
        if self.x is None or self.t is None:
            self.x, self.t = med, t_s
            return True
        dt = max(t_s - self.t, 1e-6)
        pred = self.x + self.v * dt
        r = med - pred
        self.x = pred + self.alpha * r
        self.v = self.v + (self.beta / dt) * r
        sp = float(np.linalg.norm(self.v))
        if sp > self.max_speed_m_s > 0:
            self.v *= self.max_speed_m_s / sp
        elif self.max_speed_m_s == 0:
            self.v[:] = 0.0
        self.t = t_s
        return True

