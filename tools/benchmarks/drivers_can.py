"""CAN driver benchmark: a saturated 1 Mbit/s bus consumed by ``JointBus``, and the lockstep cost.

More in ``docs/modules.md`` (section ``tools.benchmarks.drivers_can``).
"""

from __future__ import annotations

import argparse
import logging
import os
import threading
import time
import uuid
from dataclasses import replace

import can
import numpy as np

from drivers.base import ManualClock, MonotonicClock
from drivers.can_joints import CanJointsConfig, JointBus, JointSpec
from drivers.can_joints.codec import PositionBroadcast, encode_position_broadcast, frame_bit_length
from drivers.description import FEATURE_JOINT_NAMES
from drivers.profiles.icub_can import head_torso_config
from sim_devices.can_boards import CanBoardsEmulator
from sim_devices.plant import ServoBank

log = logging.getLogger(__name__)

BITRATE = 1_000_000
N_ADDRESSES = 15
PATTERN = 0x5A5A5A5A


def _frame(address: int, counter: int) -> tuple[int, bytes]:
    f = encode_position_broadcast(PositionBroadcast(address, (counter, counter ^ PATTERN)))
    return f.arbitration_id, f.data


def _bench_config(channel: str) -> CanJointsConfig:
    joints = {
        f"a{addr:02d}_{axis}": JointSpec(addr, axis, -2.0e9, 2.0e9, 1.0, encoder_ticks_per_deg=1.0)
        for addr in range(1, N_ADDRESSES + 1)
        for axis in (0, 1)
    }
    return CanJointsConfig(
        joints=joints,
        channel=channel,
        receive="thread",
        stale_after_s=5.0,
        connect_timeout_s=5.0,
        send_limits_on_connect=False,
    )


class _Checker:
    """Listens to the driver's decoded positions and checks every counter."""

    def __init__(self, send_times: np.ndarray) -> None:
        self.expected = [0] * (N_ADDRESSES + 1)
        self.received = [0] * (N_ADDRESSES + 1)
        self.gaps = 0
        self.out_of_order = 0
        self.corrupt = 0
        self.latencies: list[float] = []
        self.first_t: float | None = None
        self.last_t = 0.0
        self.send_times = send_times
        self._axis0: dict[int, int] = {}

    def __call__(self, name: str, reading) -> None:
        now = time.perf_counter()
        addr, axis = int(name[1:3]), int(name[-1])
        v = int(reading.value)
        if v < 0:  # lead-in before the timed stream
            return
        if axis == 0:
            exp = self.expected[addr]
            if v > exp:
                self.gaps += v - exp
            elif v < exp:
                self.out_of_order += 1
            self.expected[addr] = max(exp, v + 1)
            self.received[addr] += 1
            self._axis0[addr] = v
            idx = v * N_ADDRESSES + (addr - 1)
            if idx < len(self.send_times) and self.send_times[idx] > 0:
                self.latencies.append(now - self.send_times[idx])
            if self.first_t is None:
                self.first_t = now
            self.last_t = now
        elif v != (self._axis0.get(addr, -1) ^ PATTERN):
            self.corrupt += 1


def _saturated(duration_s: float) -> dict:
    channel = f"bench-can-{uuid.uuid4().hex}"
    # one frame per address, then the paced stream; lengths computed up front so the generator is lean
    n_total = int(duration_s * BITRATE / 100)  # more than the wire can carry in duration_s
    frames = []
    bits = np.empty(n_total)
    for i in range(n_total):
        addr, counter = 1 + i % N_ADDRESSES, i // N_ADDRESSES
        can_id, data = _frame(addr, counter)
        frames.append(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        bits[i] = frame_bit_length(can_id, data)
    wire_time = np.cumsum(bits) / BITRATE
    send_times = np.zeros(n_total)
    producer = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    started = threading.Event()
    sent = [0]
    backlog = [0]
    clock = MonotonicClock()
    cfg = _bench_config(channel)
    driver = JointBus(cfg, clock)
    checker = _Checker(send_times)
    driver.add_listener(checker)

    lead_in = []
    for addr in range(1, N_ADDRESSES + 1):
        can_id, data = _frame(addr, -1)
        lead_in.append(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def generate() -> None:
        # lead-in frames (counter -1) until the driver is connected, then the timed stream
        while not started.is_set() and not stop.is_set():
            for m in lead_in:
                producer.send(m)
            clock.sleep(0.005)
        t0 = time.perf_counter()
        i = 0
        while not stop.is_set() and i < n_total:
            now = time.perf_counter() - t0
            if now >= duration_s:
                break
            while i < n_total and wire_time[i] <= now:
                send_times[i] = time.perf_counter()
                producer.send(frames[i])
                i += 1
            sent[0] = i
            backlog[0] = max(backlog[0], i - sum(checker.received))
            clock.sleep(0.0002)
        sent[0] = i

    gen = threading.Thread(target=generate, name="can-traffic", daemon=True)
    gen.start()
    try:
        driver.connect()
        t_start = time.perf_counter()
        started.set()
        gen.join(timeout=duration_s + 30)
        t_sent = time.perf_counter()
        # let the consumer finish what is queued (it must catch up quickly when it keeps up)
        deadline = time.perf_counter() + 5.0
        while sum(checker.received) < sent[0] and time.perf_counter() < deadline:
            clock.sleep(0.001)
        drain_lag_s = max(0.0, checker.last_t - t_sent)
        stats = dict(driver.stats)
    finally:
        stop.set()
        driver.close()
        producer.shutdown()
    n_sent = sent[0]
    n_received = sum(checker.received)
    # a frame is lost if it never reached the listener (tail included) or arrived corrupted
    lost = max(n_sent - n_received, checker.gaps) + checker.corrupt
    span = (checker.last_t - checker.first_t) if checker.first_t is not None else 0.0
    lat = np.asarray(checker.latencies) * 1e3
    offered_s = max(t_sent - t_start, 1e-9)
    return {
        "can_frames_per_s": n_received / span if span > 0 else 0.0,
        "can_frames_lost": int(lost),
        "can_frames_sent": int(n_sent),
        "can_frames_received": int(n_received),
        "can_offered_frames_per_s": n_sent / offered_s,
        "can_wire_bits_per_frame": float(bits[:n_sent].mean()),
        "can_sequence_gaps": int(checker.gaps),
        "can_out_of_order": int(checker.out_of_order),
        "can_corrupt": int(checker.corrupt),
        "can_latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else float("nan"),
        "can_latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "can_latency_max_ms": float(lat.max()) if lat.size else float("nan"),
        "can_max_backlog_frames": int(backlog[0]),
        "can_drain_lag_ms": drain_lag_s * 1e3,
        "can_duration_s": float(offered_s),
        "can_driver_malformed": int(stats.get("malformed", 0)),
    }


def _poll_drain(n_frames: int) -> dict:
    channel = f"bench-can-{uuid.uuid4().hex}"
    producer = can.Bus(interface="virtual", channel=channel)
    clock = ManualClock()
    cfg = _bench_config(channel)
    driver = JointBus(replace(cfg, receive="poll"), clock)
    try:
        lead_in = []
        for addr in range(1, N_ADDRESSES + 1):
            cid, data = _frame(addr, 0)
            lead_in.append(can.Message(arbitration_id=cid, data=data, is_extended_id=False))
        feeding = [True]

        def feed(_t: float) -> None:
            if feeding[0]:
                for m in lead_in:
                    producer.send(m)

        clock.add_listener(feed)  # boards that answer the driver's connect, tick by tick
        driver.connect()
        feeding[0] = False
        driver.poll()
        msgs = []
        for i in range(n_frames):
            cid, data = _frame(1 + i % N_ADDRESSES, 1 + i // N_ADDRESSES)
            msgs.append(can.Message(arbitration_id=cid, data=data, is_extended_id=False))
        for m in msgs:
            producer.send(m)
        t0 = time.perf_counter()
        got = driver.poll()
        dt = time.perf_counter() - t0
    finally:
        driver.close()
        producer.shutdown()
    return {"can_poll_frames_per_s": got / dt if dt > 0 else 0.0, "can_poll_frames": int(got)}


def _lockstep(sim_s: float) -> dict:
    names = list(FEATURE_JOINT_NAMES)  # head then torso, in the boards' order
    limits = dict.fromkeys(names, (-30.0, 30.0))
    cfg = head_torso_config(limits, dict.fromkeys(names, 100.0), channel=f"bench-can-{uuid.uuid4().hex}")
    clock = ManualClock()
    bank = ServoBank()
    for n in names:
        bank.add_joint(n, 0.0, 100.0, 1000.0, -40.0, 40.0)
    emu = CanBoardsEmulator(bank, cfg, clock, step_plant=True).start()
    bus = JointBus(cfg, clock)
    rng = np.random.default_rng(0)
    try:
        bus.connect()
        bus.activate()
        t0_sim = clock.now()
        t0 = time.perf_counter()
        next_move = t0_sim
        reads = 0
        while clock.now() - t0_sim < sim_s:
            if clock.now() >= next_move:
                bus.move_to({n: float(rng.uniform(-25, 25)) for n in names}, 80.0)
                next_move += 0.5
            for _ in range(10):
                clock.sleep(0.001)
            bus.positions()
            reads += 1
        wall = time.perf_counter() - t0
        sim = clock.now() - t0_sim
    finally:
        bus.close()
        emu.close()
    return {
        "can_lockstep_realtime_factor": sim / wall,
        "can_lockstep_us_per_tick": wall / (sim / 0.001) * 1e6,
        "can_lockstep_frames_received": int(bus.stats["frames_received"]),
    }


def bench_can(duration_s: float = 10.0, quick: bool = False) -> dict:
    """Run the CAN benchmarks; ``quick`` shortens the saturated run to 3 s."""
    if quick:
        duration_s = min(duration_s, 3.0)
    result = {"cores": os.cpu_count() or 0}
    result.update(_saturated(duration_s))
    result.update(_poll_drain(20_000 if quick else 100_000))
    result.update(_lockstep(2.0 if quick else 10.0))
    return result


ROWS = [
    ("saturated bus: frames consumed / s", "can_frames_per_s", ">= 8000"),
    ("saturated bus: frames offered / s (1 Mbit/s)", "can_offered_frames_per_s", ""),
    ("saturated bus: frames lost", "can_frames_lost", "0"),
    ("saturated bus: latency p50 (ms)", "can_latency_p50_ms", ""),
    ("saturated bus: latency p99 (ms)", "can_latency_p99_ms", ""),
    ("saturated bus: max backlog (frames)", "can_max_backlog_frames", ""),
    ("poll-mode drain: frames / s", "can_poll_frames_per_s", ""),
    ("lockstep head+torso: sim s per wall s", "can_lockstep_realtime_factor", ""),
]


def print_table(result: dict) -> None:
    print(f"{'CAN figure':48s} {'value':>12s}  goal")
    for label, key, goal in ROWS:
        v = result.get(key, float("nan"))
        print(f"{label:48s} {v:12.2f}  {goal}" if isinstance(v, float) else f"{label:48s} {v:12d}  {goal}")


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    return [
        ("CAN frames consumed / s (saturated 1 Mbit/s)", result["can_frames_per_s"], 8000.0, ">= 8000, 0 lost"),
        ("CAN frames lost", result["can_frames_lost"], 0, "0"),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    result = bench_can(args.duration, args.quick)
    print_table(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
