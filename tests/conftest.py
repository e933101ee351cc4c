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


# The numerics tests: the ones whose results come from BLAS, libm or torch kernels. `.ci/run` runs
# them again under other OpenBLAS kernels and thread counts, so a test that holds only with this
# machine's kernels fails on the submitting machine too.
NUMERICS_PATHS = (
    "learning/",
    "dataset/",
    "sim/test_kinematics.py",
    "sim/test_geometry_triangulation.py",
    "sim/test_instance.py",
    "sim/test_world.py",
    "sim/test_sampler_dataset.py",
    "controller/test_kinematics_ctrl.py",
    "controller/test_gaze.py",
)


def pytest_collection_modifyitems(config, items):
    tests_dir = Path(__file__).resolve().parent
    for item in items:
        try:
            rel = Path(str(item.fspath)).resolve().relative_to(tests_dir).as_posix()
        except ValueError:
            continue
        if rel.startswith(NUMERICS_PATHS):
            item.add_marker(pytest.mark.numerics)


def _blas_kernels() -> list[dict]:
    import numpy  # noqa: F401  (loads numpy's OpenBLAS so threadpoolctl sees it)
    import threadpoolctl

    return threadpoolctl.threadpool_info()


def pytest_report_header(config):
    rows = [f"{i.get('internal_api')} {i.get('architecture', '?')} threads={i.get('num_threads')}"
            for i in _blas_kernels()]
    return "blas: " + "; ".join(rows)


def pytest_configure(config):
    # EXPECT_OPENBLAS_ARCH names the kernel a forced run must use (threadpoolctl's name for it): a
    # run that silently fell back to the machine's own kernel would prove nothing
    want = os.environ.get("EXPECT_OPENBLAS_ARCH")
    if want:
        got = {i.get("architecture") for i in _blas_kernels() if i.get("internal_api") == "openblas"}
        if got != {want}:
            raise pytest.UsageError(f"EXPECT_OPENBLAS_ARCH={want} but OpenBLAS runs {sorted(map(str, got))}")
