"""Stereo pairing: pairs within the maximum skew, never beyond it; faults counted, never paired."""

from __future__ import annotations

import pytest

from drivers.base import DeviceError, DeviceTimeout, ManualClock
from drivers.camera import Frame, StereoCamera, StreamSettings, start_camera
from sim_devices.cameras import CameraFaults, SimCamera, checkerboard_source


def rig(right_phase_s=0.001, max_skew_s=0.005, left_faults=None, right_faults=None, buffers=4, start=True):
    clock = ManualClock()
    left = SimCamera("left", checkerboard_source(), clock, phase_s=0.0, faults=left_faults)
    right = SimCamera("right", checkerboard_source(), clock, phase_s=right_phase_s, faults=right_faults)
    stereo = StereoCamera(left, right, max_skew_s)
    if start:
        for cam in (left, right):
            start_camera(cam, StreamSettings(320, 240, "BGR3", 30.0, buffers))
        stereo.connect()
        stereo.start()
    return stereo, clock


def collect(stereo, n, **kw):
    pairs = []
    for _ in range(n):
        p = stereo.grab_pair(timeout_s=1.0, **kw)
        pairs.append((p.left.timestamp, p.right.timestamp, p.left.sequence, p.right.sequence))
        stereo.release(p)
    return pairs


def test_pairs_are_within_the_skew_and_advance():
    stereo, _ = rig()
    pairs = collect(stereo, 50, latest=False)
    assert all(abs(r - l - 0.001) < 1e-9 for l, r, *_ in pairs)
    assert all(b[0] > a[0] for a, b in zip(pairs, pairs[1:], strict=False))
    assert stereo.stats.pairs == 50
    assert stereo.stats.max_abs_skew_s == pytest.approx(0.001)


def test_oldest_first_pairing_keeps_every_frame():
    stereo, _ = rig()
    pairs = collect(stereo, 30, latest=False)
    assert [p[2] for p in pairs] == list(range(30))
    # the right camera's first frame (1 ms after STREAMON) came before the left one existed
    assert [p[3] for p in pairs] == list(range(1, 31))
    assert (stereo.stats.too_skewed_left, stereo.stats.too_skewed_right) == (0, 1)


def test_frames_too_far_apart_are_never_paired():
    stereo, clock = rig(right_phase_s=0.012, max_skew_s=0.005)
    with pytest.raises(DeviceTimeout, match="no pair within 5 ms skew"):
        stereo.grab_pair(timeout_s=0.5)
    assert stereo.stats.pairs == 0
    assert stereo.stats.too_skewed >= 20
    assert stereo.stats.timeouts == 1
    # nothing was kept back: every buffer is available to the cameras again, or pending pairing
    assert stereo.left.buffer_count == 4


def test_a_skew_just_inside_the_limit_pairs():
    stereo, _ = rig(right_phase_s=0.005, max_skew_s=0.005)
    p = stereo.grab_pair(timeout_s=0.5)
    assert p.skew_s == pytest.approx(0.005)


def test_skewed_frames_are_rejected_and_counted():
    stereo, _ = rig(right_faults=CameraFaults(skew_rate=0.3, skew_s=0.012, seed=2))
    pairs = collect(stereo, 100, latest=False)
    assert all(abs(r - l) <= 0.005 for l, r, *_ in pairs)
    assert stereo.right.counters.skew_injected > 20
    assert stereo.stats.too_skewed >= stereo.right.counters.skew_injected - 2


def test_stale_frames_are_never_paired():
    # stale repeats need an image rendered before: read every pair's images
    stereo, _ = rig(left_faults=CameraFaults(stale_rate=0.2, seed=4), right_faults=CameraFaults(stale_rate=0.2, seed=5))
    stamps = []
    for _ in range(100):
        p = stereo.read_pair(timeout_s=1.0, latest=False)
        stamps.append(p.left.timestamp)
        assert not p.left.stale and not p.right.stale
        assert abs(p.skew_s) <= 0.005
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    injected = stereo.left.counters.stale_injected + stereo.right.counters.stale_injected
    assert injected > 10
    assert stereo.stats.stale == injected


def test_dropped_frames_show_in_the_report_and_pairs_stay_valid():
    stereo, _ = rig(left_faults=CameraFaults(drop_rate=0.1, seed=1), right_faults=CameraFaults(drop_rate=0.1, seed=9))
    pairs = collect(stereo, 100, latest=False)
    assert all(abs(r - l) <= 0.005 for l, r, *_ in pairs)
    report = stereo.report()
    assert report["left"]["sequence_gaps"] == stereo.left.counters.dropped_fault > 0
    assert report["right"]["sequence_gaps"] == stereo.right.counters.dropped_fault > 0
    assert stereo.stats.too_skewed > 0  # a frame whose partner was dropped cannot pair


def test_error_frames_are_skipped():
    stereo, _ = rig(left_faults=CameraFaults(error_rate=0.2, seed=6))
    for _ in range(50):
        p = stereo.grab_pair(timeout_s=1.0, latest=False)
        assert not p.left.error
        stereo.release(p)
    assert stereo.stats.error_left == stereo.left.counters.error_injected > 0


def test_after_a_long_wait_the_newest_pair_comes_at_the_cost_of_one_render_per_eye():
    stereo, clock = rig()
    clock.advance(30.0)  # a long move; the buffers filled right after STREAMON, the rest dropped
    t_settled = clock.now()
    p = stereo.read_pair(timeout_s=1.0, not_before_s=t_settled)
    assert p.left.timestamp >= t_settled
    assert p.left.timestamp - t_settled <= 1 / 30 + 1e-9  # at most one frame period of simulated time
    assert stereo.left.counters.renders == 1 and stereo.right.counters.renders == 1
    assert stereo.stats.discarded_old >= 8


def test_latest_supersedes_older_pairs():
    stereo, clock = rig(buffers=8)
    stereo.release(stereo.grab_pair(timeout_s=1.0))
    clock.advance(4 / 30 + 0.0005)
    p = stereo.grab_pair(timeout_s=1.0)
    assert clock.now() - p.left.timestamp < 1 / 30
    assert stereo.stats.superseded == 3  # four pairs were waiting, the newest is returned
    assert stereo.stats.too_skewed_left == 0
    stereo.release(p)


def test_grab_needs_streaming_cameras():
    stereo, _ = rig(start=False)
    stereo.connect()
    with pytest.raises(DeviceError, match="not streaming"):
        stereo.grab_pair(timeout_s=0.1)


def test_pair_properties():
    stereo, _ = rig(right_phase_s=0.002)
    p = stereo.grab_pair(timeout_s=1.0)
    assert p.timestamp == pytest.approx((p.left.timestamp + p.right.timestamp) / 2)
    assert p.sequences == (p.left.sequence, p.right.sequence)
    left_img, right_img = p.images
    assert left_img.shape == right_img.shape == (240, 320, 3)
    stereo.release(p)
    stereo.close()
    assert not stereo.left.is_connected and not stereo.right.is_connected


def test_a_lone_frame_that_can_never_pair_gives_its_buffer_back():
    clock = ManualClock()
    left = SimCamera("left", checkerboard_source(), clock)
    right = SimCamera("right", checkerboard_source(), clock, phase_s=0.001)
    stereo = StereoCamera(left, right, 0.005)
    stereo.connect()
    stereo.start()
    # hand-feed the pairing: a right frame far ahead makes the pending left frame hopeless
    f = left.dequeue(1.0)
    stereo._accept("left", f, None)
    stereo._last_ts["right"] = f.timestamp + 0.02
    assert stereo._pair(latest=True) is None
    assert stereo.stats.too_skewed_left == 1
    assert not stereo._pending["left"]
    assert isinstance(f, Frame)


def test_bad_arguments():
    stereo, _ = rig(start=False)
    with pytest.raises(ValueError, match="max_skew_s"):
        StereoCamera(stereo.left, stereo.right, -1.0)
