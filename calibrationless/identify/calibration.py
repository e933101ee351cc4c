"""The calibration file: an identified robot model on disk (JSON, versioned), validated on load.

It holds every model parameter (value, nominal, standard error where it was free), the targets'
frame and ``root_T_target`` (the placer-to-humanoid transform when the targets came from the
placer), the reprojection residual left after the fit and where the data came from. Loading
checks every field and raises ``CalibrationFileError`` with one line naming the file and field.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.files import check_header, read_json, write_atomic
from calibrationless.identify.model import (
    EYES,
    MOUNT_FIELDS,
    PARAMETER_NAMES,
    camera_from,
    geometry_from,
    mount_rotation,
)
from drivers.description import CameraIntrinsics, HumanoidGeometry

FORMAT_NAME = "robot-calibration"
FORMAT_VERSION = 1
ROBOT = "icub-v2"
# plausible ranges: a value outside is a broken file, not a robot
_RANGES = {"deg": 45.0, "fx_px": (50.0, 5000.0), "cx_px": (-2000.0, 4000.0), "k": 5.0, "m": 100.0}


class CalibrationFileError(ValueError):
    """A calibration file is missing, malformed, of another version, or holds an impossible value."""


@dataclass
class Calibration:
    values: dict[str, float]
    nominal: dict[str, float]
    std_errors: dict[str, float]  # free parameters only
    root_T_target: np.ndarray
    target_frame: str
    residual_px: dict[str, float] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)

    # the robot it describes -------------------------------------------------------------------------

    def geometry(self) -> HumanoidGeometry:
        return geometry_from(self.values)

    def camera(self, eye: str) -> CameraIntrinsics:
        return camera_from(self.values, eye)

    def mount(self, eye: str) -> np.ndarray:
        return mount_rotation(*(self.values[f"mount.{eye}.{m}"] for m in MOUNT_FIELDS))

    # files ----------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        params = {}
        for name in PARAMETER_NAMES:
            entry: dict[str, Any] = {"value": round(self.values[name], 9), "nominal": round(self.nominal[name], 9)}
            if name in self.std_errors:
                entry["std_error"] = round(self.std_errors[name], 9)
            params[name] = entry
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "robot": ROBOT,
            "target_frame": self.target_frame,
            "root_T_target": [[round(float(v), 12) for v in row] for row in self.root_T_target],
            "parameters": params,
            "residual_px": {k: round(float(v), 4) for k, v in self.residual_px.items()},
            "source": self.source,
        }

    def save(self, path: str | os.PathLike) -> Path:
        # never a half-written calibration under the real name
        return write_atomic(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Calibration:
        data = read_json(path, CalibrationFileError, "calibration file")
        return cls.from_dict(data, str(path))

    @classmethod
    def from_dict(cls, data: Any, source: str = "<calibration>") -> Calibration:
        def fail(where: str, what: str) -> CalibrationFileError:
            return CalibrationFileError(f"{source}: field '{where}' {what}")

        check_header(data, source, CalibrationFileError,
                     {"format": FORMAT_NAME, "version": FORMAT_VERSION, "robot": ROBOT})
        frame = data.get("target_frame")
        if not isinstance(frame, str) or not frame:
            raise fail("target_frame", "must be a non-empty string")
        params = data.get("parameters")
        if not isinstance(params, dict):
            raise fail("parameters", "must be an object")
        unknown = sorted(set(params) - set(PARAMETER_NAMES))
        if unknown:
            raise fail(f"parameters.{unknown[0]}", "is not a parameter of the model")
        values, nominal, se = {}, {}, {}
        for name in PARAMETER_NAMES:
            entry = params.get(name)
            if not isinstance(entry, dict):
                raise fail(f"parameters.{name}", "is missing (an object with 'value' and 'nominal')")
            for key, out in (("value", values), ("nominal", nominal), ("std_error", se)):
                if key not in entry:
                    if key == "std_error":
                        continue
                    raise fail(f"parameters.{name}.{key}", "is missing")
                v = entry[key]
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
                    raise fail(f"parameters.{name}.{key}", f"must be a finite number, got {v!r}")
                out[name] = float(v)
            _check_range(name, values[name], fail)
        mat = data.get("root_T_target")
        try:
            t = np.asarray(mat, dtype=float)
        except (TypeError, ValueError):
            raise fail("root_T_target", "must be a 4x4 matrix of numbers") from None
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise fail("root_T_target", "must be a 4x4 matrix of finite numbers")
        if not (np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-6) and np.linalg.det(t[:3, :3]) > 0
                and np.allclose(t[3], (0, 0, 0, 1))):
            raise fail("root_T_target", "is not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")
        residual = data.get("residual_px", {})
        if not isinstance(residual, dict) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in residual.values()):
            raise fail("residual_px", "must be an object of numbers")
        src = data.get("source", {})
        if not isinstance(src, dict):
            raise fail("source", "must be an object")
        return cls(values, nominal, se, t, frame, {k: float(v) for k, v in residual.items()}, src)


def _check_range(name: str, value: float, fail) -> None:
    if name.endswith("_deg"):
        ok = abs(value) <= _RANGES["deg"] if not name.startswith("target.") else abs(value) <= 360.0
    elif name.endswith(("fx_px", "fy_px")):
        ok = _RANGES["fx_px"][0] <= value <= _RANGES["fx_px"][1]
    elif name.endswith(("cx_px", "cy_px")):
        ok = _RANGES["cx_px"][0] <= value <= _RANGES["cx_px"][1]
    elif name.endswith(("k1", "k2")):
        ok = abs(value) <= _RANGES["k"]
    else:
        ok = abs(value) <= _RANGES["m"]
    if not ok:
        raise fail(f"parameters.{name}.value", f"= {value:g} is outside the plausible range")


def calibration_from(ident, source: dict[str, Any] | None = None) -> Calibration:
    """The calibration file contents of an ``Identification``."""
    return Calibration(
        values=dict(ident.values),
        nominal=dict(ident.nominal),
        std_errors=dict(ident.std_errors),
        root_T_target=np.asarray(ident.root_T_target, dtype=float),
        target_frame=ident.target_frame,
        residual_px=ident.residual_stats(),
        source=dict(source or {}),
    )


__all__ = ["EYES", "Calibration", "CalibrationFileError", "calibration_from"]
