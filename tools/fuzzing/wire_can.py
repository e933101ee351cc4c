"""Fuzz targets on the CAN side: the iCub-style frame codec, the emulated boards, SLCAN both ways.

More in ``docs/modules.md`` (section ``tools.fuzzing.wire_can``).
"""

from __future__ import annotations

import random
import uuid
from dataclasses import dataclass

import can

from drivers.base import ManualClock, ProtocolError
from drivers.can_joints import codec
from drivers.can_joints.codec import (
    REPLY_LAYOUT,
    REQUEST_LAYOUT,
    PeriodicMessage,
    PollingReply,
    PollingRequest,
    PositionBroadcast,
)
from tools.fuzzing import mutate
from tools.fuzzing.engine import Inherent, Target, Violation

_RANGES = {"B": (0, 255), "h": (-32768, 32767), "i": (-(2**31), 2**31 - 1)}
_ODD_INTS = (-1, 16, 255, 256, 2**31, -(2**31) - 1, 2**40, True, None, 1.5, "1")


def _rand_args(fmt: str, rng: random.Random) -> tuple:
    return tuple(rng.randint(*_RANGES[c]) for c in fmt)


def random_message(rng: random.Random, host: int = 0) -> codec.Message:
    """A valid message of any kind, fields drawn across their whole range."""
    kind = rng.randrange(4)
    addr = rng.choice([a for a in range(16) if a != host])
    if kind == 0:
        return PositionBroadcast(rng.randrange(16), _rand_args("ii", rng))
    if kind == 1:
        mtype = rng.choice([t for t in range(16) if t != codec.PeriodicType.POSITION])
        return PeriodicMessage(rng.randrange(16), mtype, rng.randbytes(rng.randrange(9)))
    if kind == 2:
        cmd = rng.choice(list(REQUEST_LAYOUT))
        return PollingRequest(addr, rng.randrange(2), cmd, _rand_args(REQUEST_LAYOUT[cmd], rng), sender=host)
    cmd = rng.choice(list(REPLY_LAYOUT))
    return PollingReply(addr, rng.randrange(2), cmd, _rand_args(REPLY_LAYOUT[cmd], rng), recipient=host)


@dataclass
class FrameCase:
    arbitration_id: object
    data: object
    host: int
    note: str


class CanDecode(Target):
    name = "can.decode"
    description = "drivers.can_joints.codec.decode_frame on random and mutated frames"
    allowed = (ProtocolError,)

    def generate(self, rng: random.Random) -> FrameCase:
        host = 0 if rng.random() < 0.8 else rng.randrange(16)
        r = rng.random()
        if r < 0.25:
            length = rng.randrange(9) if rng.random() < 0.9 else rng.randrange(9, 14)
            return FrameCase(rng.randrange(0x800), rng.randbytes(length), host, "random")
        if r < 0.3:
            return FrameCase(rng.choice((-1, 0x800, 0x1FFFFFFF, 2**40, None, "0x10", 1.0)),
                             rng.choice((b"", b"\x01", bytearray(b"\x14"), memoryview(b"\x14"), "abc", None, [1])),
                             host, "odd types")
        frame = codec.encode(random_message(rng, host))
        if r < 0.45:
            return FrameCase(frame.arbitration_id, frame.data, host, "valid")
        ident, data = frame.arbitration_id, frame.data
        if rng.random() < 0.3:
            ident ^= 1 << rng.randrange(11)
            return FrameCase(ident, data, host, f"id bit flip -> 0x{ident:03X}")
        data, note = mutate.mutate_bytes(data, rng)
        return FrameCase(ident, data, host, note)

    def run(self, case: FrameCase) -> str:
        msg = codec.decode_frame(case.arbitration_id, case.data, host_address=case.host)
        frame = codec.encode(msg)
        if frame.arbitration_id != case.arbitration_id or frame.data != bytes(case.data):
            raise Violation(
                f"0x{case.arbitration_id:03X} {bytes(case.data).hex()} decoded to {msg}, which encodes to "
                f"0x{frame.arbitration_id:03X} {frame.data.hex()}"
            )
        return type(msg).__name__


class CanEncode(Target):
    name = "can.encode"
    description = "drivers.can_joints.codec.encode on messages with random (often invalid) fields"
    allowed = (ProtocolError,)

    def generate(self, rng: random.Random) -> codec.Message:
        msg = random_message(rng, host=0 if rng.random() < 0.8 else rng.randrange(16))
        if rng.random() < 0.3:
            return msg
        fields = [f for f in msg.__dataclass_fields__]
        name = rng.choice(fields)
        value = getattr(msg, name)
        if name in ("args", "ticks"):
            value = tuple(value)
            if value and rng.random() < 0.7:
                i = rng.randrange(len(value))
                value = value[:i] + (rng.choice(_ODD_INTS),) + value[i + 1:]
            else:
                value = value + (1,) if rng.random() < 0.5 else value[:-1]
        elif name == "payload":
            value = rng.choice((rng.randbytes(rng.randrange(12)), "text", None, bytearray(3)))
        elif name == "command":
            value = rng.choice((rng.randrange(128), 200, -1, None, "27"))
        else:
            value = rng.choice(_ODD_INTS + (rng.randrange(16),))
        return type(msg)(**{**{f: getattr(msg, f) for f in fields}, name: value})

    def run(self, msg: codec.Message) -> str:
        frame = codec.encode(msg)
        host = msg.sender if isinstance(msg, PollingRequest) else msg.recipient if isinstance(msg, PollingReply) else 0
        back = codec.decode_frame(frame.arbitration_id, frame.data, host_address=host)
        want = msg
        if isinstance(msg, PeriodicMessage) and msg.msg_type == codec.PeriodicType.POSITION:
            want = PositionBroadcast(msg.address, codec.decode_position_payload(bytes(msg.payload)))
        if _normal(back) != _normal(want):
            raise Violation(
                f"{msg} encodes to 0x{frame.arbitration_id:03X} {frame.data.hex()}, which decodes to {back}"
            )
        return type(msg).__name__


def _normal(msg: codec.Message) -> tuple:
    if isinstance(msg, PositionBroadcast):
        return ("pos", msg.address, tuple(msg.ticks))
    if isinstance(msg, PeriodicMessage):
        return ("periodic", msg.address, int(msg.msg_type), bytes(msg.payload))
    if isinstance(msg, PollingRequest):
        return ("req", msg.address, msg.axis, int(msg.command), tuple(msg.args), msg.sender)
    return ("rep", msg.address, msg.axis, int(msg.command), tuple(msg.args), msg.recipient)


# ---------------------------------------------------------------------------------------------
# the emulated boards


PERIODIC_SENT = (1, 3, 7)  # POSITION, STATUS, VELOCITY: what the emulated boards broadcast


class CanBoards(Target):
    """The emulated boards on a virtual bus, fed mutated requests; their output must stay valid."""

    name = "can.boards"
    description = "sim_devices.can_boards: mutated requests on the bus, the boards' frames checked"
    allowed = ()

    def __init__(self) -> None:
        from drivers.can_joints import CanJointsConfig, JointSpec
        from sim_devices.can_boards import CanBoardsEmulator
        from sim_devices.plant import ServoBank

        self.clock = ManualClock()
        joints = {
            "a0": JointSpec(1, 0, -30.0, 30.0, 100.0), "a1": JointSpec(1, 1, -20.0, 20.0, 100.0),
            "b0": JointSpec(2, 0, -45.0, 45.0, 100.0, encoder_ticks_per_deg=-11.375, zero_deg=3.0),
        }
        self.bank = ServoBank()
        for n in joints:
            self.bank.add_joint(n, 1.0, 150.0, 1500.0, -90.0, 90.0)
        channel = f"fuzz-can-{uuid.uuid4().hex}"
        self.cfg = CanJointsConfig(joints=joints, channel=channel)
        self.emu = CanBoardsEmulator(self.bank, self.cfg, self.clock, step_plant=True).start()
        self.host = can.Bus(interface="virtual", channel=channel)

    def generate(self, rng: random.Random) -> list[tuple[int, bytes]]:
        frames = []
        for _ in range(rng.choice((1, 1, 2, 3))):
            cmd = rng.choice(list(REQUEST_LAYOUT))
            addr = rng.choice((1, 1, 2, 2, 3, 15))
            req = PollingRequest(addr, rng.randrange(2), cmd, _rand_args(REQUEST_LAYOUT[cmd], rng))
            f = codec.encode(req)
            ident, data = f.arbitration_id, f.data
            if rng.random() < 0.5:
                data, _ = mutate.mutate_bytes(data, rng)
                data = data[:8]
            if rng.random() < 0.1:
                ident = rng.randrange(0x800)
            frames.append((ident, data))
        return frames

    def run(self, frames: list[tuple[int, bytes]]) -> str:
        # any class-0 frame from the host may be a command the boards know (more than the driver uses)
        asked = {(ident & 0xF, data[0]) for ident, data in frames if ident & 0x7F0 == 0 and data}
        for ident, data in frames:
            self.host.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False))
        self.clock.advance(0.001)
        replies = 0
        while (msg := self.host.recv(0)) is not None:
            ident, data = msg.arbitration_id, bytes(msg.data)
            if ident & 0x700 == 0x100:
                if (ident & 0xF) not in PERIODIC_SENT or len(data) != 8:
                    raise Violation(f"the boards sent periodic frame 0x{ident:03X} {data.hex()}")
                continue
            if ident & 0x70F != 0 or not data or ((ident >> 4) & 0xF, data[0]) not in asked:
                raise Violation(f"the boards sent an unrequested frame 0x{ident:03X} {data.hex()}")
            if (data[0] & 0x7F) in {int(c) for c in REPLY_LAYOUT}:
                try:
                    out = codec.decode_frame(ident, data)
                except ProtocolError as exc:
                    raise Violation(f"the boards sent a malformed frame 0x{ident:03X} {data.hex()}: {exc}") from None
                if not isinstance(out, PollingReply):
                    raise Violation(f"the boards sent {out}")
            replies += 1
        return "replied" if replies else "no reply"

    def close(self) -> None:
        self.emu.close()
        self.host.shutdown()


# ---------------------------------------------------------------------------------------------
# SLCAN


def random_slcan_frame(rng: random.Random):
    from sim_devices.slcan_adapter import SlcanFrame

    extended = rng.random() < 0.2
    remote = rng.random() < 0.1
    ident = rng.randrange(0x20000000 if extended else 0x800)
    if remote:
        return SlcanFrame(ident, b"", extended, True, rng.randrange(9))
    data = rng.randbytes(rng.randrange(9))
    return SlcanFrame(ident, data, extended, False, len(data))


_COMMAND_LINES = (b"", b"O", b"L", b"C", b"V", b"v", b"N", b"F", b"S8", b"S0", b"S9", b"s031C", b"Z0", b"Z1",
                  b"M00000000", b"mFFFFFFFF")


def random_slcan_line(rng: random.Random) -> tuple[bytes, str]:
    from sim_devices.slcan_adapter import format_frame

    r = rng.random()
    if r < 0.1:
        return rng.randbytes(rng.randrange(1, 30)), "random"
    if r < 0.3:
        line = rng.choice(_COMMAND_LINES)
    else:
        line = format_frame(random_slcan_frame(rng))[:-1]
        if rng.random() < 0.2:
            line = line[:1] + line[1:].lower()
    if rng.random() < 0.35:
        return line, "valid"
    out, note = mutate.mutate_bytes(line, rng)
    return out, note


class SlcanParse(Target):
    name = "slcan.parse"
    description = "sim_devices.slcan_adapter.parse_line (the adapter's command grammar)"
    allowed = (ProtocolError,)

    def generate(self, rng: random.Random) -> tuple[bytes, str]:
        if rng.random() < 0.02:
            return rng.choice(("t123", None, 5, bytearray(b"O"), b"t" * 200)), "odd types"  # type: ignore[return-value]
        return random_slcan_line(rng)

    def run(self, case) -> str:
        from sim_devices.slcan_adapter import BITRATE_CODES, format_frame, parse_line

        line, _ = case
        cmd = parse_line(line)
        if cmd.kind == "frame":
            f = cmd.frame
            back = format_frame(f)[:-1]
            raw = bytes(line)
            if back != raw[:1] + raw[1:].upper():
                raise Violation(f"{raw!r} parsed to {f}, which formats as {back!r}")
            if not f.remote and len(f.data) != f.dlc:
                raise Violation(f"{raw!r}: {len(f.data)} data bytes for DLC {f.dlc}")
        elif cmd.kind == "bitrate" and cmd.value not in BITRATE_CODES:
            raise Violation(f"{line!r}: bit rate code {cmd.value}")
        return cmd.kind


class SlcanAdapterLines(Target):
    """The emulated adapter's line handler, in both channel states; frames checked on the bus."""

    name = "slcan.adapter"
    description = "sim_devices.slcan_adapter.SlcanAdapter.handle_line, answers and forwarded frames"
    allowed = ()

    def __init__(self) -> None:
        from sim_devices.slcan_adapter import SlcanAdapter

        channel = f"fuzz-slcan-{uuid.uuid4().hex}"
        self.adapter = SlcanAdapter(channel)  # not started: lines are handed over directly
        self.listener = can.Bus(interface="virtual", channel=channel)

    def generate(self, rng: random.Random) -> list[bytes]:
        lines = []
        if rng.random() < 0.3:
            lines.append(rng.choice((b"O", b"C", b"L", b"S8")))
        lines.append(random_slcan_line(rng)[0])
        return lines

    def run(self, lines: list[bytes]) -> str:
        from sim_devices.slcan_adapter import parse_line

        label = ""
        for line in lines:
            was_open = self.adapter.is_open
            ans = self.adapter.handle_line(line)
            got = []
            while (m := self.listener.recv(0)) is not None:
                got.append(m)
            if ans in (b"z\r", b"Z\r"):
                f = parse_line(line).frame
                if not was_open or len(got) != 1:
                    raise Violation(f"{line!r} answered {ans!r} with the channel {'open' if was_open else 'closed'}"
                                    f" and {len(got)} frame(s) on the bus")
                m = got[0]
                if (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame) != (
                        f.arbitration_id, f.data, f.extended, f.remote) or (f.remote and m.dlc != f.dlc):
                    raise Violation(f"{line!r} put {m} on the bus")
                if (ans == b"Z\r") != f.extended:
                    raise Violation(f"{line!r} answered {ans!r}")
                label = "frame sent"
            else:
                if got:
                    raise Violation(f"{line!r} answered {ans!r} but put {len(got)} frame(s) on the bus")
                if ans not in (b"\r", b"\a") and not (ans[:1] in b"VvNF" and ans.endswith(b"\r") and len(ans) > 2):
                    raise Violation(f"{line!r} answered {ans!r}")
                label = label or ("OK" if ans == b"\r" else "BEL" if ans == b"\a" else ans[:1].decode())
        return label

    def close(self) -> None:
        self.adapter.close()
        self.listener.shutdown()


class SlcanHost(Target):
    """python-can's ``slcan`` receive path on the lines an adapter sends, mutated."""

    name = "slcan.host"
    description = "python-can slcanBus.recv (the JointBus receive path over SLCAN) on mutated adapter lines"
    # python-can raises these for a line it cannot parse; JointBus's receive thread turns them into a FAULT
    allowed = (can.CanError, ValueError, IndexError)

    def __init__(self) -> None:
        from tools.fuzzing.protocol_fuzz import Wire

        self.wire = Wire()
        self.bus = None
        self._open()

    def _open(self) -> None:
        from tools.fuzzing import protocol_fuzz

        if self.bus is not None:
            self.bus.shutdown()
            protocol_fuzz.unregister(self.wire)
        url = protocol_fuzz.register(self.wire)
        self.bus = can.Bus(interface="slcan", channel=url, bitrate=1_000_000, sleep_after_open=0)
        self.wire.rx.clear()

    def generate(self, rng: random.Random):
        from sim_devices.slcan_adapter import format_frame

        frame = random_slcan_frame(rng)
        ts = rng.randrange(60000) if rng.random() < 0.2 else None
        line = format_frame(frame, ts)
        if rng.random() < 0.3:
            return frame, ts, line, "valid"
        body, note = mutate.mutate_bytes(line[:-1], rng)
        return frame, ts, body + b"\r", note

    def run(self, case) -> str:
        frame, ts, line, note = case
        self.wire.rx += line
        msgs = []
        errors: list[BaseException] = []
        while self.wire.rx:
            try:
                m = self.bus.recv(0)
            except self.allowed as exc:  # python-can gave up on one line; the next lines still count
                errors.append(exc)
                if len(errors) > 64:
                    break
                continue
            if m is not None:
                msgs.append(m)
        wedged = self._check_alive()
        if errors and not msgs:
            if wedged:  # JointBus: the receive error faults the bus, recover() reopens it
                return f"{type(errors[0]).__name__}, python-can wedged: good after a reopen"
            raise errors[0]
        if note == "valid":
            if len(msgs) != 1 or not _same(msgs[0], frame):
                raise Violation(f"{line!r} (a valid adapter line) gave {msgs}")
            return "valid line"
        suffix = ", python-can wedged: good after a reopen" if wedged else ""
        if not msgs:
            return "no frame" + suffix
        if any(_same(m, frame) for m in msgs):
            return "frame intact" + suffix
        # what JointBus._handle does with each frame: ignore extended/remote, decode the rest
        taken = False
        for m in msgs:
            if m.is_extended_id or m.is_remote_frame or m.is_error_frame:
                continue
            try:
                codec.decode_frame(m.arbitration_id, bytes(m.data))
            except ProtocolError:
                continue
            taken = True
        if not taken:
            return "corrupted frame, dropped by the driver's codec" + suffix
        raise Inherent("a mutated line stayed well formed: another frame (SLCAN lines carry no checksum)")

    def _probe(self) -> str | None:
        """A good line through the bus: ``None`` when it decodes, else what went wrong."""
        self.wire.rx += b"t1118FFFFFFFF00000100\r"
        try:
            m = self.bus.recv(0)
        except (can.CanError, ValueError, IndexError) as exc:
            self.wire.rx.clear()
            return f"{type(exc).__name__}: {exc}"
        if m is None or m.arbitration_id != 0x111:
            self.wire.rx.clear()
            return f"gave {m}"
        return None

    def _check_alive(self) -> bool:
        """After each case a good line must decode. python-can 4.6's slcan parser stays wedged after a
        byte that is not UTF-8 (every later recv fails); JointBus counts the receive error, faults,
        and its recover() reopens the bus. The same here: True when a reopen was needed, and a
        :class:`Violation` when even the reopened bus fails on a good line."""
        if self._probe() is None:
            return False
        self._open()
        failed = self._probe()
        if failed is not None:
            raise Violation(f"a good line still fails after reopening the bus: {failed}")
        return True

    def close(self) -> None:
        from tools.fuzzing import protocol_fuzz

        if self.bus is not None:
            self.bus.shutdown()
        protocol_fuzz.unregister(self.wire)


def _same(m: can.Message, f) -> bool:
    if (m.arbitration_id, m.is_extended_id, m.is_remote_frame) != (f.arbitration_id, f.extended, f.remote):
        return False
    return m.dlc == f.dlc if f.remote else bytes(m.data) == f.data


TARGETS = (CanDecode, CanEncode, CanBoards, SlcanParse, SlcanAdapterLines, SlcanHost)
