"""The localisers a reach can be guided by, by name: the learned one and the geometric baselines.

``learned`` is a model file checked against the robot it is used on; ``geometric-*`` triangulate with the nominal,
the lab-calibrated, the identified or (for scoring only) the simulated instance's true kinematics and cameras.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from calibrationless.dataset.identity import instance_fingerprint

LOCALISERS = ("learned", "geometric-nominal", "geometric-calibrated", "geometric-oracle", "geometric-identified")


class LocaliserChoiceError(ValueError):
    """A localiser was asked for without what it needs (a model, a calibration), or by an unknown name."""


def load_learned(path: Path, instance: Any, profile_name: str | None = None):
    """The numpy runtime for ``path``; refuses another feature layout and another robot (one line)."""
    from calibrationless.runtime import Localiser

    loc = Localiser.load(path)
    loc.check_robot(instance_seed=instance.seed, instance_fingerprint=instance_fingerprint(instance.to_dict()),
                    profile=profile_name)
    return loc


def make_localiser(kind: str, model: Any | None, calibration: Any | None = None, *,
                   oracle_instance: Any | None = None):
    """The localiser ``kind``; ``calibration`` (a ``StereoCalibration``) for geometric-calibrated;
    ``oracle_instance`` (a simulated robot's true instance, passed only by scoring tools) for the oracle."""
    from calibrationless.geometry import CalibratedGeometricLocaliser, GeometricLocaliser, oracle_localiser

    if kind == "learned":
        if model is None:
            raise LocaliserChoiceError("--localiser learned needs --model")
        return model
    if kind == "geometric-nominal":
        return GeometricLocaliser.nominal()
    if kind == "geometric-identified":  # `model` is the identified localiser loaded from --calibration
        return model
    if kind == "geometric-calibrated":
        if calibration is None:
            raise LocaliserChoiceError(
                "--localiser geometric-calibrated needs --calibration FILE (from calibrate-cameras)")
        return CalibratedGeometricLocaliser(calibration)
    if kind == "geometric-oracle":
        if oracle_instance is None:
            raise LocaliserChoiceError("--localiser geometric-oracle needs a simulated robot (its true instance)")
        return oracle_localiser(oracle_instance)
    raise LocaliserChoiceError(f"unknown localiser {kind!r} (one of {', '.join(LOCALISERS)})")
