"""Speeds for a move left to the servos' own profiles that still follows the joint-space line.

Every motor gets the speed that makes it arrive when the longest move does, so the path is the
straight line in joint space that the collision guard checked.
"""

from __future__ import annotations

from collections.abc import Mapping


def synchronised_speeds(now_deg: Mapping[str, float], target_deg: Mapping[str, float],
                        caps_deg_s: Mapping[str, float], min_speed_deg_s: float = 1.0) -> dict[str, float]:
    """Per-motor speeds that make every motor arrive together, at most its cap on the longest move
    and at least ``min_speed_deg_s`` (the controller's slowest useful speed)."""
    dur = 0.0
    for m, cap in caps_deg_s.items():
        dur = max(dur, abs(target_deg[m] - now_deg[m]) / cap)
    if dur <= 0.0:
        return dict.fromkeys(caps_deg_s, min_speed_deg_s)
    return {m: max(min_speed_deg_s, abs(target_deg[m] - now_deg[m]) / dur) for m in caps_deg_s}
