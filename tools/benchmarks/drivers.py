"""``bench drivers``: bus throughput, serial round trips and stereo pairing cost of the device drivers.

More in ``docs/modules.md`` (section ``tools.benchmarks.drivers``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from drivers.base import ManualClock
from drivers.camera import StereoCamera, StreamSettings, start_camera

NAME = "drivers"
HELP = "CAN throughput, Katana/Dynamixel round trips, stereo pairing cost"

GOALS = {
    "can_frames_per_s": ">= 8000",
    "can_frames_lost": "0",
    "katana_read_rtt_ratio": "<= 1.5",
    "dxl_sync_read_6_ms": "<= 2 (median)",
    "stereo_pairing_ms": "<= 1",
    "dxl_sync_read_6_ms_delay_0": "ratio <= 2",
    "dxl_sync_read_6_ms_delay_500us": "ratio <= 1.5",
    "katana_spline_start_ratio": "<= 1.5",
    "camera_stream_latency_ms": "<= 33 (one frame)",
    "camera_stream_fps": ">= 29 (of 30)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--can-duration", type=float, default=10.0, help="saturated CAN run, s (default 10)")
    parser.add_argument("--pairs", type=int, default=3000, help="stereo pairs to time (default 3000)")
    parser.add_argument("--only", choices=("can", "serial", "stereo", "stream"), action="append",
                        help="run only these parts (repeatable)")


class _BlankSource:
    """A frame source that counts its renders; the timed loops never read an image."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, timestamp_s: float, width_px: int, height_px: int) -> np.ndarray:
        self.calls += 1
        return np.zeros((height_px, width_px, 3), np.uint8)


def _stereo_rig(faults: bool, seed: int = 0):
    from sim_devices.cameras import CameraFaults, SimCamera

    clock = ManualClock()
    sources = (_BlankSource(), _BlankSource())
    f_left = CameraFaults(drop_rate=0.05, seed=seed) if faults else None
    f_right = CameraFaults(drop_rate=0.05, skew_rate=0.05, skew_s=0.012, seed=seed + 1) if faults else None
    left = SimCamera("left", sources[0], clock, phase_s=0.0, faults=f_left)
    right = SimCamera("right", sources[1], clock, phase_s=0.001, faults=f_right)
    for cam in (left, right):
        start_camera(cam, StreamSettings(640, 480, "BGR3", 30.0, 4))
    stereo = StereoCamera(left, right, max_skew_s=0.005, clock=clock)
    stereo.connect()
    stereo.start()
    return stereo, clock, sources


def bench_stereo(pairs: int = 3000) -> dict:
    """Time ``grab_pair`` + ``release`` per pair (no image is read, so nothing is rendered)."""
    out: dict = {}
    for label, faults in (("", False), ("_faults", True)):
        stereo, clock, sources = _stereo_rig(faults)
        for _ in range(20):  # warm-up
            stereo.release(stereo.grab_pair(timeout_s=1.0, latest=False))
        times = np.empty(pairs)
        skews = np.empty(pairs)
        for i in range(pairs):
            t0 = time.perf_counter()
            p = stereo.grab_pair(timeout_s=1.0, latest=False)
            stereo.release(p)
            times[i] = time.perf_counter() - t0
            skews[i] = abs(p.skew_s)
        assert sources[0].calls == sources[1].calls == 0
        out[f"stereo_pairing{label}_ms"] = float(np.median(times) * 1e3)
        out[f"stereo_pairing{label}_p99_ms"] = float(np.percentile(times, 99) * 1e3)
        out[f"stereo_pairing{label}_max_skew_ms"] = float(skews.max() * 1e3)
        if faults:
            s = stereo.stats
            out["stereo_faults_too_skewed"] = int(s.too_skewed)
            out["stereo_faults_sequence_gaps"] = int(stereo.left.stats.sequence_gaps + stereo.right.stats.sequence_gaps)
        stereo.close()

    # the collection loop's case: the robot moved for a while, now grab one pair at the settled pose
    stereo, clock, sources = _stereo_rig(False)
    n = max(50, pairs // 20)
    times = np.empty(n)
    renders = np.empty(n)
    for i in range(n):
        clock.advance(2.0)
        t_settled = clock.now()
        before = sources[0].calls + sources[1].calls
        t0 = time.perf_counter()
        p = stereo.grab_pair(timeout_s=1.0, not_before_s=t_settled)
        times[i] = time.perf_counter() - t0
        _ = p.images  # the caller reads the two images: the only renders
        stereo.release(p)
        renders[i] = sources[0].calls + sources[1].calls - before
    out["stereo_settled_grab_ms"] = float(np.median(times) * 1e3)
    out["stereo_settled_renders_per_pair"] = float(renders.mean())
    stereo.close()
    return out


ROWS = [
    ("CAN: frames consumed / s (saturated 1 Mbit/s)", "can_frames_per_s", "{:.0f}"),
    ("CAN: frames lost", "can_frames_lost", "{:d}"),
    ("Katana: position read RTT / wire time", "katana_read_rtt_ratio", "{:.3f}"),
    ("Dynamixel: sync read of 6 servos, median (ms)", "dxl_sync_read_6_ms", "{:.3f}"),
    ("Dynamixel: sync read 6, return delay 500 us (ms)", "dxl_sync_read_6_ms_delay_500us", "{:.3f}"),
    ("  wire time incl. 6 x 500 us (ms)", "dxl_sync_read_6_wire_ms_delay_500us", "{:.3f}"),
    ("  ratio", "dxl_sync_read_6_ratio_delay_500us", "{:.3f}"),
    ("Dynamixel: sync read 6, return delay 0 (ms)", "dxl_sync_read_6_ms_delay_0", "{:.3f}"),
    ("  wire time (ms)", "dxl_sync_read_6_wire_ms_delay_0", "{:.3f}"),
    ("  ratio", "dxl_sync_read_6_ratio_delay_0", "{:.3f}"),
    ("Katana: spline upload + start / wire time", "katana_spline_start_ratio", "{:.3f}"),
    ("  segments per five-motor move", "katana_spline_segments_per_move", "{:.0f}"),
    ("camera over MJPEG/HTTP: latency, median (ms)", "camera_stream_latency_ms", "{:.1f}"),
    ("camera over MJPEG/HTTP: frames / s", "camera_stream_fps", "{:.2f}"),
    ("stereo: pairing per pair, median (ms)", "stereo_pairing_ms", "{:.4f}"),
    ("stereo: pairing per pair, p99 (ms)", "stereo_pairing_p99_ms", "{:.4f}"),
    ("stereo: pairing with camera faults, median (ms)", "stereo_pairing_faults_ms", "{:.4f}"),
    ("stereo: settled-pose grab after a move (ms)", "stereo_settled_grab_ms", "{:.4f}"),
    ("stereo: renders per settled-pose pair", "stereo_settled_renders_per_pair", "{:.2f}"),
]


def print_table(result: dict) -> None:
    print(f"{'figure':50s} {'value':>12s}  goal")
    for label, key, fmt in ROWS:
        if key not in result:
            continue
        v = result[key]
        if isinstance(v, float) and fmt.endswith("d}"):
            v = round(v)
        text = fmt.format(v) if isinstance(v, (int, float)) else str(v)
        print(f"{label:50s} {text:>12s}  {GOALS.get(key, '')}")


def run(args: argparse.Namespace) -> dict:
    parts = set(getattr(args, "only", None) or ("can", "serial", "stereo", "stream"))
    quick = bool(getattr(args, "quick", False))
    result: dict = {}
    if "can" in parts:
        from tools.benchmarks.drivers_can import bench_can

        result.update(bench_can(getattr(args, "can_duration", 10.0), quick=quick))
    if "serial" in parts:
        from tools.benchmarks.drivers_serial import (
            bench_dxl,
            bench_dxl_return_delay,
            bench_katana,
            bench_katana_spline,
        )

        result.update(bench_katana(quick=quick))
        result.update(bench_dxl(quick=quick))
        result.update(bench_dxl_return_delay(quick=quick))
        result.update(bench_katana_spline(quick=quick))
    if "stream" in parts:
        from tools.benchmarks.drivers_stream import bench_camera_stream

        result.update(bench_camera_stream(quick=quick))
    if "stereo" in parts:
        pairs = getattr(args, "pairs", 3000)
        result.update(bench_stereo(min(pairs, 500) if quick else pairs))
    print_table(result)
    return result


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    rows = []
    for key, label, baseline in (
        ("can_frames_per_s", "CAN frames consumed / s (saturated 1 Mbit/s)", 8000.0),
        ("can_frames_lost", "CAN frames lost", 0),
        ("katana_read_rtt_ratio", "Katana read RTT / wire time", 1.5),
        ("dxl_sync_read_6_ms", "Dynamixel sync read 6 servos (ms)", 2.0),
        ("stereo_pairing_ms", "stereo pairing per pair (ms)", 1.0),
        ("katana_spline_start_ratio", "Katana spline upload + start / wire time", 1.5),
        ("camera_stream_latency_ms", "camera MJPEG/HTTP latency (ms)", 33.0),
    ):
        if key in result:
            rows.append((label, result[key], baseline, GOALS[key]))
    return rows
