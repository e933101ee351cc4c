"""Serial-driver figures for ``bench drivers``: Katana position-read round trip, Dynamixel sync read.

More in ``docs/modules.md`` (section ``tools.benchmarks.drivers_serial``).
"""

from __future__ import annotations

import dataclasses
import statistics
import time

from drivers.base import ManualClock
from drivers.description import HEAD_JOINT_NAMES
from drivers.dynamixel import DxlJointSpec, DynamixelConfig, DynamixelJoints
from drivers.katana import KatanaArm, KatanaConfig
from sim_devices.dxl_servo import servo_specs_from_config
from sim_devices.dxl_servos import DxlServoChain
from sim_devices.katana_config import KatanaFirmwareConfig, katana_servo_bank
from sim_devices.katana_fw import KatanaFirmware
from sim_devices.plant import ServoBank

KATANA_BAUD = 57600
KATANA_READ_BYTES = 8 + 15  # 'N' 3 request + reply (with CRC)
DXL_BAUD = 1_000_000
DXL_SYNC_READ_WIRE_MS = (14 + 6 + 6 * 15) * 10 / DXL_BAUD * 1e3  # request + 6 status packets
HEAD = HEAD_JOINT_NAMES


def _stats_ms(samples_s: list[float]) -> tuple[float, float]:
    ordered = sorted(samples_s)
    return statistics.median(ordered) * 1e3, ordered[int(0.9 * (len(ordered) - 1))] * 1e3


def bench_katana(quick: bool = False) -> dict:
    """Median 'N' 3 round trip of the Katana driver over a paced pty, and its ratio to the wire time."""
    n = 200 if quick else 1000
    clock = ManualClock()
    fw = KatanaFirmware(katana_servo_bank(), clock, config=KatanaFirmwareConfig(calibrated=True, pace=True))
    fw.start()
    arm = KatanaArm(KatanaConfig(port=fw.port, assume_calibrated=True), clock)
    try:
        arm.connect()
        for _ in range(20):  # warm up
            arm.read_positions_enc()
        samples = []
        for _ in range(n):
            t0 = time.perf_counter()
            arm.read_positions_enc()
            samples.append(time.perf_counter() - t0)
        retries = arm.stats.retries
    finally:
        arm.close()
        fw.close()
    wire_ms = KATANA_READ_BYTES * 10 / KATANA_BAUD * 1e3
    median_ms, p90_ms = _stats_ms(samples)
    return {
        "katana_read_rtt_ratio": median_ms / wire_ms,
        "katana_read_rtt_ms": median_ms,
        "katana_read_rtt_p90_ms": p90_ms,
        "katana_read_wire_ms": wire_ms,
        "katana_reads": n,
        "katana_retries": retries,
    }


KATANA_SEGMENT_BYTES = (14 + 5) + (2 + 2)  # 'G' request + reply
KATANA_START_BYTES = (3 + 5) + (2 + 2)  # 0xC7 request + reply


def bench_katana_spline(quick: bool = False) -> dict:
    """Spline upload + start of a five-motor move through the driver, over its wire time."""
    from drivers.katana.units import KATANA_450_MOTORS

    moves = 3 if quick else 10
    clock = ManualClock()
    fw = KatanaFirmware(katana_servo_bank(), clock, config=KatanaFirmwareConfig(calibrated=True, pace=True),
                        step_plant=True)
    fw.start()
    arm = KatanaArm(KatanaConfig(port=fw.port, assume_calibrated=True), clock)
    park = {m.name: m.enc_to_deg(m.enc_after_calibration) for m in KATANA_450_MOTORS[:5]}
    offsets = {"katana_m1": 30.0, "katana_m2": -20.0, "katana_m3": 20.0, "katana_m4": 25.0, "katana_m5": 40.0}
    ratios, elapsed, segments = [], [], 0
    try:
        arm.connect()
        arm.activate()
        for k in range(moves):
            sign = 1.0 if k % 2 == 0 else 0.0
            targets = {n: park[n] + sign * offsets[n] for n in park}
            before = fw.counters["requests"]
            t0 = time.perf_counter()
            duration = arm.move_spline(targets)
            dt = time.perf_counter() - t0
            sent = fw.counters["requests"] - before
            n_seg = sent - 2  # every request but the position read and the start is a segment
            wire_s = (KATANA_READ_BYTES + n_seg * KATANA_SEGMENT_BYTES + KATANA_START_BYTES) * 10 / KATANA_BAUD
            ratios.append(dt / wire_s)
            elapsed.append(dt)
            segments += n_seg
            for _ in range(round((duration + 0.5) / 0.01)):
                clock.advance(0.01)
            arm.wait_arrived(timeout_s=5.0)
        retries = arm.stats.retries
    finally:
        arm.close()
        fw.close()
    return {
        "katana_spline_start_ratio": statistics.median(ratios),
        "katana_spline_start_ms": statistics.median(elapsed) * 1e3,
        "katana_spline_segments_per_move": segments / moves,
        "katana_spline_moves": moves,
        "katana_spline_retries": retries,
    }


def _dxl_chain(clock: ManualClock) -> tuple[DxlServoChain, DynamixelConfig]:
    """Six emulated servos on a paced pty at 1 Mbaud, and the driver configuration for them."""
    bank = ServoBank()
    for name in HEAD:
        bank.add_joint(name, 0.0, 276.0, 3000.0, -180.0, 180.0)
    cfg = DynamixelConfig(
        port="-", baudrate=DXL_BAUD,
        joints={name: DxlJointSpec(i + 1, -40.0, 40.0, 150.0) for i, name in enumerate(HEAD)},
    )
    chain = DxlServoChain(bank, clock, servo_specs_from_config(cfg), baudrate=DXL_BAUD, pace=True).start()
    return chain, dataclasses.replace(cfg, port=chain.port)


def _dxl_poll_ms(clock: ManualClock, cfg: DynamixelConfig, n: int) -> tuple[float, float, int]:
    """Median and p90 of ``DynamixelJoints.poll`` (one sync read of 6 servos), and readings lost."""
    bus = DynamixelJoints(cfg, clock)
    try:
        bus.connect()  # writes the configured Return Delay Time to every servo
        for _ in range(20):
            bus.poll()
        samples = []
        for _ in range(n):
            t0 = time.perf_counter()
            bus.poll()
            samples.append(time.perf_counter() - t0)
        return (*_stats_ms(samples), int(bus.stats["lost_readings"]))
    finally:
        bus.close()


def bench_dxl_return_delay(quick: bool = False) -> dict:
    """The 6-servo sync read with Return Delay Time 500 us (the servos' default) and 0."""
    n = 200 if quick else 1000
    clock = ManualClock()
    chain, cfg = _dxl_chain(clock)
    out: dict = {}
    try:
        for label, delay_us in (("delay_500us", 500), ("delay_0", 0)):
            median_ms, _, lost = _dxl_poll_ms(clock, dataclasses.replace(cfg, return_delay_time_us=delay_us), n)
            wire_ms = DXL_SYNC_READ_WIRE_MS + 6 * delay_us / 1000.0
            out[f"dxl_sync_read_6_ms_{label}"] = median_ms
            out[f"dxl_sync_read_6_wire_ms_{label}"] = wire_ms
            out[f"dxl_sync_read_6_ratio_{label}"] = median_ms / wire_ms
            out[f"dxl_lost_readings_{label}"] = lost
    finally:
        chain.close()
    return out


def bench_dxl(quick: bool = False) -> dict:
    """Median sync read of 6 emulated servos at 1 Mbaud through the driver, and through the bare SDK."""
    from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler

    n = 300 if quick else 2000
    clock = ManualClock()
    chain, cfg = _dxl_chain(clock)
    out: dict = {}
    try:
        median_ms, p90_ms, lost = _dxl_poll_ms(clock, cfg, n)  # Return Delay Time 0 (the config's default)
        out.update(dxl_sync_read_6_ms=median_ms, dxl_sync_read_6_p90_ms=p90_ms, dxl_sync_reads=n,
                   dxl_lost_readings=lost)
        # baseline: the SDK's own GroupSyncRead on its stock (spinning) PortHandler
        port = PortHandler(chain.port)
        port.openPort()
        group = GroupSyncRead(port, PacketHandler(2.0), 132, 4)
        for i in range(1, 7):
            group.addParam(i)
        samples = []
        failures = 0
        for _ in range(n):
            t0 = time.perf_counter()
            if group.txRxPacket() != COMM_SUCCESS:
                failures += 1
            samples.append(time.perf_counter() - t0)
        port.closePort()
        out.update(dxl_sdk_group_sync_read_6_ms=_stats_ms(samples)[0], dxl_sdk_group_failures=failures)
    finally:
        chain.close()
    out["dxl_sync_read_6_wire_ms"] = DXL_SYNC_READ_WIRE_MS
    return out


if __name__ == "__main__":
    import sys

    quick = "--quick" in sys.argv
    res = {**bench_katana(quick), **bench_dxl(quick), **bench_katana_spline(quick), **bench_dxl_return_delay(quick)}
    for key, value in res.items():
        print(f"{key:36s} {value:10.3f}" if isinstance(value, float) else f"{key:36s} {value:10d}")
