"""Joint servo models: the simulated motors that device emulators command and read.

A ``JointPlant`` is what sits behind an emulated motor board, servo or arm controller: named joints
with a true position, a target, and velocity and acceleration limits. The emulators only talk to
this protocol; the pybullet world implements it for the humanoid and the placer, and
``ServoBank`` is the plain model (position targets followed under velocity and acceleration
limits) that the world uses underneath and that emulator tests can use alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class JointPlant(Protocol):
    def joint_names(self) -> tuple[str, ...]: ...

    def joint_position_deg(self, name: str) -> float: ...

    def joint_velocity_deg_s(self, name: str) -> float: ...

    def set_joint_target_deg(self, name: str, target_deg: float, speed_deg_s: float | None = None) -> None: ...

    def stop_joint(self, name: str) -> None: ...

    def joint_moving(self, name: str) -> bool: ...


@dataclass(slots=True)
class ServoState:
    position_deg: float
    velocity_deg_s: float
    target_deg: float
    speed_deg_s: float  # commanded cruise speed (<= max)
    max_speed_deg_s: float
    max_accel_deg_s2: float
    lower_deg: float
    upper_deg: float


class ServoBank:
    """Kinematic servos: each joint accelerates toward its target, cruising at the commanded speed.

    ``step(dt)`` integrates every joint; the profile is trapezoidal (velocity and acceleration
    limited) and stops exactly on the target. Positions stay within the mechanical limits.

    Only joints that are moving or away from their target are integrated (a world steps its
    servos every couple of milliseconds, mostly with a few joints in motion). ``step`` returns the
    weighted path length of the step, ``sum(weight * |change in position|)`` with each joint's
    ``travel_weight`` (for example metres of the farthest point a joint can move per degree: a
    bound on how far any point of the robot travelled).
    """

    def __init__(self) -> None:
        self._servos: dict[str, ServoState] = {}
        self._active: dict[str, ServoState] = {}  # joints step() integrates (insertion-ordered)
        self._weights: dict[str, float] = {}

    def add_joint(
        self,
        name: str,
        position_deg: float = 0.0,
        max_speed_deg_s: float = 100.0,
        max_accel_deg_s2: float = 1000.0,
        lower_deg: float = -180.0,
        upper_deg: float = 180.0,
    ) -> None:
        self._servos[name] = ServoState(
            position_deg, 0.0, position_deg, max_speed_deg_s, max_speed_deg_s, max_accel_deg_s2, lower_deg, upper_deg
        )
        self._active.pop(name, None)

    def _get(self, name: str) -> ServoState:
        try:
            return self._servos[name]
        except KeyError:
            raise KeyError(f"no joint named '{name}'") from None

    def _update_active(self, name: str, s: ServoState) -> None:
        if _servo_moving(s):
            self._active[name] = s
        else:
            self._active.pop(name, None)

    def joint_names(self) -> tuple[str, ...]:
        return tuple(self._servos)

    def joint_position_deg(self, name: str) -> float:
        return self._get(name).position_deg

    def joint_velocity_deg_s(self, name: str) -> float:
        return self._get(name).velocity_deg_s

    def set_joint_target_deg(self, name: str, target_deg: float, speed_deg_s: float | None = None) -> None:
        s = self._get(name)
        s.target_deg = min(max(float(target_deg), s.lower_deg), s.upper_deg)
        s.speed_deg_s = s.max_speed_deg_s if speed_deg_s is None else min(abs(speed_deg_s), s.max_speed_deg_s)
        self._update_active(name, s)

    def set_joint_position_deg(self, name: str, position_deg: float) -> None:
        """Teleport a joint (world reset); it then holds there."""
        s = self._get(name)
        s.position_deg = s.target_deg = min(max(float(position_deg), s.lower_deg), s.upper_deg)
        s.velocity_deg_s = 0.0
        self._active.pop(name, None)

    def set_joint_max_accel_deg_s2(self, name: str, accel_deg_s2: float) -> None:
        """Change a joint's acceleration limit (a motor controller's parameter, e.g. Katana 'S' 4)."""
        self._get(name).max_accel_deg_s2 = float(accel_deg_s2)

    def set_travel_weight(self, name: str, weight: float) -> None:
        """The factor of this joint's position change in the path length ``step`` returns."""
        self._get(name)
        self._weights[name] = float(weight)

    def stop_joint(self, name: str) -> None:
        """Brake at the acceleration limit: the target becomes the nearest stopping point."""
        s = self._get(name)
        v = s.velocity_deg_s
        stop_dist = v * v / (2.0 * s.max_accel_deg_s2) if s.max_accel_deg_s2 > 0 else 0.0
        s.target_deg = s.position_deg + math.copysign(stop_dist, v)
        self._update_active(name, s)

    def joint_moving(self, name: str) -> bool:
        return _servo_moving(self._get(name))

    @property
    def moving(self) -> bool:
        """Any joint moving or away from its target (what ``step`` would integrate)."""
        return bool(self._active)

    def travel_bound(self, duration_s: float) -> float:
        """An upper bound of the weighted path length of the next ``duration_s`` of stepping (with
        the targets as they are).

        Per joint, the path is no longer than any of: the larger of its current speed and its
        cruise speed times the duration (the profile only accelerates toward a speed at most the
        cruise speed); its current speed times the duration plus what the acceleration limit
        adds; and the way to rest on its target (the distance to it when heading there, since a
        step that would pass it lands on it; otherwise also the braking distance out and back).
        """
        weights = self._weights
        t = float(duration_s)
        bound = 0.0
        for name, s in self._active.items():
            w = weights.get(name)
            if not w:
                continue
            v = abs(s.velocity_deg_s)
            a = s.max_accel_deg_s2
            err = s.target_deg - s.position_deg
            to_rest = abs(err) if s.velocity_deg_s * err >= 0.0 else abs(err) + (v * v / a if a > 0 else math.inf)
            path = min(max(v, s.speed_deg_s) * t, v * t + 0.5 * a * t * t, to_rest)
            bound += w * path
        return bound

    def step_n(self, dt_s: float, n: int) -> float:
        """``n`` steps of ``dt_s`` (exactly as ``n`` calls of :meth:`step`, joint by joint); returns the
        weighted path length."""
        active = self._active
        if not active or n <= 0:
            return 0.0
        weights = self._weights
        travel = 0.0
        settled = []
        for name, s in active.items():
            path, moving = _run_servo(s, dt_s, n)
            if not moving:
                settled.append(name)
            w = weights.get(name)
            if w:
                travel += w * path
        for name in settled:
            del active[name]
        return travel

    def step(self, dt_s: float) -> float:
        """Integrate the moving joints over ``dt_s``; returns the weighted path length (see the class)."""
        return self.step_n(dt_s, 1)


def _servo_moving(s: ServoState) -> bool:
    return abs(s.velocity_deg_s) > 1e-9 or abs(s.target_deg - s.position_deg) > 1e-9


def _run_servo(s: ServoState, dt: float, n: int) -> tuple[float, bool]:
    """Step one servo ``n`` times by ``dt`` (fewer once it rests on its target); returns the path
    length (deg) and whether it still moves. The state lives in locals for the loop."""
    pos, vel, target = s.position_deg, s.velocity_deg_s, s.target_deg
    a, speed, lo, hi = s.max_accel_deg_s2, s.speed_deg_s, s.lower_deg, s.upper_deg
    a_dt = a * dt
    path = 0.0
    moving = True
    for _ in range(n):
        err = target - pos
        if abs(err) < 1e-9 and abs(vel) < 1e-9:
            path += abs(target - pos)
            pos, vel = target, 0.0
        else:
            # speed that still allows braking to the target: v^2 = 2 a d
            v_brake = math.sqrt(2.0 * a * abs(err))
            v_des = math.copysign(min(speed, v_brake), err)
            dv = max(-a_dt, min(a_dt, v_des - vel))
            v_new = vel + dv
            new_pos = pos + 0.5 * (vel + v_new) * dt
            # land exactly on the target instead of oscillating around it
            if (target - new_pos) * err <= 0 or abs(target - new_pos) < 1e-6 and abs(v_new) < a_dt:
                new_pos, v_new = target, 0.0
            new_pos = min(max(new_pos, lo), hi)
            path += abs(new_pos - pos)
            pos, vel = new_pos, v_new
        if not (abs(vel) > 1e-9 or abs(target - pos) > 1e-9):
            moving = False
            break
    s.position_deg, s.velocity_deg_s = pos, vel
    return path, moving
