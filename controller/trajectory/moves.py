"""Jerk-limited joint moves planned with ruckig: single, synchronised across robots, and braking to rest,
each a ``PlannedMove`` sampled at any time."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from controller.trajectory.limits import POSITION_TOL_DEG, MotionLimits, TrajectoryError, as_vector

log = logging.getLogger(__name__)

# Durations of robots in one synchronised move must agree to this (s).
_SYNC_TOL_S = 1e-6


@dataclass(frozen=True)
class MoveRequest:
    """What to plan: from a current state (velocity/acceleration default to rest) to a target at rest."""

    limits: MotionLimits
    start_deg: np.ndarray
    target_deg: np.ndarray
    start_velocity_deg_s: np.ndarray | None = None
    start_acceleration_deg_s2: np.ndarray | None = None
    minimum_duration_s: float | None = None
    label: str = ""


@dataclass(frozen=True)
class TrajectorySamples:
    """A move sampled on a time grid: ``t_s`` (K,), and (K, n) arrays per quantity."""

    t_s: np.ndarray
    position_deg: np.ndarray
    velocity_deg_s: np.ndarray
    acceleration_deg_s2: np.ndarray


@dataclass(frozen=True)
class Setpoint:
    """One tick's command for one robot: time since the start of the move, and the joint state."""

    t_s: float
    position_deg: np.ndarray
    velocity_deg_s: np.ndarray
    acceleration_deg_s2: np.ndarray
    names: tuple[str, ...]

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.position_deg, strict=True)}


@dataclass
class PlannedMove:
    """A planned jerk-limited move. ``at_time`` holds the end state after ``duration_s``."""

    limits: MotionLimits
    start_deg: np.ndarray
    target_deg: np.ndarray
    duration_s: float
    kind: str  # "position" (to a target at rest) or "stop" (brake to zero velocity)
    label: str = ""
    _trajectory: Trajectory | None = field(default=None, repr=False)
    _request: MoveRequest | None = field(default=None, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        return self.limits.names

    @property
    def end_deg(self) -> np.ndarray:
        """Where the move comes to rest (the target, or where a stop ends)."""
        return self.at_time(self.duration_s)[0]

    def at_time(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position_deg, velocity_deg_s, acceleration_deg_s2) at ``t_s`` seconds after the start."""
        n = self.limits.n
        if self._trajectory is None:  # a move of zero length: at rest at the start
            return self.start_deg.copy(), np.zeros(n), np.zeros(n)
        t = min(max(float(t_s), 0.0), self.duration_s)
        p, v, a = self._trajectory.at_time(t)
        return np.asarray(p, float), np.asarray(v, float), np.asarray(a, float)

    def sample(self, dt_s: float, include_end: bool = True) -> TrajectorySamples:
        """The move on the grid 0, dt, 2 dt, ... (and the end time when ``include_end``)."""
        dt = float(dt_s)
        if not math.isfinite(dt) or dt <= 0:
            raise TrajectoryError(f"sample: dt_s is {dt_s} (must be finite and > 0)")
        k = int(math.floor(self.duration_s / dt + 1e-9)) + 1
        t = np.arange(k, dtype=float) * dt
        if include_end and (t[-1] < self.duration_s - 1e-12):
            t = np.append(t, self.duration_s)
        return self.sample_at(t)

    def sample_at(self, t_s: np.ndarray) -> TrajectorySamples:
        t = np.asarray(t_s, dtype=float).reshape(-1)
        n = self.limits.n
        pos = np.empty((t.size, n))
        vel = np.empty((t.size, n))
        acc = np.empty((t.size, n))
        for i, ti in enumerate(t):
            pos[i], vel[i], acc[i] = self.at_time(ti)
        return TrajectorySamples(t, pos, vel, acc)

    def positions_at(self, t_s: np.ndarray) -> np.ndarray:
        """(K, n) positions only at the times ``t_s`` (clamped to the move), cheaper than sampling."""
        t = np.clip(np.asarray(t_s, dtype=float).reshape(-1), 0.0, self.duration_s)
        if self._trajectory is None:
            return np.broadcast_to(self.start_deg, (t.size, self.limits.n)).copy()
        at = self._trajectory.at_time
        return np.array([at(ti)[0] for ti in t.tolist()], dtype=float).reshape(t.size, self.limits.n)

    def setpoint(self, t_s: float) -> Setpoint:
        p, v, a = self.at_time(t_s)
        return Setpoint(min(max(float(t_s), 0.0), self.duration_s), p, v, a, self.limits.names)

    def position_extrema_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint (min, max) position reached over the whole move."""
        if self._trajectory is None:
            return self.start_deg.copy(), self.start_deg.copy()
        ext = self._trajectory.position_extrema
        return np.array([e.min for e in ext]), np.array([e.max for e in ext])


def _run_ruckig(inp: InputParameter, n: int, what: str, names: Sequence[str]) -> Trajectory:
    traj = Trajectory(n)
    try:
        result = Ruckig(n).calculate(inp, traj)
    except RuckigError as exc:
        # ruckig names the DoF by index; translate it to the joint name.
        msg = " ".join(str(exc).split())
        for i in reversed(range(n)):
            msg = msg.replace(f"DoF {i}", f"joint {names[i]}")
        raise TrajectoryError(f"{what}: ruckig refused the input: {msg}") from None
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"{what}: ruckig could not compute a trajectory ({result.name})")
    return traj


def _state(values, n: int, field_name: str, names) -> np.ndarray:
    return np.zeros(n) if values is None else as_vector(values, n, field_name, names)


def _ruckig_input(limits: MotionLimits, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> InputParameter:
    """A ruckig input from the current state, to come to rest (velocity and acceleration 0), within ``limits``."""
    n = limits.n
    inp = InputParameter(n)
    inp.current_position = pos.tolist()
    inp.current_velocity = vel.tolist()
    inp.current_acceleration = acc.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = limits.max_velocity_deg_s.tolist()
    inp.max_acceleration = limits.max_acceleration_deg_s2.tolist()
    inp.max_jerk = limits.max_jerk_deg_s3.tolist()
    return inp


def plan_move(request: MoveRequest) -> PlannedMove:
    """Plan a jerk-limited move to ``target_deg`` (at rest) within the limits of ``request.limits``.

    The target must lie inside the joint ranges; so must the whole trajectory, except where the start
    itself lies outside its range (then the joint may not move further out than its start).
    """
    lim = request.limits
    n = lim.n
    what = f"move{' ' + request.label if request.label else ''}"
    start = as_vector(request.start_deg, n, "start_deg", lim.names)
    target = as_vector(request.target_deg, n, "target_deg", lim.names)
    v0 = _state(request.start_velocity_deg_s, n, "start_velocity_deg_s", lim.names)
    a0 = _state(request.start_acceleration_deg_s2, n, "start_acceleration_deg_s2", lim.names)
    lim.check_positions(target, "target_deg")
    min_dur = request.minimum_duration_s
    if min_dur is not None and (not math.isfinite(min_dur) or min_dur < 0):
        raise TrajectoryError(f"{what}: minimum_duration_s is {min_dur} (must be finite and >= 0)")

    if not np.any(v0) and not np.any(a0) and np.allclose(start, target, rtol=0, atol=1e-12) and not min_dur:
        return PlannedMove(lim, start, target.copy(), 0.0, "position", request.label, None, request)

    inp = _ruckig_input(lim, start, v0, a0)
    inp.target_position = target.tolist()
    inp.synchronization = Synchronization.Time
    if min_dur:
        inp.minimum_duration = float(min_dur)
    traj = _run_ruckig(inp, n, what, lim.names)
    move = PlannedMove(lim, start, target.copy(), float(traj.duration), "position", request.label, traj, request)

    lo, hi = move.position_extrema_deg()
    allowed_lo = np.minimum(lim.min_deg, start) - POSITION_TOL_DEG
    allowed_hi = np.maximum(lim.max_deg, start) + POSITION_TOL_DEG
    out = np.flatnonzero((lo < allowed_lo) | (hi > allowed_hi))
    if out.size:
        i = int(out[0])
        raise TrajectoryError(
            f"{what}: joint {lim.names[i]} would overshoot its range [{lim.min_deg[i]:.4f}, "
            f"{lim.max_deg[i]:.4f}] (reaches [{lo[i]:.4f}, {hi[i]:.4f}] deg) from its start velocity"
        )
    return move


def plan(
    limits: MotionLimits,
    start_deg,
    target_deg,
    start_velocity_deg_s=None,
    start_acceleration_deg_s2=None,
    minimum_duration_s: float | None = None,
    label: str = "",
) -> PlannedMove:
    """Shorthand for :func:`plan_move`; positions may be sequences or mappings by joint name."""
    return plan_move(
        MoveRequest(
            limits,
            limits.vector(start_deg, "start_deg"),
            limits.vector(target_deg, "target_deg"),
            start_velocity_deg_s,
            start_acceleration_deg_s2,
            minimum_duration_s,
            label,
        )
    )


def plan_synchronised(moves: Sequence[MoveRequest | PlannedMove]) -> list[PlannedMove]:
    """Plan several robots' moves so that all of them finish at the same time.

    Each move is planned alone; then every move is replanned with ``minimum_duration`` set to the
    longest of the durations. A start with velocity can make a move unable to take exactly that long,
    so the replanning repeats (a few times at most) until the durations agree.
    """
    requests: list[MoveRequest] = []
    for i, m in enumerate(moves):
        if isinstance(m, PlannedMove):
            if m._request is None:
                raise TrajectoryError(f"plan_synchronised: move {i} ({m.kind}) cannot be replanned")
            requests.append(m._request)
        elif isinstance(m, MoveRequest):
            requests.append(m)
        else:
            raise TrajectoryError(f"plan_synchronised: move {i} is a {type(m).__name__}, not a MoveRequest")
    if not requests:
        return []
    planned = [plan_move(r) for r in requests]
    for _ in range(4):
        longest = max(p.duration_s for p in planned)
        if longest == 0.0 or all(abs(p.duration_s - longest) <= _SYNC_TOL_S for p in planned):
            return planned
        planned = [
            p if abs(p.duration_s - longest) <= _SYNC_TOL_S else plan_move(_with_min_duration(r, longest))
            for p, r in zip(planned, requests, strict=True)
        ]
    durations = ", ".join(f"{p.label or i}: {p.duration_s:.6f} s" for i, p in enumerate(planned))
    raise TrajectoryError(f"plan_synchronised: the moves cannot be made to finish together ({durations})")


def _with_min_duration(r: MoveRequest, duration_s: float) -> MoveRequest:
    own = r.minimum_duration_s or 0.0
    return MoveRequest(
        r.limits,
        r.start_deg,
        r.target_deg,
        r.start_velocity_deg_s,
        r.start_acceleration_deg_s2,
        max(own, duration_s),
        r.label,
    )


def plan_stop(
    current_deg,
    current_velocity_deg_s,
    current_acceleration_deg_s2,
    limits: MotionLimits,
    label: str = "stop",
) -> PlannedMove:
    """Brake from the current state to rest (velocity and acceleration zero) within the limits.

    The stop uses ruckig's velocity interface (all joints time-synchronised to come to rest
    together); its ``end_deg`` is where the robot will stand. A stop is never refused for leaving the
    joint ranges: braking is always better than not braking, so an overshoot is only logged.
    """
    n = limits.n
    pos = as_vector(current_deg, n, "current_deg", limits.names)
    vel = as_vector(current_velocity_deg_s, n, "current_velocity_deg_s", limits.names)
    acc = as_vector(current_acceleration_deg_s2, n, "current_acceleration_deg_s2", limits.names)
    if not np.any(vel) and not np.any(acc):
        return PlannedMove(limits, pos, pos.copy(), 0.0, "stop", label, None, None)
    inp = _ruckig_input(limits, pos, vel, acc)
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = Synchronization.Time
    try:
        traj = _run_ruckig(inp, n, label, limits.names)
    except TrajectoryError:
        # ruckig's velocity interface can fail to time-synchronise many joints ("step 2 ... t sync");
        # a brake need not be synchronised, so fall back to each joint braking on its own.
        inp.synchronization = Synchronization.No
        traj = _run_ruckig(inp, n, label, limits.names)
    move = PlannedMove(limits, pos, pos.copy(), float(traj.duration), "stop", label, traj, None)
    end = move.end_deg
    move.target_deg = end
    # ruckig's position_extrema is unreliable for velocity-interface brakes (it reports 0 for a joint
    # at rest away from 0); sampled positions are exact enough for a warning
    path = move.positions_at(np.linspace(0.0, move.duration_s, 64))
    lo, hi = path.min(axis=0), path.max(axis=0)
    out = np.flatnonzero((lo < np.minimum(limits.min_deg, pos)) | (hi > np.maximum(limits.max_deg, pos)))
    if out.size:
        i = int(out[0])
        log.warning("%s: joint %s brakes past its range to %.3f deg", label, limits.names[i], end[i])
    return move


def plan_stops(setpoints: Sequence[Setpoint], limits: Sequence[MotionLimits]) -> list[PlannedMove]:
    """Brakes for several robots from their last commanded setpoints (as a runner returns them)."""
    if len(setpoints) != len(limits):
        raise TrajectoryError(f"plan_stops: {len(setpoints)} setpoints for {len(limits)} robots")
    return [
        plan_stop(sp.position_deg, sp.velocity_deg_s, sp.acceleration_deg_s2, lim, label=f"stop {i}")
        for i, (sp, lim) in enumerate(zip(setpoints, limits, strict=True))
    ]
