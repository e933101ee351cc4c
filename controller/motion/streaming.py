"""Streaming a planned move to the servos: position targets aimed ahead at the speed that reaches them.

The servos run their own profiles between set points; only joints a move changes get commands,
and the humanoid's intermediate set points skip the driver's read-back.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from controller.trajectory import PlannedMove, Setpoint

Send = Callable[[dict, dict, bool], None]


def no_op(_sp: Setpoint) -> None:
    return None


def moves(move: PlannedMove) -> bool:
    """Whether a planned move takes any joint anywhere."""
    return move.duration_s > 0.0 and not np.allclose(move.start_deg, move.target_deg, atol=1e-9)


def accepts_verify(bus: Any) -> bool:
    """Whether a bus's ``move_to`` can skip its read-back (``verify=False``)."""
    try:
        return "verify" in inspect.signature(bus.move_to).parameters
    except (TypeError, ValueError):
        return False


def setpoint_sink(move: PlannedMove, send: Send, vmax_deg_s: np.ndarray, tick_s: float, *, every: int = 1,
                  speed_step: float | None = None, headroom: float = 1.1,
                  min_speed_deg_s: float = 1.0) -> Callable[[Setpoint], None]:
    """Streams a move as position targets ``every`` ticks, each aimed that far ahead at the speed
    that reaches it in time (the servo's own profile follows in between); the last target at
    full speed. ``speed_step`` rounds speeds up to multiples of that share of the maximum (fewer
    speed changes to send on a slow link)."""
    if move.duration_s <= 0.0 or np.allclose(move.start_deg, move.target_deg, atol=1e-9):
        return no_op  # a robot that holds gets no commands
    lead = tick_s * every
    # only the joints this move changes get commands; the others hold where they are
    idx = np.flatnonzero(np.abs(move.target_deg - move.start_deg) > 1e-9)
    if move.kind == "stop":
        idx = np.arange(len(move.names))
    names = [move.names[i] for i in idx]
    lo, hi = move.limits.min_deg[idx], move.limits.max_deg[idx]
    vmax = vmax_deg_s[idx]
    floor = np.minimum(vmax, min_speed_deg_s)
    state = {"ticks": 0, "done": False}

    def sink(sp: Setpoint) -> None:
        if state["done"]:
            return
        tick = state["ticks"]
        state["ticks"] = tick + 1
        final = sp.t_s + lead >= move.duration_s - 1e-9
        if tick % every and not final:
            return
        nxt, vel, _ = move.at_time(sp.t_s + lead)
        nxt, vel, pos, v_now = nxt[idx], vel[idx], sp.position_deg[idx], sp.velocity_deg_s[idx]
        if final:
            speed = vmax
            state["done"] = True
        else:
            need = np.maximum(np.maximum(np.abs(v_now), np.abs(vel)), np.abs(nxt - pos) / lead) * headroom
            if speed_step:
                need = np.ceil(need / (vmax * speed_step)) * (vmax * speed_step)
            speed = np.clip(need, floor, vmax)
        target = np.clip(nxt, lo, hi)
        send({n: float(v) for n, v in zip(names, target, strict=True)},
             {n: float(v) for n, v in zip(names, speed, strict=True)}, final)

    return sink


class HumanoidSender:
    """Sends the humanoid's set points: intermediate ones per bus without a read-back, the final
    one through the joints (every bus checks and reads back its targets)."""

    def __init__(self, joints: Any, buses: Mapping[str, Any]) -> None:
        self.joints = joints
        self.buses = buses
        self._verify = {part: accepts_verify(bus) for part, bus in buses.items()}

    def __call__(self, targets: dict, speeds: dict, final: bool) -> None:
        if final:
            self.joints.move_to(targets, speeds)
            return
        for part, bus in self.buses.items():
            sub = {n: targets[n] for n in bus.joint_names if n in targets}
            if not sub:
                continue
            spd = {n: speeds[n] for n in sub}
            if self._verify[part]:
                bus.move_to(sub, spd, verify=False)  # intermediate set points: the next one follows anyway
            else:
                bus.move_to(sub, spd)
