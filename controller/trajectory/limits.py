"""A robot's joint limits for planning (position range, velocity, acceleration, jerk) and the error a
plan that breaks them raises, naming joint and field."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

# Slack on limit checks, in the units of each field; ruckig itself meets its limits to ~1e-12.
POSITION_TOL_DEG = 1e-6


class TrajectoryError(ValueError):
    """A trajectory could not be planned from the given input; the message names joint and field."""


def as_vector(values, n: int, field_name: str, names: Sequence[str]) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{field_name}: not a vector of numbers ({exc})") from None
    if arr.shape[0] != n:
        raise TrajectoryError(f"{field_name}: {arr.shape[0]} values for {n} joints ({', '.join(names)})")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise TrajectoryError(f"{field_name}[{names[i]}] is {arr[i]} (must be finite)")
    return arr


@dataclass(frozen=True)
class MotionLimits:
    """Per-joint position range and velocity / acceleration / jerk limits of one robot.

    Arrays are in the order of ``names``. Velocity, acceleration and jerk limits must be > 0
    (a zero limit would make every move impossible, so it is refused at construction).
    """

    names: tuple[str, ...]
    min_deg: np.ndarray
    max_deg: np.ndarray
    max_velocity_deg_s: np.ndarray
    max_acceleration_deg_s2: np.ndarray
    max_jerk_deg_s3: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if not names:
            raise TrajectoryError("joint limits: no joints")
        if len(set(names)) != len(names):
            raise TrajectoryError(f"joint limits: duplicate joint names in {names}")
        object.__setattr__(self, "names", names)
        n = len(names)
        for fname in ("min_deg", "max_deg", "max_velocity_deg_s", "max_acceleration_deg_s2", "max_jerk_deg_s3"):
            arr = as_vector(getattr(self, fname), n, fname, names)
            arr.setflags(write=False)
            object.__setattr__(self, fname, arr)
        for fname in ("max_velocity_deg_s", "max_acceleration_deg_s2", "max_jerk_deg_s3"):
            arr = getattr(self, fname)
            bad = np.flatnonzero(arr <= 0)
            if bad.size:
                i = int(bad[0])
                raise TrajectoryError(f"{fname}[{names[i]}] is {arr[i]} (must be > 0)")
        bad = np.flatnonzero(self.min_deg > self.max_deg)
        if bad.size:
            i = int(bad[0])
            raise TrajectoryError(
                f"position range of {names[i]}: min_deg {self.min_deg[i]} > max_deg {self.max_deg[i]}"
            )

    @property
    def n(self) -> int:
        return len(self.names)

    @classmethod
    def from_tables(
        cls,
        names: Sequence[str],
        position_deg: Mapping[str, tuple[float, float]],
        velocity_deg_s: Mapping[str, float] | float,
        acceleration_deg_s2: Mapping[str, float] | float,
        jerk_deg_s3: Mapping[str, float] | float,
    ) -> MotionLimits:
        """Build limits for ``names`` from per-joint tables (a scalar applies to every joint)."""

        def pick(table, name: str, what: str):
            if isinstance(table, Mapping):
                if name not in table:
                    raise TrajectoryError(f"{what}: no entry for joint {name}")
                return table[name]
            return table

        lo, hi = [], []
        for name in names:
            rng = pick(position_deg, name, "position_deg")
            try:
                a, b = rng
            except (TypeError, ValueError):
                raise TrajectoryError(f"position_deg[{name}] is {rng!r} (expected (min, max))") from None
            lo.append(a)
            hi.append(b)
        return cls(
            names=tuple(names),
            min_deg=np.array(lo, dtype=float),
            max_deg=np.array(hi, dtype=float),
            max_velocity_deg_s=np.array([pick(velocity_deg_s, n, "velocity_deg_s") for n in names], float),
            max_acceleration_deg_s2=np.array(
                [pick(acceleration_deg_s2, n, "acceleration_deg_s2") for n in names], float
            ),
            max_jerk_deg_s3=np.array([pick(jerk_deg_s3, n, "jerk_deg_s3") for n in names], float),
        )

    @classmethod
    def from_profile(cls, limits: Mapping[str, object], names: Sequence[str]) -> MotionLimits:
        """Limits for ``names`` from a device profile's ``[limits.*]`` tables (``Profile.limits`` or
        ``Workcell.limits``: per joint ``min_deg``, ``max_deg``, ``max_speed_deg_s``,
        ``max_accel_deg_s2``, ``max_jerk_deg_s3``)."""
        rows = []
        for name in names:
            if name not in limits:
                raise TrajectoryError(f"profile limits: no [limits.{name}] table")
            lim = limits[name]
            try:
                rows.append((lim.min_deg, lim.max_deg, lim.max_speed_deg_s, lim.max_accel_deg_s2, lim.max_jerk_deg_s3))
            except AttributeError as exc:
                raise TrajectoryError(f"profile limits: [limits.{name}] lacks {exc.name}") from None
        arr = np.array(rows, dtype=float).reshape(len(rows), 5)
        return cls(tuple(names), arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4])

    def subset(self, names: Sequence[str]) -> MotionLimits:
        """The limits of some of the joints, in the order given."""
        idx = []
        for name in names:
            if name not in self.names:
                raise TrajectoryError(f"joint {name} is not one of {', '.join(self.names)}")
            idx.append(self.names.index(name))
        ix = np.array(idx, dtype=int)
        return MotionLimits(
            tuple(names),
            self.min_deg[ix],
            self.max_deg[ix],
            self.max_velocity_deg_s[ix],
            self.max_acceleration_deg_s2[ix],
            self.max_jerk_deg_s3[ix],
        )

    def scaled(self, speed_factor: float) -> MotionLimits:
        """Limits for a slower (or faster) motion: velocity x f, acceleration x f^2, jerk x f^3."""
        f = float(speed_factor)
        if not math.isfinite(f) or f <= 0:
            raise TrajectoryError(f"speed_factor is {speed_factor} (must be finite and > 0)")
        return MotionLimits(
            self.names,
            self.min_deg,
            self.max_deg,
            self.max_velocity_deg_s * f,
            self.max_acceleration_deg_s2 * f * f,
            self.max_jerk_deg_s3 * f**3,
        )

    def vector(self, positions_deg: Mapping[str, float] | Sequence[float], field_name: str) -> np.ndarray:
        """A position vector in the order of ``names`` from a mapping (by name) or a sequence."""
        if isinstance(positions_deg, Mapping):
            missing = [n for n in self.names if n not in positions_deg]
            if missing:
                raise TrajectoryError(f"{field_name}: no value for joint {missing[0]}")
            positions_deg = [positions_deg[n] for n in self.names]
        return as_vector(positions_deg, self.n, field_name, self.names)

    def check_positions(self, positions_deg: np.ndarray, field_name: str, tol_deg: float = POSITION_TOL_DEG):
        """Raise :class:`TrajectoryError` when a position lies outside its joint range."""
        low = np.flatnonzero(positions_deg < self.min_deg - tol_deg)
        high = np.flatnonzero(positions_deg > self.max_deg + tol_deg)
        if low.size or high.size:
            i = int(low[0]) if low.size else int(high[0])
            raise TrajectoryError(
                f"{field_name}[{self.names[i]}] = {positions_deg[i]:.4f} deg is outside the joint range "
                f"[{self.min_deg[i]:.4f}, {self.max_deg[i]:.4f}]"
            )
