"""Fuzz targets on Dynamixel Protocol 2.0: status and instruction codecs, the stream scanner, the driver.

More in ``docs/modules.md`` (section ``tools.fuzzing.wire_dynamixel``).
"""

from __future__ import annotations

import random
import struct
from dataclasses import dataclass

from drivers.base import DeviceError, DeviceTimeout, ManualClock, ProtocolError
from drivers.dynamixel import control_table as ct
from drivers.dynamixel import protocol as p2
from tools.fuzzing import mutate
from tools.fuzzing.engine import Inherent, Target, Violation
from tools.fuzzing.protocol_fuzz import ReplyPlan, Wire


def random_status(rng: random.Random) -> p2.StatusPacket:
    params = bytearray(rng.randbytes(rng.choice((0, 1, 2, 3, 4, 8, 24, 60))))
    if params and rng.random() < 0.3:  # the header pattern inside the data: byte stuffing
        i = rng.randrange(len(params))
        params[i:i] = b"\xff\xff\xfd"
    return p2.StatusPacket(rng.randrange(p2.MAX_ID + 1), rng.randrange(256), bytes(params))


def _recrc(frame: bytes) -> bytes:
    body = frame[:-2]
    crc = p2.crc16_buypass(body)
    return body + bytes((crc & 0xFF, crc >> 8))


@dataclass
class DxlStatusCase:
    clean: bytes
    frame: bytes
    kind: str
    note: str


class DxlStatus(Target):
    name = "dxl.status"
    description = "drivers.dynamixel.protocol.decode_status on valid and corrupted status packets"
    allowed = (ProtocolError,)

    def generate(self, rng: random.Random) -> DxlStatusCase:
        clean = p2.encode_status(random_status(rng))
        r = rng.random()
        if r < 0.15:
            return DxlStatusCase(clean, clean, "valid", "")
        if r < 0.35:
            # within header and data: CRC-16/BUYPASS (bits most significant first) catches every burst of up to
            # 16 bits. Not across the data/CRC boundary: the CRC goes low byte first (the "straddle" kind).
            body, note = mutate.burst16(clean[:-2], rng)
            return DxlStatusCase(clean, body + clean[-2:], "burst16", note)
        if r < 0.4:
            tail, note = mutate.burst16(clean[-4:], rng)
            return DxlStatusCase(clean, clean[:-4] + tail, "straddle", note + " (last 4 bytes)")
        if r < 0.55:
            frame, note = mutate.replace_bytes(clean, rng)
            return DxlStatusCase(clean, frame, "wide", note)
        if r < 0.8:
            frame, note = mutate.mutate_bytes(clean, rng)
            return DxlStatusCase(clean, _recrc(frame) if len(frame) >= 2 else frame, "recrc", note + "; CRC fixed")
        frame = rng.randbytes(rng.randrange(64))
        return DxlStatusCase(clean, frame, "random", "random bytes")

    def run(self, case: DxlStatusCase) -> str:
        pkt = p2.decode_status(case.frame)
        if case.frame != case.clean and case.kind != "recrc":
            if case.kind == "burst16":
                raise Violation(f"a corruption within 16 bits passed the CRC: {case.frame.hex()} ({case.note})")
            if case.kind == "straddle":
                raise Inherent("a burst across the data/CRC boundary kept the CRC valid (the CRC's low byte goes "
                               "first, so CRC-16/BUYPASS's burst guarantee does not cover it)")
            raise Inherent("a corruption kept the CRC-16 valid (CRC collision, 1 in 65,536)")
        back = p2.encode_status(pkt)
        if back != case.frame:
            raise Violation(f"{case.frame.hex()} decoded to {pkt}, which encodes as {back.hex()}")
        return "valid packet" if case.kind == "valid" else "re-checksummed packet, read as written"


_INSTRUCTIONS = (p2.INST_PING, p2.INST_READ, p2.INST_WRITE, p2.INST_REG_WRITE, p2.INST_ACTION, p2.INST_FACTORY_RESET,
                 p2.INST_REBOOT, p2.INST_CLEAR, p2.INST_SYNC_READ, p2.INST_SYNC_WRITE, p2.INST_BULK_READ,
                 p2.INST_BULK_WRITE, p2.INST_FAST_SYNC_READ, 0x00, 0x77)


def random_instruction(rng: random.Random, ids: tuple[int, ...]) -> p2.InstructionPacket:
    inst = rng.choice(_INSTRUCTIONS)
    target = rng.choice(ids + (p2.BROADCAST_ID, 0, 200))
    addr = rng.choice((0, 7, 9, 11, 48, 52, 64, 65, 68, 70, 112, 116, 132, 146, 200, 255, 256, 1000))
    size = rng.choice((0, 1, 2, 4, 10, 200, 300))
    if inst == p2.INST_READ:
        prm = struct.pack("<HH", addr, size)
    elif inst in (p2.INST_WRITE, p2.INST_REG_WRITE):
        prm = struct.pack("<H", addr) + rng.randbytes(rng.choice((0, 1, 2, 4, 8)))
    elif inst in (p2.INST_SYNC_READ, p2.INST_FAST_SYNC_READ):
        target = p2.BROADCAST_ID if rng.random() < 0.9 else target
        prm = struct.pack("<HH", addr, size) + bytes(rng.choices(ids + (0, 99), k=rng.randrange(8)))
    elif inst == p2.INST_SYNC_WRITE:
        target = p2.BROADCAST_ID if rng.random() < 0.9 else target
        k = rng.choice((1, 2, 4))
        prm = struct.pack("<HH", addr, k)
        for _ in range(rng.randrange(5)):
            prm += bytes((rng.choice(ids),)) + rng.randbytes(k)
    elif inst == p2.INST_BULK_READ:
        target = p2.BROADCAST_ID
        prm = b"".join(struct.pack("<BHH", rng.choice(ids), addr, size) for _ in range(rng.randrange(5)))
    elif inst == p2.INST_BULK_WRITE:
        target = p2.BROADCAST_ID
        prm = b""
        for _ in range(rng.randrange(4)):
            data = rng.randbytes(rng.choice((1, 2, 4)))
            prm += struct.pack("<BHH", rng.choice(ids), addr, len(data)) + data
    elif inst == p2.INST_FACTORY_RESET:
        prm = bytes((rng.choice((0x01, 0x02, 0xFF, 0x00, 0x10)),))
    elif inst == p2.INST_CLEAR:
        prm = rng.choice((bytes((0x01, 0x44, 0x58, 0x4C, 0x22)), rng.randbytes(5), b""))
    else:
        prm = rng.randbytes(rng.choice((0, 0, 1, 3)))
    if rng.random() < 0.15:
        prm, _ = mutate.mutate_bytes(prm, rng)
    return p2.InstructionPacket(target, inst, prm)


def _dxl_chain(ids: tuple[int, ...]):
    """A chain of emulated servos (not on a pty: ``process`` is called directly), one flipped, one offset."""
    from sim_devices.dxl_servo import DxlServoSpec
    from sim_devices.dxl_servos import DxlServoChain
    from sim_devices.plant import ServoBank

    clock = ManualClock()
    bank = ServoBank()
    specs = []
    for k, i in enumerate(ids):
        name = f"j{i}"
        bank.add_joint(name, 3.0 * k, 276.0, 3000.0, -180.0, 180.0)
        specs.append(DxlServoSpec(i, name, zero_pulse=1024 if k == 2 else 2048, direction=-1 if k == 1 else 1))
    chain = DxlServoChain(bank, clock, specs, pace=False)
    return clock, bank, chain, specs


class DxlInstruction(Target):
    name = "dxl.instruction"
    description = "decode_instruction + the emulated servo chain's process() on mutated instructions"
    allowed = (ProtocolError,)

    IDS = (1, 2, 3, 7)

    def __init__(self) -> None:
        self.clock, self.bank, self.chain, _ = _dxl_chain(self.IDS)
        self._n = 0

    def generate(self, rng: random.Random) -> tuple[bytes, str]:
        pkt = random_instruction(rng, self.IDS)
        try:
            frame = p2.encode_instruction(pkt)
        except ProtocolError:
            return bytes(pkt.params), "unencodable instruction"
        if rng.random() < 0.7:
            return frame, "valid"
        frame, note = mutate.mutate_bytes(frame, rng)
        return (_recrc(frame) if rng.random() < 0.5 and len(frame) > 2 else frame), note

    def run(self, case: tuple[bytes, str]) -> str:
        frame, _ = case
        self._n += 1
        if self._n % 100 == 0:
            self.clock.advance(0.05)
            self.bank.step(0.05)
        if self._n % 300 == 0:  # factory resets and id writes wear the chain down: a fresh one now and then
            self.clock, self.bank, self.chain, _ = _dxl_chain(self.IDS)
        from sim_devices import dxl_wire

        pkt = p2.decode_instruction(frame)
        ids = set(self.chain.servo_ids())
        replies = self.chain.process(dxl_wire.parse_instruction(frame))
        ids |= set(self.chain.servo_ids())  # a write of the ID register answers from the old or the new id
        for servo, status in replies:
            del servo
            wire = status.wire()
            if status.dxl_id == p2.BROADCAST_ID and pkt.instruction == p2.INST_FAST_SYNC_READ:
                # one packet for all servos; the driver's codec does not read it, its CRC must hold
                if p2.crc16_buypass(wire[:-2]) != wire[-2] | wire[-1] << 8:
                    raise Violation(f"the chain's FAST_SYNC_READ answer to {pkt} has a bad CRC")
                continue
            if status.dxl_id not in ids:
                raise Violation(f"the chain answered {pkt} with a status from id {status.dxl_id}")
            try:
                decoded = p2.decode_status(wire)
            except ProtocolError as exc:
                raise Violation(f"the chain's status to {pkt} is not a valid packet: {exc}") from None
            if (decoded.id, decoded.error, decoded.params) != (status.dxl_id, status.error, status.params):
                raise Violation(f"the chain's status {status} does not survive the wire")
        return f"inst 0x{pkt.instruction:02X}: {len(replies)} status"


class DxlStream(Target):
    name = "dxl.stream"
    description = "drivers.dynamixel.protocol.find_packet over streams of packets and garbage"
    allowed = ()

    def generate(self, rng: random.Random) -> tuple[list[bytes], bytes, bool]:
        packets = [p2.encode_status(random_status(rng)) for _ in range(rng.randrange(1, 5))]
        clean = rng.random() < 0.4
        if clean:
            return packets, b"".join(packets), True
        stream = b""
        for p in packets:
            if rng.random() < 0.5:
                stream += rng.randbytes(rng.randrange(12))
            stream += p if rng.random() < 0.7 else mutate.mutate_bytes(p, rng)[0]
        return packets, stream, False

    def run(self, case) -> str:
        packets, stream, clean = case
        buf = bytearray(stream)
        found = []
        steps = 0
        while buf:
            steps += 1
            if steps > 4 * len(stream) + 10:
                raise Violation(f"find_packet made no progress on {bytes(buf[:40]).hex()}...")
            frame, drop = p2.find_packet(buf)
            if not 0 <= drop <= len(buf):
                raise Violation(f"find_packet asked to drop {drop} of {len(buf)} bytes")
            if frame is None:
                if drop == 0:
                    break  # waits for more bytes: the end of this stream
                del buf[:drop]
                continue
            if drop < len(frame) or bytes(buf[drop - len(frame) : drop]) != frame:
                raise Violation(f"find_packet returned a packet that is not the bytes it dropped: {frame.hex()}")
            del buf[:drop]
            found.append(frame)
        if clean and found != packets:
            raise Violation(f"a stream of {len(packets)} valid packets gave {len(found)} packets")
        return "clean stream split exactly" if clean else f"{len(found)} packet(s) found"


# ---------------------------------------------------------------------------------------------
# the Dynamixel driver over an in-memory port


class DxlWire(Wire):
    """The emulated chain behind an in-memory port, with per-status-packet faults."""

    def __init__(self, chain, rng: random.Random) -> None:
        super().__init__()
        self.chain = chain
        self.rng = rng
        self.plan = ReplyPlan()
        self.held = bytearray()
        self.steps_done: list[str] = []

    def on_write(self, data: bytes) -> None:
        from sim_devices import dxl_wire

        try:
            pkt = dxl_wire.parse_instruction(data)  # the servos' own decoder, as on the pty
        except ProtocolError:
            return
        out = []
        swap = False
        for _, status in self.chain.process(pkt):
            clean = status.wire()
            step = self.plan.next()
            self.steps_done.append(step)
            if step == "drop":
                continue
            if step == "cut":
                clean = clean[: self.rng.randrange(len(clean))]
            elif step == "corrupt":  # a burst of up to 16 bits before the CRC: always detectable
                body, _ = mutate.burst16(clean[:-2], self.rng)
                clean = body + clean[-2:]
            elif step == "wide":
                clean, _ = mutate.replace_bytes(clean, self.rng)
            elif step == "pad":
                clean = clean + self.rng.randbytes(self.rng.choice((1, 4)))
            elif step == "duplicate":
                out.append(clean)
            elif step == "split":  # the tail arrives late, within the driver's drain window
                k = self.rng.randrange(len(clean))
                self.held += clean[k:]
                clean = clean[:k]
            elif step == "swap":  # this packet and the next one arrive in the other order
                swap = True
            out.append(clean)
        if swap and len(out) > 1:
            i = self.rng.randrange(len(out) - 1)
            out[i], out[i + 1] = out[i + 1], out[i]
        self.rx += b"".join(out)

    def before_read(self) -> None:
        if self.held and not self.rx:
            self.rx += self.held
            self.held.clear()


def _port_factory(wire: DxlWire):
    from dynamixel_sdk import PortHandler

    from tools.fuzzing import protocol_fuzz

    class InMemoryPort(PortHandler):
        """dynamixel-sdk's PortHandler on a ``fuzz://`` line; a packet times out when nothing is left to read."""

        def setupPort(self, cflag_baud):  # noqa: N802 (the SDK's name)
            import serial

            if self.is_open:
                self.closePort()
            self.ser = serial.serial_for_url(protocol_fuzz.register(wire), baudrate=self.baudrate, timeout=0)
            self.is_open = True
            self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
            return True

        def isPacketTimeout(self):  # noqa: N802
            return self.ser.in_waiting == 0

    return lambda port_name: InMemoryPort(port_name)


@dataclass
class DxlDriverCase:
    op: str  # "poll" (one sync read of every servo) or "read <joint>" (one READ of Present Position)
    joint_deg: dict[str, float]
    plan: list[str]


class DxlDriver(Target):
    name = "dxl.driver"
    description = "DynamixelJoints (dynamixel-sdk) over an in-memory port to the emulated chain, statuses faulted"
    allowed = (DeviceTimeout, ProtocolError, DeviceError)

    IDS = (1, 2, 3, 4)

    def __init__(self) -> None:
        from drivers.dynamixel import DxlJointSpec, DynamixelConfig, DynamixelJoints

        self.clock, self.bank, self.chain, servos = _dxl_chain(self.IDS)
        self.wire = DxlWire(self.chain, random.Random(0))
        joints = {s.joint: DxlJointSpec(s.id, -80.0, 80.0, 200.0, zero_pulse=s.zero_pulse, direction=s.direction)
                  for s in servos}
        self.cfg = DynamixelConfig(port="fuzz", joints=joints, stale_after_s=1.0, poll_period_s=0.0, retries=2,
                                   drain_quiet_s=0.0)
        self.bus = DynamixelJoints(self.cfg, self.clock, port_handler_factory=_port_factory(self.wire))
        self.fresh: dict[str, float] = {}
        self.bus.add_listener(lambda name, r: self.fresh.__setitem__(name, r.value))
        self.bus.connect()
        self.specs = joints

    def generate(self, rng: random.Random) -> DxlDriverCase:
        joint_deg = {n: rng.uniform(-80.0, 80.0) for n in self.specs}
        steps = ("ok", "drop", "cut", "corrupt", "wide", "pad", "duplicate", "split", "swap")
        weights = (40, 12, 10, 12, 6, 5, 5, 5, 5)
        plan = rng.choices(steps, weights, k=rng.choice((1, 3, 6, 10)))
        self.wire.rng.seed(rng.random())
        op = "poll" if rng.random() < 0.7 else f"read {rng.choice(sorted(self.specs))}"
        return DxlDriverCase(op, joint_deg, plan)

    def run(self, case: DxlDriverCase) -> str:
        for n, d in case.joint_deg.items():
            self.bank.set_joint_position_deg(n, d)
        self.wire.plan = ReplyPlan(list(case.plan))
        self.wire.held.clear()
        self.wire.steps_done.clear()
        self.fresh.clear()
        self.clock.advance(0.01)
        if case.op == "poll":
            n_fresh = self.bus.poll()
        else:
            name = case.op.split()[1]
            self.fresh = {name: self.bus.read_encoder(name).value}
            n_fresh = 1
        for name, value in self.fresh.items():
            s = self.specs[name]
            truth = s.pulse_to_deg(round(s.zero_pulse + s.direction * case.joint_deg[name] / ct.DEG_PER_PULSE))
            if abs(value - truth) > 1e-9:
                if "wide" in self.wire.steps_done:
                    raise Inherent("a multi-byte corruption kept the CRC-16 valid (1 in 65,536)")
                raise Violation(f"{name}: fresh reading {value:.4f} deg, the servo is at {truth:.4f} deg "
                                f"(plan {case.plan})")
        if case.op != "poll":
            return "read: true value"
        return f"sync read: {n_fresh}/{len(self.specs)} fresh, all true"

    def close(self) -> None:
        from tools.fuzzing import protocol_fuzz

        self.bus.close()
        protocol_fuzz.unregister(self.wire)


TARGETS = (DxlStatus, DxlInstruction, DxlStream, DxlDriver)
