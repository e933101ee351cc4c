"""The receive side of ``JointBus``: frames from the bus into timestamped positions, polling replies
and the boards' health (STATUS broadcasts, silences, faults), and recovery from undecodable input."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import can

from drivers.base import Clock, ProtocolError
from drivers.can_joints import codec
from drivers.can_joints.codec import ControlMode, PeriodicMessage, PeriodicType, PollingReply, PositionBroadcast
from drivers.can_joints.config_can_joints import CanJointsConfig
from drivers.can_transport import nothing_waiting

if TYPE_CHECKING:
    from drivers.can_joints.bus import JointBus

log = logging.getLogger(__name__)

MAX_TIMESTAMP_AGE_S = 5.0  # an older interface timestamp is taken as a clock mismatch and ignored

FLUSHES_BEFORE_REOPEN = 3  # consecutive undecodable frames cured by a flush before the bus is reopened
# what an interface raises for a line it cannot decode (python-can's slcan: index, hex and UTF-8 errors)
RECEIVE_ERRORS = (can.CanError, ValueError, IndexError)

# SocketCAN error classes (the arbitration id of an error frame)
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100


@dataclass(frozen=True)
class BoardHealth:
    """What the driver knows of one board address from its broadcasts."""

    address: int
    status_age_s: float | None  # None: no STATUS received since connect
    silent: bool
    faults: Mapping[str, int]  # joint -> STATUS fault bits (-1: hwFault mode without bits)


class NotifierListener(can.Listener):
    def __init__(self, owner: JointBus) -> None:
        self._owner = owner

    def on_message_received(self, msg: can.Message) -> None:
        now = self._owner.clock.now()
        # python-can stamps frames in time.time() seconds, at reception by the kernel or adapter
        # (socketcan, virtual) or when parsed (slcan). Their age corrects for a backlog in the
        # receive queue, so a late-processed frame is not taken for a fresh one.
        age = time.time() - msg.timestamp
        if 0.0 < age < MAX_TIMESTAMP_AGE_S:
            now -= age
        self._owner._handle(msg, now)

    def on_error(self, exc: Exception) -> bool:
        # True: handled (the adapter's buffer flushed), python-can's Notifier keeps receiving
        return self._owner._on_receive_error(exc)

    def stop(self) -> None:
        pass


class CanReceive:
    """The receive half of ``JointBus`` (a mixin): it needs the driver's ``name``, ``config``, ``clock``,
    ``stats``, ``_lock``, the open ``_bus``, the joint tables and the reading store of ``JointsBase``."""

    name: str
    config: CanJointsConfig
    clock: Clock
    stats: Counter[str]
    _lock: threading.RLock
    _bus: can.BusABC | None
    _host: int
    _specs: dict[str, Any]
    _scales: dict[str, Any]
    _slot_to_name: dict[tuple[int, int], str]
    _replies: dict[tuple[int, int], tuple[int, PollingReply]]
    _reply_counter: int
    _errors_in_row: int
    _needs_reopen: bool
    _board_status: dict[int, tuple[float, bytes]]
    _status_since: float
    _faulted: dict[str, int]
    _reported_silent: set[int]

    def _drain(self, max_frames: int = 1_000_000) -> int:
        bus = self._bus
        if bus is None:
            return 0
        now = self.clock.now()
        n = 0
        while n < max_frames:
            if nothing_waiting(bus):
                break
            try:
                msg = bus.recv(0)
            except RECEIVE_ERRORS as exc:
                self._on_receive_error(exc)
                break
            if msg is None:
                break
            self._handle(msg, now)
            n += 1
        return n

    def _on_receive_error(self, exc: Exception) -> bool:
        """A frame the interface could not decode (adapter noise). First flush the interface's input
        (python-can's slcan keeps an undecodable byte in its buffer for good until ``flush()``); only
        when that fails, or errors keep coming with no good frame between, fault for a reopen."""
        self.stats["receive_errors"] += 1
        self._errors_in_row += 1
        bus = self._bus
        if bus is None:
            return False
        if self._errors_in_row <= FLUSHES_BEFORE_REOPEN:
            try:
                bus.flush() if hasattr(bus, "flush") else bus.flush_tx_buffer()  # type: ignore[attr-defined]
            except Exception as flush_exc:  # noqa: BLE001 (any failure of the interface: reopen)
                log.warning("%s: flushing the CAN interface failed (%s)", self.name, flush_exc)
            else:
                self.stats["flushes"] += 1
                log.info("%s: CAN receive error (%s): interface input flushed", self.name, exc)
                return True
        self._needs_reopen = True
        self.fault(f"CAN receive failed: {exc}")
        return False

    def _handle(self, msg: can.Message, now: float) -> None:
        stats = self.stats
        stats["frames_received"] += 1
        self._errors_in_row = 0
        if msg.is_error_frame:
            self._on_error_frame(msg)
            return
        if msg.is_extended_id or msg.is_remote_frame:
            stats["frames_ignored"] += 1
            return
        try:
            m = codec.decode_frame(msg.arbitration_id, msg.data, host_address=self._host)
        except ProtocolError as exc:
            stats["malformed"] += 1
            log.debug("%s: ignoring malformed frame 0x%03X %s: %s", self.name, msg.arbitration_id, msg.data, exc)
            return
        if isinstance(m, PositionBroadcast):
            updates = []
            with self._lock:
                for axis in (0, 1):
                    name = self._slot_to_name.get((m.address, axis))
                    if name is None:
                        continue
                    updates.append((name, self._store(name, self._scales[name].ticks_to_deg(m.ticks[axis]), now)))
            if not updates:
                stats["frames_ignored"] += 1
                return
            stats["broadcasts"] += 1
            self._publish(updates)
        elif isinstance(m, PeriodicMessage) and m.msg_type == PeriodicType.STATUS and len(m.payload) == 8:
            stats["status_broadcasts"] += 1
            self._on_status(m.address, m.payload, now)
        elif isinstance(m, PollingReply):
            stats["replies"] += 1
            key = (m.address, int(m.command) | (codec.ODD_AXIS_BIT if m.axis else 0))
            with self._lock:
                self._reply_counter += 1
                self._replies[key] = (self._reply_counter, m)
        else:
            stats["frames_ignored"] += 1

    def _on_status(self, address: int, payload: bytes, now: float) -> None:
        """A board's STATUS: fault bits and control mode of both axes (robot-facts 2.3)."""
        newly = []
        with self._lock:
            self._board_status[address] = (now, bytes(payload))
            self._reported_silent.discard(address)
            for axis in (0, 1):
                name = self._slot_to_name.get((address, axis))
                if name is None:
                    continue
                bits = payload[2 * axis]
                if payload[2 * axis + 1] == ControlMode.HW_FAULT:
                    bits = bits or -1
                if bits and name not in self._faulted:
                    newly.append(name)
                if bits:
                    self._faulted[name] = bits
                else:
                    self._faulted.pop(name, None)
        if newly:
            self.stats["board_faults"] += len(newly)
            self.fault("board fault on " + ", ".join(
                f"{n} (address {self._specs[n].address}, fault bits 0x{self._faulted[n] & 0xFF:02X})" for n in newly))

    def _status_enabled(self) -> bool:
        return bool(self.config.broadcast_mask & codec.bcast_bit(PeriodicType.STATUS))

    def board_health(self) -> dict[int, BoardHealth]:
        """Per board address: age of its last STATUS, whether it is silent (no STATUS for
        ``status_timeout_s``, or no position broadcast for ``stale_after_s``) and its axes' faults."""
        self._service()
        now = self.clock.now()
        out: dict[int, BoardHealth] = {}
        with self._lock:
            for addr in self.config.addresses:
                got = self._board_status.get(addr)
                age = now - (got[0] if got else self._status_since)
                joints = [n for n, sp in self._specs.items() if sp.address == addr]
                no_positions = all(not self._age_ok(n, now) for n in joints)
                status_silent = self._status_enabled() and age > self.config.status_timeout_s
                faults = {n: self._faulted[n] for n in joints if n in self._faulted}
                out[addr] = BoardHealth(addr, age if got else None, status_silent or no_positions, faults)
                if status_silent and addr not in self._reported_silent:
                    self._reported_silent.add(addr)
                    self.stats["status_timeouts"] += 1
                    log.warning("%s: board %d sent no STATUS for %.1f s", self.name, addr, age)
        return out

    def _on_error_frame(self, msg: can.Message) -> None:
        self.stats["error_frames"] += 1
        if msg.arbitration_id & CAN_ERR_BUSOFF:
            self.stats["bus_off"] += 1
            self.fault("CAN bus-off reported by the interface")
        elif msg.arbitration_id & CAN_ERR_RESTARTED:
            log.info("%s: CAN controller restarted after bus-off", self.name)
