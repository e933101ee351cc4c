"""The saturated-bus benchmark's loss accounting, on a short run (figures come from ``bench``)."""

from __future__ import annotations

import numpy as np

from tools.benchmarks.drivers_can import _Checker, _saturated


class _R:
    def __init__(self, v: float) -> None:
        self.value = v


def test_checker_counts_gaps_reorders_and_corruption():
    c = _Checker(np.zeros(100))
    for v in (0, 1, 3, 2):
        c("a01_0", _R(v))
        c("a01_1", _R(v ^ 0x5A5A5A5A))
    c("a01_0", _R(4))
    c("a01_1", _R(123))
    assert (c.gaps, c.out_of_order, c.corrupt, c.received[1]) == (1, 1, 1, 5)


def test_short_saturated_run_loses_nothing():
    r = _saturated(0.5)
    assert r["can_frames_sent"] > 1000
    assert r["can_frames_received"] == r["can_frames_sent"]
    assert r["can_frames_lost"] == 0 and r["can_corrupt"] == 0 and r["can_out_of_order"] == 0
