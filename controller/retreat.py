"""The ways back to the safe poses after a guard stop: both robots together, the placer first, the
humanoid first; each a list of stages of synchronised (humanoid, placer) moves, not yet checked."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from controller.guard_verdicts import GuardError
from controller.trajectory import MotionLimits, PlannedMove, TrajectoryError, plan, plan_synchronised

Stages = list[tuple[PlannedMove, PlannedMove]]


@dataclass(frozen=True)
class RetreatEnds:
    """Where each robot starts (its current position) and ends (its safe pose), in its limits' joint order."""

    h_start: np.ndarray
    h_goal: np.ndarray
    p_start: np.ndarray
    p_goal: np.ndarray


def retreat_ends(
    humanoid_limits: MotionLimits,
    placer_limits: MotionLimits,
    h_now: Mapping[str, float],
    p_now: Mapping[str, float],
    safe,
) -> RetreatEnds:
    """From rest at ``h_now`` / ``p_now`` to ``safe`` (a ``SafePoses``); joints the safe poses do not
    name stay where they are. :class:`GuardError` when a joint's current position is missing."""
    h_goal = _goal(humanoid_limits, h_now, safe.humanoid_deg, "humanoid")
    p_goal = _goal(placer_limits, p_now, safe.placer_deg, "placer")
    h_start = _goal(humanoid_limits, h_now, {}, "humanoid")
    p_start = _goal(placer_limits, p_now, {}, "placer")
    return RetreatEnds(h_start, h_goal, p_start, p_goal)


def retreat_candidates(
    humanoid_limits: MotionLimits, placer_limits: MotionLimits, ends: RetreatEnds
) -> list[tuple[str, Stages]]:
    """The strategies in the order they are tried: together, the placer first, the humanoid first."""
    h_start, h_goal, p_start, p_goal = ends.h_start, ends.h_goal, ends.p_start, ends.p_goal

    def move(lim, a, b, label):
        return plan(lim, a, b, label=label)

    candidates: list[tuple[str, Stages]] = []
    try:
        both = plan_synchronised([
            move(humanoid_limits, h_start, h_goal, "humanoid retreat"),
            move(placer_limits, p_start, p_goal, "placer retreat"),
        ])
        candidates.append(("together", [(both[0], both[1])]))
        hold_h0 = move(humanoid_limits, h_start, h_start, "humanoid hold")
        hold_p1 = move(placer_limits, p_goal, p_goal, "placer hold")
        hold_p0 = move(placer_limits, p_start, p_start, "placer hold")
        hold_h1 = move(humanoid_limits, h_goal, h_goal, "humanoid hold")
        pm = move(placer_limits, p_start, p_goal, "placer retreat")
        hm = move(humanoid_limits, h_start, h_goal, "humanoid retreat")
        candidates.append(("placer first", [(hold_h0, pm), (hm, hold_p1)]))
        candidates.append(("humanoid first", [(hm, hold_p0), (hold_h1, pm)]))
    except TrajectoryError as exc:
        raise GuardError(f"retreat: cannot plan to the safe poses: {exc}") from None
    return candidates


def complete_pose(pose: Mapping[str, float], names: Sequence[str]) -> dict[str, float]:
    missing = [n for n in names if n not in pose and not n.startswith("eyes_")]
    if missing:
        raise GuardError(f"retreat: no current position of joint(s) {', '.join(missing)}")
    return {n: float(pose.get(n, 0.0)) for n in names}


def _goal(limits: MotionLimits, now: Mapping[str, float], safe: Mapping[str, float], robot: str) -> np.ndarray:
    out = []
    for name in limits.names:
        if name in safe:
            out.append(float(safe[name]))
        elif name in now:
            out.append(now[name])
        else:
            raise GuardError(f"retreat: no current position of {robot} joint '{name}'")
    return np.array(out)
