"""A jerk-limited joint move (ruckig) cut into the Katana's 'G' spline segments, in encoder units.

KNI's trajectory runtime drives the arm with cubic segments per motor, loaded with 'G' and started
together with 0xC7; each segment carries ``p1 + p2/64 t + p3/1024 t^2 + p4/32768 t^3`` (t in 10 ms
units, encoders), as the katana_driver joint-trajectory controller packs them. Segments here are Hermite
cubics through ruckig's positions and velocities at the segment boundaries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

from drivers.base import LimitError

SCALE = (1.0, 64.0, 1024.0, 32768.0)  # wire scaling of p1..p4
INT16 = (-32768, 32767)


@dataclass(frozen=True, slots=True)
class SplineSegment:
    """One 'G' segment: counter target, duration [10 ms] and the wire coefficients p1..p4."""

    target_enc: int
    duration_10ms: int
    coeffs: tuple[int, int, int, int]

    def position(self, t_10ms: float) -> float:
        return sum(c / s * t_10ms**k for k, (c, s) in enumerate(zip(self.coeffs, SCALE, strict=True)))


def plan_segments(
    start_enc: list[float],
    target_enc: list[float],
    max_speed_enc: list[float],
    max_accel_enc: list[float],
    *,
    jerk_time_10ms: float = 5.0,
    max_segments: int = 16,
    min_segment_10ms: int = 10,
) -> tuple[list[list[SplineSegment]], float]:
    """Time-synchronised segments for every motor (in encoders per 10 ms, per (10 ms)^2) and the move's
    duration in seconds. The jerk limit reaches full acceleration in ``jerk_time_10ms``."""
    n = len(start_enc)
    inp = InputParameter(n)
    inp.current_position = [float(x) for x in start_enc]
    inp.current_velocity = [0.0] * n
    inp.current_acceleration = [0.0] * n
    inp.target_position = [float(x) for x in target_enc]
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = [float(v) for v in max_speed_enc]
    inp.max_acceleration = [float(a) for a in max_accel_enc]
    inp.max_jerk = [float(a) / jerk_time_10ms for a in max_accel_enc]
    inp.synchronization = Synchronization.Time
    traj = Trajectory(n)
    if Ruckig(n).calculate(inp, traj) not in (Result.Working, Result.Finished):
        raise LimitError("katana spline: ruckig could not plan the move")
    total = max(1, math.ceil(traj.duration))  # whole 10 ms ticks; the last segment ends at rest
    count = max(1, min(max_segments, total // min_segment_10ms))
    edges = [round(total * k / count) for k in range(count + 1)]
    states = [traj.at_time(min(float(t), traj.duration)) for t in edges]
    out: list[list[SplineSegment]] = [[] for _ in range(n)]
    for k in range(count):
        dt = edges[k + 1] - edges[k]
        (p0, v0, _), (p1, v1, _) = states[k], states[k + 1]
        for j in range(n):
            e0, e1, u0, u1 = p0[j], p1[j], v0[j], v1[j]
            if k == count - 1:
                e1, u1 = target_enc[j], 0.0
            c = (e0, u0, (3 * (e1 - e0) - (2 * u0 + u1) * dt) / dt**2, (2 * (e0 - e1) + (u0 + u1) * dt) / dt**3)
            wire = tuple(round(ck * sk) for ck, sk in zip(c, SCALE, strict=True))
            if any(not INT16[0] <= w <= INT16[1] for w in wire):
                raise LimitError(f"katana spline: segment {k} of motor {j + 1} does not fit the 16-bit fields "
                                 f"({wire})")
            out[j].append(SplineSegment(round(e1), dt, wire))  # type: ignore[arg-type]
    return out, total * 0.01
