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


@dataclass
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
    """

    def __init__(self) -> None:
        self._servos: dict[str, ServoState] = {}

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

    def _get(self, name: str) -> ServoState:
        try:
            return self._servos[name]
        except KeyError:
            raise KeyError(f"no joint named '{name}'") from None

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

    def set_joint_position_deg(self, name: str, position_deg: float) -> None:
        """Teleport a joint (world reset); it then holds there."""
        s = self._get(name)
        s.position_deg = s.target_deg = min(max(float(position_deg), s.lower_deg), s.upper_deg)
        s.velocity_deg_s = 0.0

    def set_joint_max_accel_deg_s2(self, name: str, accel_deg_s2: float) -> None:
        """Change a joint's acceleration limit (a motor controller's parameter, e.g. Katana 'S' 4)."""
        self._get(name).max_accel_deg_s2 = float(accel_deg_s2)

    def stop_joint(self, name: str) -> None:
        """Brake at the acceleration limit: the target becomes the nearest stopping point."""
        s = self._get(name)
        v = s.velocity_deg_s
        stop_dist = v * v / (2.0 * s.max_accel_deg_s2) if s.max_accel_deg_s2 > 0 else 0.0
        s.target_deg = s.position_deg + math.copysign(stop_dist, v)

    def joint_moving(self, name: str) -> bool:
        s = self._get(name)
        return abs(s.velocity_deg_s) > 1e-9 or abs(s.target_deg - s.position_deg) > 1e-9

    def step(self, dt_s: float) -> None:
        for s in self._servos.values():
            _step_servo(s, dt_s)


def _step_servo(s: ServoState, dt: float) -> None:
    err = s.target_deg - s.position_deg
    if abs(err) < 1e-9 and abs(s.velocity_deg_s) < 1e-9:
        s.position_deg, s.velocity_deg_s = s.target_deg, 0.0
        return
    a = s.max_accel_deg_s2
    # speed that still allows braking to the target: v^2 = 2 a d
    v_brake = math.sqrt(2.0 * a * abs(err))
    v_des = math.copysign(min(s.speed_deg_s, v_brake), err)
    dv = max(-a * dt, min(a * dt, v_des - s.velocity_deg_s))
    v_new = s.velocity_deg_s + dv
    new_pos = s.position_deg + 0.5 * (s.velocity_deg_s + v_new) * dt
    # land exactly on the target instead of oscillating around it
    if (s.target_deg - new_pos) * err <= 0 or abs(s.target_deg - new_pos) < 1e-6 and abs(v_new) < a * dt:
        new_pos, v_new = s.target_deg, 0.0
    s.position_deg = min(max(new_pos, s.lower_deg), s.upper_deg)
    s.velocity_deg_s = v_new
