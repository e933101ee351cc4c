"""A separate process driving the simulated boards through a serial CAN adapter (SLCAN on a pty).

Usage: ``python slcan_hil_client.py PORT JOB_JSON``. The job names the joint map, the targets and
the speed; the production ``JointBus`` opens python-can's ``slcan`` interface on ``PORT`` exactly as
it would a USB adapter, connects, moves, and prints one JSON line with what it measured.
"""

from __future__ import annotations

import json
import sys

from drivers.base import MonotonicClock
from drivers.can_joints import CanJointsConfig, ControlMode, JointBus, JointSpec


def positions_after_now(bus: JointBus, clock: MonotonicClock, timeout_s: float = 5.0) -> dict[str, float]:
    """The positions from the next broadcast of every joint: a board's done reply goes out after its
    move ended, so a broadcast received later carries the final position; the one already cached may
    have left the board just before the end."""
    seen = {n: bus.latest(n) for n in bus.joint_names}
    deadline = clock.now() + timeout_s
    while True:
        latest = {n: bus.latest(n) for n in bus.joint_names}
        newer = all(r is not None and (s is None or r.sequence > s.sequence) for s, r in
                    zip(seen.values(), latest.values(), strict=True))
        if newer:
            return {n: r.value for n, r in latest.items()}  # type: ignore[union-attr]
        if clock.now() >= deadline:  # no broadcast since: the cached positions, checked for age
            return {n: r.value for n, r in bus.positions().items()}
        clock.sleep(0.005)


def main(port: str, job_json: str) -> int:
    job = json.loads(job_json)
    joints = {name: JointSpec(**spec) for name, spec in job["joints"].items()}
    cfg = CanJointsConfig(
        joints=joints,
        interface="slcan",
        channel=port,
        bitrate=1_000_000,
        bus_kwargs={"sleep_after_open": 0},
        stale_after_s=0.1,
        # on a loaded machine this process is off the CPU for up to a few hundred ms at a time while
        # the boards keep broadcasting; a reply then waits behind that queue. Each attempt's window
        # covers such a stall, else the driver resends requests whose replies are on their way (more
        # traffic for a host already behind) and gives up after 6 attempts.
        reply_timeout_s=0.25,
    )
    clock = MonotonicClock()
    bus = JointBus(cfg, clock)
    with bus:
        before = {n: r.value for n, r in bus.positions().items()}
        bus.activate()
        modes = {n: bus.control_mode(n).name for n in bus.joint_names}
        bus.move_to(job["targets"], job["speed_deg_s"])
        done = bus.wait_until_done(timeout_s=10.0)
        after = positions_after_now(bus, clock)
        encoders = {n: bus.read_encoder(n).value for n in bus.joint_names}
        bus.set_control_mode(ControlMode.IDLE)
        stats = dict(bus.stats)
    print(json.dumps({"before": before, "after": after, "encoders": encoders, "done": done, "modes": modes,
                      "stats": stats, "receive_mode": bus.receive_mode}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
