"""Fuzz targets on the Katana's serial protocol: reply and request codecs, the firmware, the driver.

More in ``docs/modules.md`` (section ``tools.fuzzing.wire_katana``).
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from drivers.base import DeviceTimeout, ManualClock, ProtocolError
from drivers.katana import codec as kc
from tools.fuzzing import mutate
from tools.fuzzing.engine import Inherent, Target, Violation
from tools.fuzzing.protocol_fuzz import ReplyPlan, Wire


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
        from sim_devices.katana_config import KatanaFirmwareConfig, katana_servo_bank
        from sim_devices.katana_fw import KatanaFirmware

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
        from sim_devices.katana_config import KatanaFirmwareConfig, katana_servo_bank
        from sim_devices.katana_fw import KatanaFirmware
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


TARGETS = (KatanaReply, KatanaRequest, KatanaDriver)
