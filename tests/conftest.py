"""Shared fixtures: the authors' original dataset (skipped cleanly when absent)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# pytest puts this folder on sys.path, and it holds a folder named ``drivers`` (tests without an
# __init__.py): the project root goes first, so ``import drivers`` is always the project's package
if sys.path[:1] != [str(ROOT)]:
    sys.path.insert(0, str(ROOT))
ORIGINAL_CSV = Path(
    os.environ.get("ICUB_KATANA_CSV", ROOT.parent / "shared" / "datasets" / "icub-katana-2012" / "thingtolearn.csv")
)


@pytest.fixture
def original_csv() -> Path:
    if not ORIGINAL_CSV.is_file():
        pytest.skip(f"original dataset not present at {ORIGINAL_CSV}")
    return ORIGINAL_CSV


def pytest_addoption(parser):
    parser.addoption(
        "--profile",
        default=None,
        help="device profile (built-in name or .toml) whose real devices the conformance suites test",
    )
