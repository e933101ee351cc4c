"""The ``katana`` device config: the serial line, the retries and timeouts, the host-side motor limits.

``KatanaConfig.from_dict`` reads a profile's ``[placer]`` table (types through
:mod:`drivers.validation`); ``validate`` checks ranges against the motors' hardware. Registered here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from drivers.katana import codec
from drivers.katana.units import (
    DEFAULT_ACCEL_ENC_PER_10MS2,
    KATANA_450_MOTORS,
    MAX_SPEED_ENC_PER_10MS,
    MotorCalibration,
)
from drivers.profile import fill_katana, register_device_type
from drivers.validation import device_table


@dataclass
class KatanaConfig:
    """Everything the driver needs to know about one Katana. Validated by :meth:`validate`."""

    port: str
    baudrate: int = 57600
    address: int = codec.DEFAULT_ADDRESS
    read_timeout_s: float = 0.3
    write_timeout_s: float | None = None
    drain_quiet_s: float = 0.02  # after a short read: silence awaited before the retry
    retries: int = 3
    model: str = "6M90A_F"
    max_firmware_version: int = 3  # K400/K450 configurations reject newer master firmware (checkKatanaType)
    motors: tuple[MotorCalibration, ...] = KATANA_450_MOTORS
    # host-side motor limits (deg); missing motors use the hardware range of their encoders
    limits_deg: dict[str, tuple[float, float]] = field(default_factory=dict)
    # host-side speed limits (deg/s); missing motors use max_speed_enc_per_10ms
    max_speed_deg_s: dict[str, float] = field(default_factory=dict)
    max_speed_enc_per_10ms: int = MAX_SPEED_ENC_PER_10MS
    accel_enc_per_10ms2: int = DEFAULT_ACCEL_ENC_PER_10MS2
    arrival_tolerance_enc: int = 30
    poll_period_s: float = 0.04  # status poll while waiting (the KNI node loop runs at 25 Hz)
    move_timeout_s: float = 60.0
    calibration_poll_s: float = 1.0
    calibration_timeout_s: float = 180.0
    assume_calibrated: bool = False  # the controller was calibrated since its last power-up
    name: str = "katana"

    def validate(self, where: str = "katana") -> KatanaConfig:
        def bad(fld: str, why: str) -> ValueError:
            return ValueError(f"{where}.{fld}: {why}")

        if not isinstance(self.port, str) or not self.port:
            raise bad("port", "must be a non-empty device path or pyserial URL")
        if self.baudrate <= 0:
            raise bad("baudrate", f"must be positive, got {self.baudrate}")
        if not 0 <= self.address <= 255:
            raise bad("address", f"must be 0..255, got {self.address}")
        if not self.read_timeout_s > 0:
            raise bad("read_timeout_s", f"must be > 0, got {self.read_timeout_s}")
        if not 0 <= self.retries <= 10:
            raise bad("retries", f"must be 0..10, got {self.retries}")
        if len(self.motors) != codec.N_MOTORS:
            raise bad("motors", f"needs {codec.N_MOTORS} motor calibrations, got {len(self.motors)}")
        if not 1 <= self.max_speed_enc_per_10ms <= MAX_SPEED_ENC_PER_10MS:
            raise bad("max_speed_enc_per_10ms",
                      f"must be 1..{MAX_SPEED_ENC_PER_10MS}, got {self.max_speed_enc_per_10ms}")
        if not 1 <= self.accel_enc_per_10ms2 <= DEFAULT_ACCEL_ENC_PER_10MS2:
            raise bad("accel_enc_per_10ms2",
                      f"must be 1..{DEFAULT_ACCEL_ENC_PER_10MS2}, got {self.accel_enc_per_10ms2}")
        for fld in ("poll_period_s", "move_timeout_s", "calibration_poll_s", "calibration_timeout_s"):
            if not getattr(self, fld) > 0:
                raise bad(fld, f"must be > 0, got {getattr(self, fld)}")
        if self.arrival_tolerance_enc < 0:
            raise bad("arrival_tolerance_enc", "must be >= 0")
        hw = {m.name: m for m in self.motors}
        for name, lim in self.limits_deg.items():
            if name not in hw:
                raise bad("limits_deg", f"names unknown motor '{name}' (expected one of {', '.join(hw)})")
            try:
                lo, hi = (float(v) for v in lim)
            except (TypeError, ValueError):
                raise bad(f"limits_deg.{name}", f"must be [min_deg, max_deg], got {lim!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise bad(f"limits_deg.{name}", f"must be finite with min < max, got {lim}")
            hlo, hhi = hw[name].limits_deg
            if lo < hlo - 1e-6 or hi > hhi + 1e-6:
                raise bad(f"limits_deg.{name}",
                          f"{list(lim)} lies outside the hardware range [{hlo:.2f}, {hhi:.2f}] deg")
        for name, v in self.max_speed_deg_s.items():
            if name not in hw:
                raise bad("max_speed_deg_s", f"names unknown motor '{name}' (expected one of {', '.join(hw)})")
            top = hw[name].speed_deg_s(self.max_speed_enc_per_10ms)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= top + 1e-6):
                raise bad(f"max_speed_deg_s.{name}", f"must be in (0, {top:.2f}] deg/s, got {v!r}")
        return self

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "katana") -> KatanaConfig:
        """Build from a TOML table; every error names the field (``<where>.<field>: ...``)."""
        # the per-motor tables take [min_deg, max_deg] or {min_deg, max_deg}: read below
        extra = (("limits_deg", Any, None), ("max_speed_deg_s", Any, None))
        kw = device_table(cls, data, where, "katana", skip=("motors", "limits_deg", "max_speed_deg_s"), extra=extra)
        if "limits_deg" in kw:
            value, w = kw["limits_deg"], f"{where}.limits_deg"
            if not isinstance(value, Mapping):
                raise ValueError(f"{w}: must be a table motor -> [min_deg, max_deg]")
            lims = {}
            for m, v in value.items():
                if isinstance(v, Mapping) and set(v) == {"min_deg", "max_deg"}:
                    v = [v["min_deg"], v["max_deg"]]
                if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_num(x) for x in v)):
                    raise ValueError(f"{w}.{m}: must be [min_deg, max_deg], got {v!r}")
                lims[str(m)] = (float(v[0]), float(v[1]))
            kw["limits_deg"] = lims
        if "max_speed_deg_s" in kw:
            value = kw["max_speed_deg_s"]
            if not isinstance(value, Mapping) or not all(_is_num(x) for x in value.values()):
                raise ValueError(f"{where}.max_speed_deg_s: must be a table motor -> deg/s")
            kw["max_speed_deg_s"] = {str(m): float(x) for m, x in value.items()}
        return cls(**kw).validate(where)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


register_device_type("katana", KatanaConfig, "drivers.katana:KatanaArm", kind="placer", fill_limits=fill_katana,
                     replace=True)
