"""The reach's joint-velocity smoothing: one online ruckig instance stepped once per control tick.

``VelocityStream`` turns the joint velocities the least squares asks into positions under the acceleration and
jerk limits (velocity interface, no synchronisation), keeps them inside the joint range, and brakes to rest.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from controller.reach.config import ReachError
from drivers.base import Clock

log = logging.getLogger(__name__)


class VelocityStream:
    """Online ruckig toward a joint velocity each tick (deg, deg/s), commands kept in ``[lo_deg, hi_deg]``."""

    def __init__(
        self, dt_s: float, vmax_deg_s: np.ndarray, amax_deg_s2: np.ndarray, jmax_deg_s3: np.ndarray,
        lo_deg: np.ndarray, hi_deg: np.ndarray,
    ) -> None:
        n = len(vmax_deg_s)
        self.n = n
        self.dt_s = float(dt_s)
        self.lo_deg, self.hi_deg = lo_deg, hi_deg
        self._otg = Ruckig(n, self.dt_s)
        self.inp = InputParameter(n)
        self._out = OutputParameter(n)
        self.inp.control_interface = ControlInterface.Velocity
        # each joint follows its own velocity: synchronising the velocity interface gains nothing here
        # (the least squares re-aims every tick) and can fail to find a common time
        self.inp.synchronization = Synchronization.No
        self.inp.max_velocity = vmax_deg_s.tolist()
        self.inp.max_acceleration = amax_deg_s2.tolist()
        self.inp.max_jerk = jmax_deg_s3.tolist()

    def start(self, q_meas_deg: np.ndarray) -> None:
        """Start at rest at the measured angles."""
        inp = self.inp
        inp.current_position = q_meas_deg.tolist()
        inp.current_velocity = [0.0] * self.n
        inp.current_acceleration = [0.0] * self.n
        inp.target_acceleration = [0.0] * self.n

    @property
    def acceleration_deg_s2(self) -> np.ndarray:
        return np.asarray(self.inp.current_acceleration, dtype=float)

    def restore(self, q_deg: np.ndarray, v_deg_s: np.ndarray, a_deg_s2: np.ndarray) -> None:
        """Go back to a state commanded earlier (a step judged unsafe is not sent)."""
        self.inp.current_position = q_deg.tolist()
        self.inp.current_velocity = v_deg_s.tolist()
        self.inp.current_acceleration = a_deg_s2.tolist()

    def step(self, qdot_deg_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One online ruckig update toward the joint velocities ``qdot``: the next (position, velocity)."""
        inp, out = self.inp, self._out
        inp.target_velocity = qdot_deg_s.tolist()
        res = self._otg.update(inp, out)
        if res not in (Result.Working, Result.Finished):
            raise ReachError(f"ReachController: ruckig failed ({res})")
        out.pass_to_input(inp)
        q_new = np.asarray(out.new_position, dtype=float)
        v_new = np.asarray(out.new_velocity, dtype=float)
        # never command beyond the range (ruckig's velocity interface does not know it)
        clipped = np.clip(q_new, self.lo_deg, self.hi_deg)
        if np.any(clipped != q_new):
            v_new = np.where(clipped != q_new, 0.0, v_new)
            q_new = clipped
            inp.current_position = q_new.tolist()
            inp.current_velocity = v_new.tolist()
        return q_new, v_new

    def brake(self, v_ref_deg_s: np.ndarray, send: Callable[[np.ndarray], None], clock: Clock,
              max_ticks: int = 200) -> None:
        """Bring the commanded arm to rest within the range, streaming through ``send`` on the clock."""
        if float(np.max(np.abs(v_ref_deg_s))) < 1e-6:
            return
        inp, out = self.inp, self._out
        inp.target_velocity = [0.0] * self.n
        t0 = clock.now()
        for k in range(1, max_ticks + 1):
            try:
                res = self._otg.update(inp, out)
            except RuckigError as exc:  # cannot happen with consistent states; hold where it is then
                log.warning("reach: braking trajectory failed (%s); holding the last set point", exc)
                return
            q_new = np.clip(np.asarray(out.new_position, dtype=float), self.lo_deg, self.hi_deg)
            out.pass_to_input(inp)
            inp.current_position = q_new.tolist()
            send(q_new)
            if res == Result.Finished or float(np.max(np.abs(out.new_velocity))) < 1e-6:
                break
            clock.sleep(max(0.0, t0 + k * self.dt_s - clock.now()))
