"""The limit policy of a joint bus: every target, speed and direct step checked before it is sent.

Out of limits is refused (``LimitError``) or clamped, per ``config.limit_policy`` ("refuse", "clamp");
a position-direct step is judged as a speed over the time since the previous set point.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

from drivers.base import LimitError, Reading

log = logging.getLogger(__name__)

LIMIT_POLICIES = ("refuse", "clamp")
DIRECT_MIN_PERIOD_S = 0.01  # the shortest interval a position-direct step is judged over
DIRECT_SPEED_TOLERANCE = 1.05
DIRECT_RESTART_S = 0.5  # a set point older than this: the next step is judged from the measured position


class LimitPolicy:
    """Target and speed resolution against the joint specs (``min_deg``, ``max_deg``, ``max_speed_deg_s``).

    The host class provides ``name``, ``config.limit_policy``, ``_specs``, ``stats``, ``spec(name)``,
    ``_latest`` (the reading cache) and ``_direct_last`` (joint -> (set point deg, time s)).
    """

    name: str
    config: Any
    stats: Counter[str]
    _specs: Mapping[str, Any]
    _latest: Mapping[str, Reading[float]]
    _direct_last: dict[str, tuple[float, float]]

    def _refuses(self) -> bool:
        return self.config.limit_policy == "refuse"

    def _resolve_speed(self, name: str, speeds: Mapping[str, float] | float | None) -> float:
        spec = self._specs[name]
        if speeds is None:
            v = spec.max_speed_deg_s
        elif isinstance(speeds, Mapping):
            v = speeds.get(name, spec.max_speed_deg_s)
        else:
            v = speeds
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise LimitError(f"{self.name}: speed for '{name}' is not a number: {v!r}") from None
        if not math.isfinite(v) or v <= 0:
            raise LimitError(f"{self.name}: speed for '{name}' must be a positive finite number, got {v}")
        if v > spec.max_speed_deg_s:
            if self._refuses():
                raise LimitError(
                    f"{self.name}: speed {v:g} deg/s for '{name}' exceeds its limit {spec.max_speed_deg_s:g} deg/s"
                )
            self.stats["clamped"] += 1
            log.warning("%s: speed for '%s' clamped %g -> %g deg/s", self.name, name, v, spec.max_speed_deg_s)
            v = spec.max_speed_deg_s
        return v

    def _resolve_target(self, name: str, target: object) -> float:
        spec = self.spec(name)  # type: ignore[attr-defined]
        try:
            t = float(target)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise LimitError(f"{self.name}: target for '{name}' is not a number: {target!r}") from None
        if not math.isfinite(t):
            raise LimitError(f"{self.name}: target for '{name}' is {t} (must be finite)")
        if t < spec.min_deg or t > spec.max_deg:
            if self._refuses():
                raise LimitError(
                    f"{self.name}: target {t:g} deg for '{name}' is outside [{spec.min_deg:g}, {spec.max_deg:g}] deg"
                )
            clamped = min(max(t, spec.min_deg), spec.max_deg)
            self.stats["clamped"] += 1
            log.warning("%s: target for '%s' clamped %g -> %g deg", self.name, name, t, clamped)
            t = clamped
        return t

    def _checked_moves(
        self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None
    ) -> list[tuple[str, float, float]]:
        """(joint, target deg, speed deg/s) of every move, each checked; nothing is sent on an error."""
        if not isinstance(targets_deg, Mapping):
            raise TypeError(f"{self.name}: move_to takes a mapping of joint name -> degrees")
        try:
            plan = [(n, self._resolve_target(n, t), self._resolve_speed(n, speeds_deg_s))
                    for n, t in targets_deg.items()]
            if isinstance(speeds_deg_s, Mapping):
                for n in speeds_deg_s:
                    self.spec(n)  # type: ignore[attr-defined]
        except LimitError:
            self.stats["limit_refusals"] += 1
            raise
        return plan

    def _checked_steps(
        self, targets_deg: Mapping[str, float], now: float, resolution_deg: Mapping[str, float]
    ) -> list[tuple[str, float]]:
        """(joint, set point deg) of a position-direct step: inside the limits, and no faster than the
        joint's limit judged from the previous set point (or the measured position) over the time since
        it, never less than ``DIRECT_MIN_PERIOD_S``. Remembers the set points it passes."""
        plan = []
        try:
            for n, target in targets_deg.items():
                t = self._resolve_target(n, target)
                spec = self._specs[n]
                prev = self._direct_last.get(n)
                if prev is None or now - prev[1] > DIRECT_RESTART_S:
                    ref, dt = self._latest[n].value, DIRECT_MIN_PERIOD_S
                else:
                    ref, dt = prev[0], max(now - prev[1], DIRECT_MIN_PERIOD_S)
                max_step = spec.max_speed_deg_s * dt * DIRECT_SPEED_TOLERANCE + resolution_deg[n]
                if abs(t - ref) > max_step:
                    if self._refuses():
                        raise LimitError(
                            f"{self.name}: step of {t - ref:+.3f} deg for '{n}' in {dt * 1e3:.0f} ms exceeds "
                            f"{spec.max_speed_deg_s:g} deg/s"
                        )
                    self.stats["clamped"] += 1
                    t = ref + math.copysign(max_step, t - ref)
                plan.append((n, t))
        except LimitError:
            self.stats["limit_refusals"] += 1
            raise
        for n, t in plan:
            self._direct_last[n] = (t, now)
        return plan
