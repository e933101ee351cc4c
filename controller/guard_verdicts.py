"""What the collision guard answers: a checked plan's verdict, a watch's verdict, a retreat, its counters."""

from __future__ import annotations

from dataclasses import dataclass

from controller.trajectory import PlannedMove

Pair = tuple[str, str]


@dataclass(frozen=True)
class PlanCheck:
    """The verdict on a planned move: ``ok``, or where it first comes closer than its margin.

    ``distance_m`` is the (lower bound of the) distance of ``pair`` at ``first_violation_t_s``;
    ``min_distance_m`` / ``min_pair`` the smallest distance over the whole move (for logs).
    """

    ok: bool
    first_violation_t_s: float | None
    pair: Pair | None
    distance_m: float | None
    min_distance_m: float
    min_pair: Pair | None
    samples: int


@dataclass(frozen=True)
class GuardStatus:
    """The runtime watchdog's verdict: ``status`` is "ok" or "stop" (brake both robots)."""

    status: str
    pair: Pair | None
    distance_m: float
    min_pair: Pair | None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def stop(self) -> bool:
        return self.status == "stop"

    def __str__(self) -> str:
        if self.ok:
            return f"ok (closest {self.min_pair} at {self.distance_m * 1000:.1f} mm)"
        return f"stop: {self.pair[0]}-{self.pair[1]} at {self.distance_m * 1000:.1f} mm"


@dataclass
class GuardStats:
    plans_checked: int = 0
    plans_rejected: int = 0
    watch_calls: int = 0
    stops: int = 0
    retreats_planned: int = 0




@dataclass(frozen=True)
class RetreatPlan:
    """Moves to the safe poses, checked: ``stages`` run one after the other, each a (humanoid,
    placer) pair of synchronised moves (a robot that waits has a move of zero length)."""

    stages: list[tuple[PlannedMove, PlannedMove]]
    strategy: str
    checks: list[PlanCheck]

    @property
    def duration_s(self) -> float:
        return sum(max(h.duration_s, p.duration_s) for h, p in self.stages)


class GuardError(RuntimeError):
    """The guard cannot find a safe way (e.g. no retreat to the safe poses passes the check)."""
