"""An emulated SLCAN (Lawicel serial-line CAN) adapter on a pty, bridged to a python-can bus.

More in ``docs/modules.md`` (section ``sim_devices.slcan_adapter``).
"""

from __future__ import annotations

import errno
import logging
import os
import random
import select
import tty
from collections import Counter
from dataclasses import dataclass

import can

from drivers.base import Clock, MonotonicClock, ProtocolError
from sim_devices.service_thread import Served, ServiceThread

log = logging.getLogger(__name__)

BITRATE_CODES = {
    0: 10_000,
    1: 20_000,
    2: 50_000,
    3: 100_000,
    4: 125_000,
    5: 250_000,
    6: 500_000,
    7: 750_000,
    8: 1_000_000,
    9: 83_300,
}
OK = b"\r"
BEL = b"\a"
MAX_LINE = 64
MAX_PENDING_BYTES = 64 * 1024

# status flag bits of the F command
FLAG_RX_FIFO_FULL = 0x01
FLAG_TX_FIFO_FULL = 0x02
FLAG_ERROR_WARNING = 0x04
FLAG_DATA_OVERRUN = 0x08
FLAG_ERROR_PASSIVE = 0x20
FLAG_ARBITRATION_LOST = 0x40
FLAG_BUS_ERROR = 0x80

CAN_ERR_BUSOFF = 0x040
NOISE_KINDS = ("non_ascii", "truncated")

_HEX = frozenset(b"0123456789abcdefABCDEF")


@dataclass(frozen=True, slots=True)
class SlcanFrame:
    arbitration_id: int
    data: bytes
    extended: bool = False
    remote: bool = False
    dlc: int = 0


@dataclass(frozen=True, slots=True)
class SlcanCommand:
    """One parsed command line. ``kind`` is the command letter's meaning; ``value`` its argument."""

    kind: str
    value: int | None = None
    frame: SlcanFrame | None = None


_SIMPLE = {
    b"O": "open",
    b"L": "listen",
    b"C": "close",
    b"V": "version",
    b"v": "sw_version",
    b"N": "serial",
    b"F": "status",
}


def _hex(field: bytes, what: str) -> int:
    if not field or any(c not in _HEX for c in field):
        raise ProtocolError(f"SLCAN: {what} {field!r} is not hexadecimal")
    return int(field, 16)


def parse_line(line: bytes) -> SlcanCommand:
    """Parse one command line (without its ``\\r``); malformed input raises ``ProtocolError``."""
    if not isinstance(line, (bytes, bytearray)):
        raise ProtocolError(f"SLCAN: a line must be bytes, got {type(line).__name__}")
    line = bytes(line)
    if len(line) > MAX_LINE:
        raise ProtocolError(f"SLCAN: line of {len(line)} bytes is too long")
    if not line:
        return SlcanCommand("noop")
    head = line[:1]
    if line in _SIMPLE:
        return SlcanCommand(_SIMPLE[line])
    if head in (b"t", b"T", b"r", b"R"):
        extended = head in (b"T", b"R")
        remote = head in (b"r", b"R")
        id_len = 8 if extended else 3
        if len(line) < 1 + id_len + 1:
            raise ProtocolError(f"SLCAN: frame line {line!r} is too short")
        can_id = _hex(line[1 : 1 + id_len], "identifier")
        if can_id > (0x1FFFFFFF if extended else 0x7FF):
            raise ProtocolError(f"SLCAN: identifier 0x{can_id:X} out of range")
        dlc_c = line[1 + id_len : 2 + id_len]
        if dlc_c not in b"012345678" or len(dlc_c) != 1:
            raise ProtocolError(f"SLCAN: data length {dlc_c!r} must be 0..8")
        dlc = int(dlc_c)
        rest = line[2 + id_len :]
        if remote:
            if rest:
                raise ProtocolError(f"SLCAN: remote frame {line!r} carries data")
            return SlcanCommand("frame", frame=SlcanFrame(can_id, b"", extended, True, dlc))
        if len(rest) != 2 * dlc:
            raise ProtocolError(f"SLCAN: frame {line!r} has {len(rest)} hex digits for {dlc} bytes")
        if rest and any(c not in _HEX for c in rest):
            raise ProtocolError(f"SLCAN: frame data {rest!r} is not hexadecimal")
        return SlcanCommand("frame", frame=SlcanFrame(can_id, bytes.fromhex(rest.decode()), extended, False, dlc))
    if head == b"S":
        if len(line) != 2 or line[1:] not in b"0123456789":
            raise ProtocolError(f"SLCAN: bit rate command {line!r} must be S0..S9")
        return SlcanCommand("bitrate", value=int(line[1:]))
    if head == b"s":
        if len(line) != 5:
            raise ProtocolError(f"SLCAN: BTR command {line!r} must be sxxyy")
        return SlcanCommand("btr", value=_hex(line[1:], "BTR"))
    if head == b"Z":
        if line not in (b"Z0", b"Z1"):
            raise ProtocolError(f"SLCAN: timestamp command {line!r} must be Z0 or Z1")
        return SlcanCommand("timestamp", value=int(line[1:]))
    if head in (b"M", b"m"):
        if len(line) != 9:
            raise ProtocolError(f"SLCAN: acceptance command {line!r} must have 8 hex digits")
        return SlcanCommand("acceptance_code" if head == b"M" else "acceptance_mask", value=_hex(line[1:], "value"))
    raise ProtocolError(f"SLCAN: unknown command {line!r}")


def format_frame(frame: SlcanFrame, timestamp_ms: int | None = None) -> bytes:
    """The line an adapter sends the host for a received frame (``\\r`` included)."""
    if frame.extended:
        head = f"{'R' if frame.remote else 'T'}{frame.arbitration_id:08X}"
    else:
        head = f"{'r' if frame.remote else 't'}{frame.arbitration_id:03X}"
    dlc = frame.dlc if frame.remote else len(frame.data)
    body = "" if frame.remote else frame.data.hex().upper()
    ts = "" if timestamp_ms is None else f"{timestamp_ms % 60000:04X}"
    return f"{head}{dlc:d}{body}{ts}\r".encode()


class SlcanAdapter(Served):
    """A Lawicel-protocol CAN adapter on a pty, forwarding frames to and from a python-can bus."""

    def __init__(
        self,
        channel: str | None = None,
        *,
        bus: can.BusABC | None = None,
        clock: Clock | None = None,
        version: str = "1013",
        serial_number: str = "SIM0",
        noise_rate: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not 0.0 <= noise_rate <= 1.0:
            raise ValueError(f"SlcanAdapter noise_rate must be within [0, 1], got {noise_rate}")
        self.noise_rate = float(noise_rate)
        self._rng = random.Random(seed)
        self._noise_queue: list[str] = []
        if bus is None and channel is None:
            raise ValueError("SlcanAdapter needs a virtual channel name or a python-can bus")
        self._own_bus = bus is None
        self._bus = bus if bus is not None else can.Bus(interface="virtual", channel=channel)
        self.clock = clock or MonotonicClock()
        self._t0 = self.clock.now()
        self.version = version
        self.serial_number = serial_number
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self.is_open = False
        self.listen_only = False
        self.bitrate: int | None = None
        self.timestamps = False
        self.status_flags = 0
        self._rx = bytearray()
        self._tx = bytearray()
        self._service = ServiceThread(self._run, "slcan-adapter")
        self.counts: Counter[str] = Counter()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> SlcanAdapter:
        self._service.start()
        return self

    def close(self) -> None:
        self._service.stop()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1
        if self._own_bus:
            self._bus.shutdown()

    # ------------------------------------------------------------------ the service loop
    def _run(self) -> None:
        while not self._service.stopping:
            try:
                readable, _, _ = select.select([self._master], [], [], 0.001)
            except (OSError, ValueError):
                break
            if readable:
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError as exc:
                    if exc.errno == errno.EIO:  # no process has the port open
                        data = b""
                    else:
                        raise
                if data:
                    self._feed(data)
            self._pump_bus()
            self._write_out()

    def _feed(self, data: bytes) -> None:
        self._rx.extend(data)
        while True:
            i = self._rx.find(b"\r")
            if i < 0:
                if len(self._rx) > MAX_LINE:
                    self._rx.clear()
                    self._answer(BEL)
                    self.counts["errors"] += 1
                return
            line = bytes(self._rx[:i])
            del self._rx[: i + 1]
            self._answer(self.handle_line(line))

    def _answer(self, data: bytes) -> None:
        if data:
            self._tx.extend(data)

    def _write_out(self) -> None:
        if not self._tx:
            return
        try:
            n = os.write(self._master, self._tx)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            log.debug("SLCAN adapter write failed: %s", exc)
            n = 0
        del self._tx[:n]

    def _pump_bus(self) -> None:
        while True:
            try:
                msg = self._bus.recv(0)
            except can.CanError:
                return
            if msg is None:
                return
            if msg.is_error_frame:
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self.status_flags |= FLAG_BUS_ERROR | FLAG_ERROR_PASSIVE
                else:
                    self.status_flags |= FLAG_ERROR_WARNING
                continue
            if not self.is_open:
                continue
            if len(self._tx) > MAX_PENDING_BYTES:
                self.status_flags |= FLAG_DATA_OVERRUN
                self.counts["overruns"] += 1
                continue
            self._maybe_noise()
            ts = int((self.clock.now() - self._t0) * 1000) if self.timestamps else None
            frame = SlcanFrame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_remote_frame, msg.dlc)
            self._tx.extend(format_frame(frame, ts))
            self.counts["frames_to_host"] += 1

    # ------------------------------------------------------------------ line noise
    def inject_noise(self, kind: str = "non_ascii") -> None:
        """Send the host one damaged line before the next frame: ``non_ascii`` (a byte >= 0x80, as a
        USB-serial glitch or a baud mismatch produces) or ``truncated`` (a frame line cut short)."""
        if kind not in NOISE_KINDS:
            raise ValueError(f"noise kind must be one of {', '.join(NOISE_KINDS)}, got {kind!r}")
        self._noise_queue.append(kind)

    def _maybe_noise(self) -> None:
        if self.noise_rate and self._rng.random() < self.noise_rate:
            self._noise_queue.append(NOISE_KINDS[self._rng.randrange(len(NOISE_KINDS))])
        while self._noise_queue:
            kind = self._noise_queue.pop(0)
            self._tx.extend(b"t1\xa53\r" if kind == "non_ascii" else b"t12\r")
            self.counts[f"noise_{kind}"] += 1

    # ------------------------------------------------------------------ commands
    def handle_line(self, line: bytes) -> bytes:
        """Execute one command line and return the answer bytes (also usable without the pty)."""
        self.counts["lines"] += 1
        try:
            cmd = parse_line(line)
        except ProtocolError as exc:
            log.debug("%s", exc)
            self.counts["errors"] += 1
            return BEL
        kind = cmd.kind
        closed_only = {"bitrate", "btr", "open", "listen", "timestamp", "acceptance_code", "acceptance_mask"}
        if kind in closed_only and self.is_open or kind in ("close", "status") and not self.is_open:
            self.counts["errors"] += 1
            return BEL
        if kind == "noop":
            return OK
        if kind == "frame":
            return self._send_frame(cmd.frame)  # type: ignore[arg-type]
        if kind == "bitrate":
            self.bitrate = BITRATE_CODES[cmd.value]  # type: ignore[index]
        elif kind == "btr":
            self.bitrate = None
        elif kind in ("open", "listen"):
            self.is_open, self.listen_only = True, kind == "listen"
        elif kind == "close":
            self.is_open = self.listen_only = False
        elif kind == "timestamp":
            self.timestamps = bool(cmd.value)
        elif kind == "version":
            return f"V{self.version}\r".encode()
        elif kind == "sw_version":
            return f"v{self.version}\r".encode()
        elif kind == "serial":
            return f"N{self.serial_number}\r".encode()
        elif kind == "status":
            flags, self.status_flags = self.status_flags, 0
            return f"F{flags:02X}\r".encode()
        return OK

    def _send_frame(self, f: SlcanFrame) -> bytes:
        if not self.is_open or self.listen_only:
            self.counts["errors"] += 1
            return BEL
        msg = can.Message(
            arbitration_id=f.arbitration_id,
            data=f.data,
            is_extended_id=f.extended,
            is_remote_frame=f.remote,
            dlc=f.dlc if f.remote else len(f.data),
        )
        try:
            self._bus.send(msg)
        except can.CanError:
            self.status_flags |= FLAG_TX_FIFO_FULL
            self.counts["errors"] += 1
            return BEL
        self.counts["frames_to_bus"] += 1
        return b"Z\r" if f.extended else b"z\r"
