"""Fuzz targets on the serial side: the Katana protocol and Dynamixel Protocol 2.0, codecs and drivers.

More in ``docs/modules.md`` (section ``tools.fuzzing.wire_serial``).
"""

from __future__ import annotations

import random
import struct
from dataclasses import dataclass, field

from drivers.base import DeviceError, DeviceTimeout, ManualClock, ProtocolError
from drivers.dynamixel import control_table as ct
from drivers.dynamixel import protocol as p2
from drivers.katana import codec as kc
from tools.fuzzing import mutate
from tools.fuzzing.engine import Inherent, Target, Violation
from tools.fuzzing.protocol_fuzz import Wire

# ---------------------------------------------------------------------------------------------
# Katana replies


def random_katana_reply(code: int, rng: random.Random) -> tuple[bytes, str]:
    """A valid reply payload for ``code`` (and which typed decoder reads it)."""
    u8 = lambda: rng.randrange(256)  # noqa: E731
    i16 = lambda: rng.randint(-32768, 32767)  # noqa: E731
    ok = rng.random() < 0.8
    c = chr(code) if code < 128 else ""
    if c == "B":
        return kc.FirmwareVersion(u8(), u8()).encode(), "B"
    if c == "Y":
        text = "".join(chr(rng.randint(0x20, 0x7E)) for _ in range(rng.randrange(84)))
        return kc.Identification(text).encode(), "Y"
    if c == "C":
        return kc.CommandAck(ok, u8()).encode(), "C"
    if c == "D":
        return kc.MotorState(ok, u8(), i16(), i16(), rng.randint(-128, 127)).encode(), "D"
    if c == "V":
        return kc.MotorVersion(ok, u8(), u8(), u8(), u8(), u8()).encode(), "V"
    if c == "N":
        if rng.random() < 0.5:
            return kc.AllStatus(tuple(u8() for _ in range(6))).encode(), "N1"
        return kc.AllPositions(tuple(i16() for _ in range(6))).encode(), "N3"
    if c == "S":
        return kc.ParamReply(ok, u8(), u8(), u8(), u8()).encode(), "S"
    return kc.SimpleAck(code, ok).encode(), "ack"


def _typed_decode(code: int, variant: str, payload: bytes):
    c = chr(code) if code < 128 else ""
    if variant == "N1":
        return kc.AllStatus.decode(payload)
    if variant == "N3":
        return kc.AllPositions.decode(payload)
    decoders = {"B": kc.FirmwareVersion, "Y": kc.Identification, "C": kc.CommandAck, "D": kc.MotorState,
                "V": kc.MotorVersion, "S": kc.ParamReply}
    if c in decoders:
        return decoders[c].decode(payload)
    return kc.SimpleAck.decode(code, payload)


def _katana_mask(code: int, variant: str, payload: bytes) -> tuple[set[int], set[int]]:
    """(don't-care byte positions, OK-byte positions compared as booleans) of a reply payload."""
    size = len(payload)
    c = chr(code) if code < 128 else ""
    if c == "Y":
        nul = payload.find(b"\x00", 1)
        return (set(range(nul + 1, size)) if nul >= 0 else set()), set()
    if c == "B" or variant == "N3":
        return set(), set()
    if variant == "N1":
        return set(range(7, size)), set()
    if c == "V":
        return {2} | set(range(8, size)), {1}
    if c in "CDS":
        return set(), {1}
    return set(range(2, size)), ({1} if size > 1 else set())


def check_katana_canonical(code: int, variant: str, payload: bytes) -> object:
    """Decode ``payload`` with its typed decoder and check it re-encodes to the same significant bytes."""
    value = _typed_decode(code, variant, payload)
    back = value.encode()
    if len(back) != len(payload):
        raise Violation(f"'{chr(code)}' reply {payload.hex()} decoded to {value}, re-encoded to {len(back)} bytes")
    dont_care, bools = _katana_mask(code, variant, payload)
    for i, (a, b) in enumerate(zip(payload, back, strict=True)):
        if i in dont_care:
            continue
        if i in bools:
            if (a != 0) != (b != 0):
                raise Violation(f"'{chr(code)}' reply {payload.hex()}: OK byte {a} read as {value}")
        elif a != b:
            raise Violation(f"'{chr(code)}' reply {payload.hex()} decoded to {value}, which encodes as {back.hex()}")
    return value


@dataclass
class KatanaReplyCase:
    code: int
    variant: str
    clean: bytes  # the valid frame
    frame: bytes  # what the host reads
    kind: str  # "valid", "burst16", "wide", "recrc", "length", "random"
    note: str


class KatanaReply(Target):
    name = "katana.reply"
    description = "drivers.katana.codec.decode_reply + typed reply decoders on valid and corrupted replies"
    allowed = (ProtocolError,)

    def generate(self, rng: random.Random) -> KatanaReplyCase:
        code = rng.choice(list(kc.COMMANDS))
        payload, variant = random_katana_reply(code, rng)
        clean = kc.encode_reply(payload)
        r = rng.random()
        if r < 0.15:
            return KatanaReplyCase(code, variant, clean, clean, "valid", "")
        if r < 0.35:
            # within the payload: CRC-16/ARC (reflected, bits least significant first) detects every burst of
            # up to 16 bits there. Not across the payload/CRC boundary: the Katana sends the CRC high byte first,
            # which breaks the bit order the guarantee needs (such a burst is the "straddle" kind below).
            body, note = mutate.burst16(payload, rng, lsb_first=True)
            return KatanaReplyCase(code, variant, clean, body + clean[-2:], "burst16", note)
        if r < 0.4:
            frame, note = mutate.burst16(clean[-4:], rng, lsb_first=True)
            return KatanaReplyCase(code, variant, clean, clean[:-4] + frame, "straddle", note + " (last 4 bytes)")
        if r < 0.6:
            frame, note = mutate.replace_bytes(clean, rng)
            return KatanaReplyCase(code, variant, clean, frame, "wide", note)
        if r < 0.8:
            body, note = mutate.replace_bytes(payload, rng)
            return KatanaReplyCase(code, variant, clean, kc.encode_reply(body), "recrc", note + "; CRC recomputed")
        if r < 0.95:
            frame, note = rng.choice((mutate.truncate, mutate.extend, mutate.insert_bytes, mutate.delete_bytes))(
                clean, rng)
            return KatanaReplyCase(code, variant, clean, frame, "length", note)
        frame = rng.randbytes(len(clean))
        return KatanaReplyCase(code, variant, clean, frame, "random", "random bytes of the reply size")

    def run(self, case: KatanaReplyCase) -> str:
        payload = kc.decode_reply(case.code, case.frame)
        corrupted = case.frame != case.clean and case.kind != "recrc"
        if corrupted:
            if case.kind == "burst16":
                raise Violation(f"a corruption within 16 bits passed the CRC: {case.frame.hex()} ({case.note})")
            if case.kind == "straddle":
                raise Inherent("a burst across the payload/CRC boundary kept the CRC valid (the CRC's high byte "
                               "goes first, so CRC-16/ARC's burst guarantee does not cover it)")
            raise Inherent("a corruption kept the CRC-16 valid (CRC collision, 1 in 65,536)")
        check_katana_canonical(case.code, case.variant, payload)
        return "valid reply" if case.kind == "valid" else "re-checksummed reply, read as written"


# ---------------------------------------------------------------------------------------------
# Katana requests and the emulated controller


def random_katana_request(rng: random.Random) -> bytes:
    """A request payload: one of the driver's, or any payload of a command's send size."""
    r = rng.random()
    if r < 0.6:
        sid = rng.choice((0, 1, 2, 3, 4, 5, 6, 7, 129, 255))
        makers = (
            kc.req_version, kc.req_identification, kc.req_echo,
            lambda: kc.req_set_motor(sid, rng.choice((0, 4, 8, 24, 32, 99)), rng.randint(-32768, 32767)),
            lambda: kc.req_set_motor(0, kc.FLAG_CALIBRATE, kc.CALIBRATION_TARGET),
            lambda: kc.req_read_motor(sid), lambda: kc.req_motor_version(sid),
            lambda: kc.req_all(rng.choice((1, 3, 0, 2, 255))),
            lambda: kc.req_set_param(sid, rng.choice((3, 4, 0, 239, 240, 255)), rng.randrange(256),
                                     rng.randrange(256), rng.randrange(256)),
            lambda: kc.req_crash_limits(rng.randrange(256), rng.random() < 0.5),
        )
        return rng.choice(makers)()
    spec = rng.choice(list(kc.COMMANDS.values()))
    return bytes((spec.code,)) + rng.randbytes(spec.send_size - 1)


class KatanaRequest(Target):
    name = "katana.request"
    description = "decode_request on mutated requests + the emulated firmware's handle() on valid ones"
    allowed = (ProtocolError,)

    def __init__(self) -> None:
        from sim_devices.katana_fw import KatanaFirmware, KatanaFirmwareConfig, katana_servo_bank

        self.clock = ManualClock()
        self.fw = KatanaFirmware(katana_servo_bank(), self.clock, config=KatanaFirmwareConfig(pace=False),
                                 step_plant=True)
        self._n = 0

    def generate(self, rng: random.Random) -> tuple[bytes, str]:
        frame = kc.encode_request(random_katana_request(rng), rng.choice((24, 24, 24, 0, 255)))
        if rng.random() < 0.4:
            return frame, "valid"
        return mutate.mutate_bytes(frame, rng)

    def run(self, case: tuple[bytes, str]) -> str:
        frame, _ = case
        self._n += 1
        if self._n % 50 == 0:
            self.clock.advance(0.5)  # let calibrations and moves progress between requests
        address, payload = kc.decode_request(frame)
        if kc.encode_request(payload, address) != bytes(frame):
            raise Violation(f"request {bytes(frame).hex()} decoded to ({address}, {payload.hex()}), which "
                            f"frames differently")
        reply = self.fw.handle(payload)
        code = payload[0]
        if reply is None:
            if not (code == ord("N") and payload[1] not in (kc.N_STATUS, kc.N_POSITIONS)):
                raise Violation(f"the firmware gave no reply to {payload.hex()}")
            return "no reply (unknown N subcommand)"
        wire = kc.encode_reply(reply)
        try:
            kc.decode_reply(code, wire)
        except ProtocolError as exc:
            raise Violation(f"the firmware's reply {reply.hex()} to {payload.hex()} is refused by the driver: {exc}"
                            ) from None
        return f"answered '{kc._show(code)}'"


# ---------------------------------------------------------------------------------------------
# the Katana driver over an in-memory serial line


@dataclass
class ReplyPlan:
    """What happens to each of the next replies: 'ok', 'drop', 'cut', 'corrupt', 'wide', 'split', 'pad'."""

    steps: list[str] = field(default_factory=list)

    def next(self) -> str:
        return self.steps.pop(0) if self.steps else "ok"


class KatanaWire(Wire):
    """The emulated controller on the far side of a ``fuzz://`` line, with per-reply faults."""

    def __init__(self, fw, rng: random.Random) -> None:
        super().__init__()
        self.fw = fw
        self.rng = rng
        self.plan = ReplyPlan()
        self.held = bytearray()  # bytes of a late reply, released at the next read
        self.very_late = bytearray()  # a whole reply that arrives only after the next request went out
        self.stale_delivered = False
        # the last request got a late reply to an earlier one and none of its own bytes at once
        self.stale_alone = False
        self.log: list[tuple[bytes, bytes, str]] = []  # (request payload, clean reply frame, what was done)

    def on_write(self, data: bytes) -> None:
        stale = bool(self.very_late)
        if self.very_late:
            self.rx += self.very_late
            self.very_late.clear()
            self.stale_delivered = True
        self.stale_alone = stale
        try:
            _, payload = kc.decode_request(data)
        except ProtocolError:
            return
        reply = self.fw.handle(payload)
        if reply is None:
            return
        clean = kc.encode_reply(reply)
        step = self.plan.next()
        out = clean
        if step == "drop":
            out = b""
        elif step == "cut":
            out = clean[: self.rng.randrange(len(clean))]
        elif step == "corrupt":  # a burst of up to 16 bits inside the payload: always detectable
            body, _ = mutate.burst16(clean[:-2], self.rng, lsb_first=True)
            out = body + clean[-2:]
        elif step == "wide":
            out, _ = mutate.replace_bytes(clean, self.rng)
        elif step == "split":  # the tail arrives late, within the driver's drain window
            k = self.rng.randrange(len(clean))
            out, self.held = clean[:k], bytearray(clean[k:])
        elif step == "pad":  # garbage after the reply (line noise)
            out = clean + self.rng.randbytes(self.rng.choice((1, 3, 8)))
        elif step == "late":  # later than the read timeout and the drain: lands after the next request
            out, self.very_late = b"", bytearray(clean)
        self.log.append((payload, clean, step))
        self.stale_alone = stale and not out
        self.rx += out

    def before_read(self) -> None:
        if self.held and not self.rx:
            # released on the read after the one that came up short: the driver's drain sees it
            self.rx += self.held
            self.held.clear()

    def after_reset(self) -> None:
        pass


class StaleReply(Violation):
    """A late reply to an earlier request was handed back as the answer to a new one."""


@dataclass
class KatanaDriverCase:
    op: str
    motor_deg: dict[str, float]
    plan: list[str]


class KatanaDriver(Target):
    name = "katana.driver"
    description = "KatanaArm over a fuzz:// serial line to the emulated firmware, replies faulted per input"
    allowed = (DeviceTimeout, ProtocolError)

    def __init__(self) -> None:
        from drivers.katana import KatanaArm, KatanaConfig
        from sim_devices.katana_fw import KatanaFirmware, KatanaFirmwareConfig, katana_servo_bank
        from tools.fuzzing import protocol_fuzz

        self.clock = ManualClock()
        self.bank = katana_servo_bank()
        self.fw = KatanaFirmware(self.bank, self.clock, config=KatanaFirmwareConfig(pace=False, calibrated=True),
                                 step_plant=True)
        self.wire = KatanaWire(self.fw, random.Random(0))
        url = protocol_fuzz.register(self.wire)
        self.arm = KatanaArm(KatanaConfig(port=url, assume_calibrated=True), self.clock)
        self.arm.connect()
        self.limits = self.arm.motor_limits_deg()

    def generate(self, rng: random.Random) -> KatanaDriverCase:
        op = rng.choice(("positions", "positions", "status", "motor", "identify"))
        motor_deg = {n: rng.uniform(lo + 1.0, hi - 1.0) for n, (lo, hi) in self.limits.items()}
        steps = ("ok", "drop", "cut", "corrupt", "wide", "split", "pad", "late")
        weights = (30, 15, 15, 15, 10, 10, 5, 3)
        plan = rng.choices(steps, weights, k=rng.choice((1, 2, 3, 4, 6)))
        self.wire.rng.seed(rng.random())
        return KatanaDriverCase(op, motor_deg, plan)

    def run(self, case: KatanaDriverCase) -> str:
        for n, d in case.motor_deg.items():
            self.bank.set_joint_position_deg(n, d)
        self.wire.plan = ReplyPlan(list(case.plan))
        self.wire.held.clear()
        self.wire.log.clear()
        self.wire.stale_delivered = False
        self.wire.stale_alone = False
        if case.op == "positions":
            truth = kc.AllPositions.decode(self.fw.handle(kc.req_all(kc.N_POSITIONS))).positions_enc
            got = self.arm.read_positions_enc().value
        elif case.op == "status":
            truth = kc.AllStatus.decode(self.fw.handle(kc.req_all(kc.N_STATUS))).flags
            got = self.arm.read_status().value
        elif case.op == "motor":
            name = "katana_m3"
            truth = kc.MotorState.decode(self.fw.handle(kc.req_read_motor(3)))
            got = self.arm.read_motor(name).value
        else:
            truth = kc.Identification.decode(self.fw.handle(kc.req_identification())).text
            got = self.arm.identify().identification
        if got != truth:
            accepted = [s for _, _, s in self.wire.log if s != "drop"][-1:] or ["?"]
            if accepted[0] == "wide":
                raise Inherent("a multi-byte corruption kept the CRC-16 valid (1 in 65,536)")
            if self.wire.stale_alone:
                # the request's own reply was lost and a late reply to an earlier one of the same
                # kind stood alone in its window: without sequence numbers no driver can tell
                raise Inherent("a late reply to an earlier request alone in the window of a lost reply "
                               "(the protocol has no sequence numbers)")
            if self.wire.stale_delivered:
                raise StaleReply(f"{case.op}: the arm returned {got} from a reply to an earlier request that "
                                 f"arrived after its timeout; the controller now holds {truth}")
            raise Violation(f"{case.op}: the arm returned {got}, the controller holds {truth} (plan {case.plan}, "
                            f"exchanges {[s for _, _, s in self.wire.log]})")
        retried = len(self.wire.log) > 1
        return f"{case.op}: true value{' after retries' if retried else ''}"

    def close(self) -> None:
        from tools.fuzzing import protocol_fuzz

        self.arm.close()
        protocol_fuzz.unregister(self.wire)


# ---------------------------------------------------------------------------------------------
# Dynamixel packets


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
    from sim_devices.dxl_servos import DxlServoChain, DxlServoSpec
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


TARGETS = (KatanaReply, KatanaRequest, KatanaDriver, DxlStatus, DxlInstruction, DxlStream, DxlDriver)
