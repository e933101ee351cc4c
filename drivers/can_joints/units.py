"""Encoder ticks <-> joint degrees, per joint, as YARP's ControlBoardHelper converts them.

``ticks = (deg + zero) * encoder`` and ``deg = ticks / encoder - zero``, with ``encoder`` in ticks
per degree (182.044 = 2^16/360 on current iCub joints; a negative factor flips the direction) and
``zero`` in degrees. Speeds on the wire come in two units: the reference speed of POSITION_MOVE and
the MAX_VELOCITY limit are in units of 10 ticks/s (the host divides ticks/s by 10), and the speed in
a GET_ENCODER_POSITION reply is the firmware's ticks per 1 ms control cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.base import LimitError

DEFAULT_TICKS_PER_DEG = 182.044
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
INT16_MAX = 2**15 - 1
WIRE_SPEED_TICKS_PER_S = 10.0  # one unit of the POSITION_MOVE / MAX_VELOCITY speed field


@dataclass(frozen=True, slots=True)
class JointScale:
    """The conversion of one joint: ``encoder_ticks_per_deg`` and ``zero_deg``."""

    encoder_ticks_per_deg: float = DEFAULT_TICKS_PER_DEG
    zero_deg: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.encoder_ticks_per_deg) or self.encoder_ticks_per_deg == 0.0:
            raise ValueError(f"encoder_ticks_per_deg must be finite and non-zero, got {self.encoder_ticks_per_deg}")
        if not math.isfinite(self.zero_deg):
            raise ValueError(f"zero_deg must be finite, got {self.zero_deg}")

    def deg_to_ticks(self, deg: float) -> int:
        if not math.isfinite(deg):
            raise LimitError(f"joint angle {deg} deg is not a finite number")
        ticks = round((deg + self.zero_deg) * self.encoder_ticks_per_deg)
        if not INT32_MIN <= ticks <= INT32_MAX:
            raise LimitError(f"joint angle {deg} deg is {ticks} ticks, outside the int32 range")
        return ticks

    def ticks_to_deg(self, ticks: int) -> float:
        return ticks / self.encoder_ticks_per_deg - self.zero_deg

    def speed_to_wire(self, deg_s: float) -> int:
        """A reference speed in deg/s as the POSITION_MOVE field (10 ticks/s units, at least 1)."""
        if not math.isfinite(deg_s) or deg_s <= 0.0:
            raise LimitError(f"speed {deg_s} deg/s must be a positive finite number")
        wire = max(1, round(deg_s * abs(self.encoder_ticks_per_deg) / WIRE_SPEED_TICKS_PER_S))
        if wire > INT16_MAX:
            raise LimitError(f"speed {deg_s} deg/s does not fit the 16-bit speed field ({wire} > {INT16_MAX})")
        return wire

    def speed_from_wire(self, wire: int) -> float:
        return abs(wire) * WIRE_SPEED_TICKS_PER_S / abs(self.encoder_ticks_per_deg)

    def tick_rate_to_deg_s(self, ticks_per_ms: int) -> float:
        """The firmware's encoder speed (ticks per 1 ms cycle, signed) in deg/s."""
        return ticks_per_ms * 1000.0 / self.encoder_ticks_per_deg

    def deg_s_to_tick_rate(self, deg_s: float) -> int:
        rate = round(deg_s * self.encoder_ticks_per_deg / 1000.0)
        return max(-INT16_MAX - 1, min(INT16_MAX, rate))

    @property
    def resolution_deg(self) -> float:
        return 1.0 / abs(self.encoder_ticks_per_deg)
