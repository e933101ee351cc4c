"""Camera tests import the shared conformance suite from ``tests/drivers``."""

from __future__ import annotations

import sys
from pathlib import Path

_DRIVERS_TESTS = str(Path(__file__).resolve().parents[1])
if _DRIVERS_TESTS not in sys.path:
    sys.path.insert(0, _DRIVERS_TESTS)
