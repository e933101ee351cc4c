"""The devices of ``--profile``: one workcell per test session, each device handed over fresh.

``pytest tests/hardware --profile my-robot.toml`` builds the profile's devices (not connected) and
runs the conformance suites of ``tests/drivers`` against them; without ``--profile`` every test here
is skipped. A simulated profile (``--profile sim``) runs the same suites against the emulators,
which is how the suites themselves are checked. Tests that move a real robot run only with
``HW_ALLOW_MOTION=1`` in the environment.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parent
for _p in (str(_HERE.parent / "drivers"), str(_HERE)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from hw_profile import profile_option  # noqa: E402


def pytest_addoption(parser):
    # The top-level conftest registers --profile for the whole suite; registering it here as well
    # lets `pytest tests/hardware --profile ...` work from a checkout whose top-level conftest lacks it.
    try:
        parser.addoption("--profile", default=None, help="device profile (built-in name or .toml) to test")
    except ValueError:
        pass


@pytest.fixture(scope="session")
def hw_profile(pytestconfig):
    name = profile_option(pytestconfig)
    if not name:
        pytest.skip("no --profile given: the hardware conformance suites need a device profile")
    from drivers.profile import ProfileError, load_profile

    try:
        return load_profile(name)
    except ProfileError as exc:
        pytest.fail(f"--profile {name}: {exc}", pytrace=False)


@pytest.fixture(scope="session")
def workcell(hw_profile):
    """Every device of the profile, created but not connected (each test connects what it tests)."""
    from drivers.workcell import open_workcell

    wc = open_workcell(hw_profile, connect=False)
    yield wc
    wc.close()


@pytest.fixture
def motion_allowed(hw_profile):
    """Skip a test that moves the robot, unless the profile is simulated or HW_ALLOW_MOTION=1."""
    if hw_profile.sim is None and os.environ.get("HW_ALLOW_MOTION") != "1":
        pytest.skip("moves the robot: set HW_ALLOW_MOTION=1 (robot clear, emergency stop at hand)")
