"""The ``dynamixel`` device config: the serial port, the baud rate, the joints on their servos, checked.

``DynamixelConfig.from_dict`` reads a profile's ``[joints.<part>]`` table (types through
:mod:`drivers.validation`); ``validate`` checks ids, pulses and limits. Registered here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from drivers.dynamixel import control_table as ct
from drivers.dynamixel import protocol as p2
from drivers.joints.limits import LIMIT_POLICIES
from drivers.profile import fill_joint_tables, register_device_type
from drivers.validation import check_table, device_table

STANDARD_BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000,
                       1152000, 2000000, 2500000, 3000000, 3500000, 4000000)


@dataclass(frozen=True)
class DxlJointSpec:
    """One joint on one servo: id, limits (deg, deg/s) and how the servo horn maps to the joint."""

    id: int
    min_deg: float
    max_deg: float
    max_speed_deg_s: float
    zero_pulse: int = ct.CENTRE_PULSE  # pulse at joint angle 0
    direction: int = 1  # +1: pulses grow with the joint angle

    def pulse_to_deg(self, pulse: float) -> float:
        return self.direction * (pulse - self.zero_pulse) * ct.DEG_PER_PULSE

    def deg_to_pulse(self, deg: float) -> int:
        return round(self.zero_pulse + self.direction * deg / ct.DEG_PER_PULSE)


@dataclass
class DynamixelConfig:
    """A Dynamixel chain: port, baud rate, joints (name -> spec; insertion order = joint order)."""

    port: str
    joints: dict[str, DxlJointSpec]
    baudrate: int = 1_000_000
    model_number: int | None = None  # expected Model Number (None: any)
    return_delay_time_us: int = 0  # written to every servo at connect (XM430 default is 500 us)
    stale_after_s: float = 0.1
    poll_period_s: float = 0.005  # cached readings younger than this are not re-read
    retries: int = 2
    drain_quiet_s: float = 0.003  # after a lost/corrupt status: silence awaited before the next request
    limit_policy: str = "refuse"
    verify_commands: bool = True
    set_position_limits: bool = True  # write the joint limits into Min/Max Position Limit (EEPROM)
    torque_off_on_close: bool = False  # a head without torque falls: keep holding by default
    boot_pings: int = 40  # after a REBOOT, pings (each waits one SDK packet timeout) until the servo answers
    name: str = "dynamixel"

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.joints)

    def validate(self, where: str = "dynamixel") -> DynamixelConfig:
        def bad(fld: str, why: str) -> ValueError:
            return ValueError(f"{where}.{fld}: {why}")

        if not isinstance(self.port, str) or not self.port:
            raise bad("port", "must be a non-empty device path")
        if self.baudrate not in STANDARD_BAUD_RATES:
            raise bad("baudrate", f"must be a standard rate the SDK accepts, got {self.baudrate}")
        if not 0 <= self.return_delay_time_us <= 508 or self.return_delay_time_us % 2:
            raise bad("return_delay_time_us", f"must be an even number 0..508, got {self.return_delay_time_us}")
        for fld in ("stale_after_s", "poll_period_s"):
            v = getattr(self, fld)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise bad(fld, f"must be a number >= 0, got {v!r}")
        if not 0 <= self.retries <= 10:
            raise bad("retries", f"must be 0..10, got {self.retries}")
        if self.limit_policy not in LIMIT_POLICIES:
            raise bad("limit_policy", f"must be one of {', '.join(LIMIT_POLICIES)}, got {self.limit_policy!r}")
        if not self.joints:
            raise bad("joints", "must name at least one joint")
        seen: dict[int, str] = {}
        for name, s in self.joints.items():
            jw = f"joints.{name}"
            if not 0 <= s.id <= p2.MAX_ID:
                raise bad(f"{jw}.id", f"must be 0..252, got {s.id}")
            if s.id in seen:
                raise bad(f"{jw}.id", f"{s.id} is already used by joint '{seen[s.id]}'")
            seen[s.id] = name
            if s.direction not in (1, -1):
                raise bad(f"{jw}.direction", f"must be 1 or -1, got {s.direction}")
            if not 0 <= s.zero_pulse < ct.PULSES_PER_REV:
                raise bad(f"{jw}.zero_pulse", f"must be 0..4095, got {s.zero_pulse}")
            if not (math.isfinite(s.min_deg) and math.isfinite(s.max_deg) and s.min_deg < s.max_deg):
                raise bad(f"{jw}.min_deg", f"must be finite and below max_deg, got [{s.min_deg}, {s.max_deg}]")
            for deg in (s.min_deg, s.max_deg):
                if not 0 <= s.deg_to_pulse(deg) < ct.PULSES_PER_REV:
                    raise bad(f"{jw}", f"limit {deg} deg maps to pulse {s.deg_to_pulse(deg)}, outside 0..4095")
            if not (math.isfinite(s.max_speed_deg_s) and s.max_speed_deg_s > 0):
                raise bad(f"{jw}.max_speed_deg_s", f"must be > 0, got {s.max_speed_deg_s}")
        return self

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "dynamixel") -> DynamixelConfig:
        """Build from a TOML table (``joints.<name> = {id, min_deg, max_deg, max_speed_deg_s, ...}``)."""
        kwargs = device_table(cls, data, where, "dynamixel", skip=("joints",), extra=(("joints", Any, None),))
        raw = kwargs.pop("joints", None)
        if not isinstance(raw, Mapping) or not raw:
            raise ValueError(f"{where}.joints: must be a table of joints (name -> {{id, min_deg, max_deg, ...}})")
        joints = {}
        for name, jd in raw.items():
            if not isinstance(jd, Mapping):
                raise ValueError(f"{where}.joints.{name}: must be a table, got {jd!r}")
            joints[str(name)] = DxlJointSpec(**check_table(DxlJointSpec, jd, where, prefix=f"joints.{name}"))
        return cls(joints=joints, **kwargs).validate(where)


register_device_type("dynamixel", DynamixelConfig, "drivers.dynamixel.joints:DynamixelJoints", kind="joints",
                     fill_limits=fill_joint_tables, replace=True)
