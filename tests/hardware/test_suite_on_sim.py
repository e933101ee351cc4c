"""The hardware conformance module itself works: run a few of its checks with ``--profile sim`` (the
emulators stand in for the robot), and see everything skip without ``--profile``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MODULE = "tests/hardware/test_conformance_hw.py"


def _pytest(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pytest", MODULE, "-q", "-p", "no:cacheprovider", "-rs", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_a_few_checks_pass_against_the_simulated_profile():
    r = _pytest("--profile", "sim", "-k", "test_joint_names or test_reads_every_joint or test_identify "
                "or test_capability")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    tail = r.stdout.strip().splitlines()[-1]
    assert "passed" in tail and "skipped" not in tail and "failed" not in tail, tail
    # one check per joint bus, one for the placer, one per camera
    assert int(tail.split()[0]) >= 3 + 1 + 1 + 2


def test_without_a_profile_everything_skips():
    r = _pytest("-k", "test_joint_names or test_identify")
    assert r.returncode == 0, r.stdout[-2000:]
    tail = r.stdout.strip().splitlines()[-1]
    assert "skipped" in tail and "passed" not in tail, tail
    assert "no --profile given" in r.stdout
