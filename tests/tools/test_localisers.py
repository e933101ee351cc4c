"""The localisers by name: each needs what it is built from, and the oracle only ever a true instance."""

from __future__ import annotations

import pytest

from calibrationless.geometry import GeometricLocaliser
from calibrationless.localisers import LocaliserChoiceError, make_localiser
from sim_devices.instance import RobotInstance


def test_each_localiser_needs_what_it_is_built_from():
    assert isinstance(make_localiser("geometric-nominal", None), GeometricLocaliser)
    for kind, needs in (("learned", "--model"), ("geometric-calibrated", "--calibration"),
                        ("geometric-oracle", "true instance"), ("nonsense", "unknown localiser")):
        with pytest.raises(LocaliserChoiceError, match=needs):
            make_localiser(kind, None)


def test_the_oracle_triangulates_with_the_instance_it_is_given():
    oracle = make_localiser("geometric-oracle", None, oracle_instance=RobotInstance.sample(3))
    assert isinstance(oracle, GeometricLocaliser)
    assert oracle.geometry != GeometricLocaliser.nominal().geometry
