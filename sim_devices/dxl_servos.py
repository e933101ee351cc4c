"""Emulated chain of XM430-like Dynamixel servos on a pseudo-terminal, speaking Protocol 2.0 exactly.

More in ``docs/modules.md`` (section ``sim_devices.dxl_servos``).
"""

from __future__ import annotations

import logging
import os
import select
import struct
import time
from dataclasses import dataclass
from typing import ClassVar

from drivers.base import Clock, ProtocolError
from sim_devices import dxl_wire as dw
from sim_devices import xm430 as x
from sim_devices.dxl_servo import A_REGISTERED, DxlServoSpec, Servo
from sim_devices.fault_table import FaultTable
from sim_devices.plant import JointPlant
from sim_devices.pty_device import PtyDevice

log = logging.getLogger(__name__)

_CLEAR_MULTI_TURN = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))


@dataclass(frozen=True)
class DxlFaults(FaultTable):
    """Seeded faults of the servo bus."""

    RATES: ClassVar[tuple[str, ...]] = ("corrupt_byte_rate", "drop_status_rate")
    TABLE: ClassVar[str] = "faults.dxl"

    seed: int = 0
    corrupt_byte_rate: float = 0.0
    drop_status_rate: float = 0.0
    hardware_error_at_s: tuple[tuple[float, int], ...] = ()  # (clock time, servo id): overload error


class DxlServoChain(PtyDevice):
    """A chain of emulated servos on one pty. ``start()`` opens it; ``port`` is the path to open."""

    thread_name = "dxl-chain"

    def __init__(
        self,
        plant: JointPlant,
        clock: Clock,
        servos: list[DxlServoSpec] | tuple[DxlServoSpec, ...],
        *,
        baudrate: int = 1_000_000,
        pace: bool = True,
        faults: DxlFaults | None = None,
        step_plant: bool = False,
    ) -> None:
        ids = [s.id for s in servos]
        if len(set(ids)) != len(ids):
            raise ValueError(f"DxlServoChain: duplicate servo ids in {ids}")
        names = set(plant.joint_names())
        for s in servos:
            if s.joint not in names:
                raise ValueError(f"DxlServoChain: servo {s.id} drives '{s.joint}', which the plant does not have")
        super().__init__(plant, clock, faults or DxlFaults(), baudrate, step_plant)
        self.baudrate = baudrate
        self.pace = pace
        self._servos = [Servo(s, plant, baudrate, clock) for s in servos]
        self._hw_errors = sorted(self.faults.hardware_error_at_s)
        self._silent: set[int] = set()
        self._last_t = clock.now()
        self.counters: dict[str, int] = {
            "packets": 0, "status_sent": 0, "crc_errors": 0, "corrupted_bytes": 0, "dropped_status": 0,
            "hardware_errors": 0,
        }
        self._listen()

    # ------------------------------------------------------------ inspection and faults

    def servo_ids(self) -> tuple[int, ...]:
        with self._lock:
            return tuple(s.id for s in self._servos)

    def read_table(self, dxl_id: int, addr: int, size: int) -> int:
        """A control-table value as the servo holds it (little-endian, unsigned)."""
        with self._lock:
            s = self._servo(dxl_id)
            s.refresh()
            return int.from_bytes(s.table[addr : addr + size], "little")

    def set_silent(self, dxl_id: int, silent: bool = True) -> None:
        """A servo that neither hears nor answers (a broken cable to it), until ``silent=False``."""
        with self._lock:
            s = self._servo(dxl_id)
            if silent:
                self._silent.add(s.id)
            else:
                self._silent.discard(s.id)

    def inject_hardware_error(self, dxl_id: int, bits: int = x.HW_OVERLOAD) -> None:
        with self._lock:
            self._servo(dxl_id).set_hardware_error(bits)
            self.counters["hardware_errors"] += 1

    def _servo(self, dxl_id: int) -> Servo:
        for s in self._servos:
            if s.id == dxl_id:
                return s
        raise KeyError(f"no servo with id {dxl_id}")

    def _find(self, dxl_id: int) -> Servo | None:
        for s in self._servos:
            if s.id == dxl_id and s.id not in self._silent and not s.booting:
                return s
        return None

    # ------------------------------------------------------------ clock

    def _on_tick(self, t: float) -> None:
        if self._closed:
            return
        self._settle_input()
        with self._lock:
            self._update(t)

    def _settle_input(self, max_wait_s: float = 0.02) -> None:
        """Let the service thread handle every byte the host has written before time moves on.

        Writes without a status packet (SYNC_WRITE, broadcasts) would otherwise race with a lockstep
        clock: the host writes, advances the clock, and the servo would act one tick late or early.
        """
        master = self._master
        if master is None or not self._service.started:
            return
        deadline = time.monotonic() + max_wait_s
        while time.monotonic() < deadline:
            try:
                pending, _, _ = select.select([master], [], [], 0)
            except (OSError, ValueError):
                return
            if not pending and not self._busy:
                return
            time.sleep(0.0001)

    def _update(self, t: float) -> None:
        dt = self._advance_plant(t)
        if dt > 0:
            for s in self._servos:
                s.physics(dt)
        while self._hw_errors and t >= self._hw_errors[0][0]:
            _, dxl_id = self._hw_errors.pop(0)
            s = self._find(dxl_id)
            if s is not None:
                s.set_hardware_error(x.HW_OVERLOAD)
                self.counters["hardware_errors"] += 1

    # ------------------------------------------------------------ instructions

    def process(self, pkt: dw.Instruction) -> list[tuple[Servo, dw.Status]]:
        """The status packets (in wire order) that answer one instruction; applies its effects."""
        with self._lock:
            self._update(self._clock.now())
            return self._process(pkt)

    def _targets(self, dxl_id: int) -> list[Servo]:
        if dxl_id == dw.BROADCAST:
            return sorted((s for s in self._servos if s.id not in self._silent and not s.booting), key=lambda s: s.id)
        s = self._find(dxl_id)
        return [s] if s is not None else []

    @staticmethod
    def _status(s: Servo, err: int, params: bytes = b"") -> tuple[Servo, dw.Status]:
        return s, dw.Status(s.id, s.error_byte(err), params)

    def _process(self, pkt: dw.Instruction) -> list[tuple[Servo, dw.Status]]:
        inst, prm, bcast = pkt.code, pkt.params, pkt.dxl_id == dw.BROADCAST
        out: list[tuple[Servo, dw.Status]] = []
        if inst == dw.PING:
            for s in self._targets(pkt.dxl_id):
                out.append(self._status(s, 0, struct.pack("<HB", s.spec.model_number, s.spec.firmware_version)))
            return out
        if inst in (dw.SYNC_READ, dw.SYNC_WRITE, dw.BULK_READ, dw.BULK_WRITE, dw.FAST_SYNC_READ):
            if bcast:
                return self._group(inst, prm)
            return [self._status(s, dw.BAD_INSTRUCTION) for s in self._targets(pkt.dxl_id)]
        targets = self._targets(pkt.dxl_id)
        for s in targets:
            level_before = s.status_return_level  # a write of the level itself answers at the old level
            reply = self._single(s, inst, prm)
            if reply is None or bcast:
                continue
            err, params, level = reply
            if level_before >= level:
                out.append(self._status(s, err, params))
        # REBOOT / FACTORY_RESET take effect after the status packet has been built
        if inst == dw.REBOOT:
            for s in targets:
                s.reboot()
        elif inst == dw.FACTORY_RESET and prm and prm[0] in (0x01, 0x02, 0xFF):
            for s in targets:
                if not s.torque_on:
                    s.factory_reset(prm[0])
        return out

    def _single(self, s: Servo, inst: int, prm: bytes) -> tuple[int, bytes, int] | None:
        """(error, params, minimum status return level) of one servo's answer."""
        if inst == dw.READ:
            if len(prm) != 4:
                return dw.DATA_LENGTH, b"", 1
            addr, length = struct.unpack("<HH", prm)
            err, data = s.read(addr, length)
            return err, data, 1
        if inst == dw.WRITE:
            if len(prm) < 3:
                return dw.DATA_LENGTH, b"", 2
            return s.write(prm[0] | prm[1] << 8, prm[2:]), b"", 2
        if inst == dw.REG_WRITE:
            if len(prm) < 3:
                return dw.DATA_LENGTH, b"", 2
            addr = prm[0] | prm[1] << 8
            err = s.check_write(addr, prm[2:])
            if not err:
                s.registered = (addr, prm[2:])
                s.table[A_REGISTERED] = 1
            return err, b"", 2
        if inst == dw.ACTION:
            if s.registered is None:
                return dw.RESULT_FAIL, b"", 2
            addr, data = s.registered
            s.registered = None
            s.table[A_REGISTERED] = 0
            return s.write(addr, data), b"", 2
        if inst == dw.REBOOT:
            return 0, b"", 2
        if inst == dw.FACTORY_RESET:
            if len(prm) != 1 or prm[0] not in (0x01, 0x02, 0xFF):
                return dw.DATA_RANGE, b"", 2
            return (dw.ACCESS if s.torque_on else 0), b"", 2
        if inst == dw.CLEAR:
            return (0 if prm == _CLEAR_MULTI_TURN else dw.DATA_RANGE), b"", 2
        return dw.BAD_INSTRUCTION, b"", 2

    def _group(self, inst: int, prm: bytes) -> list[tuple[Servo, dw.Status]]:
        out: list[tuple[Servo, dw.Status]] = []
        if inst == dw.FAST_SYNC_READ:
            return self._fast_sync_read(prm)
        if inst in (dw.SYNC_READ, dw.SYNC_WRITE):
            if len(prm) < 4:
                return out
            addr, length = struct.unpack("<HH", prm[:4])
            rest = prm[4:]
            if inst == dw.SYNC_READ:
                for dxl_id in rest:
                    s = self._find(dxl_id)
                    if s is not None and s.status_return_level >= 1:
                        err, data = s.read(addr, length)
                        out.append(self._status(s, err, data))
                return out
            block = 1 + length
            if length < 1 or len(rest) % block:
                return out  # malformed: a broadcast gets no answer, nothing is applied
            for k in range(0, len(rest), block):
                s = self._find(rest[k])
                if s is not None:
                    s.write(addr, rest[k + 1 : k + block])
            return out
        if inst == dw.BULK_READ:
            if len(prm) % 5:
                return out
            for k in range(0, len(prm), 5):
                dxl_id, addr, length = prm[k], prm[k + 1] | prm[k + 2] << 8, prm[k + 3] | prm[k + 4] << 8
                s = self._find(dxl_id)
                if s is not None and s.status_return_level >= 1:
                    err, data = s.read(addr, length)
                    out.append(self._status(s, err, data))
            return out
        # BULK_WRITE: [id, addr(2), len(2), data(len)]...
        k = 0
        writes = []
        while k < len(prm):
            if k + 5 > len(prm):
                return out
            dxl_id, addr, length = prm[k], prm[k + 1] | prm[k + 2] << 8, prm[k + 3] | prm[k + 4] << 8
            if k + 5 + length > len(prm):
                return out
            writes.append((dxl_id, addr, prm[k + 5 : k + 5 + length]))
            k += 5 + length
        for dxl_id, addr, data in writes:
            s = self._find(dxl_id)
            if s is not None:
                s.write(addr, data)
        return out

    def _fast_sync_read(self, prm: bytes) -> list[tuple[Servo, dw.Status]]:
        """FAST_SYNC_READ: one status packet (id 0xFE) carrying [ERR, ID, data, CRC] per listed servo."""
        if len(prm) < 5:
            return []
        addr, length = struct.unpack("<HH", prm[:4])
        parts = []
        for dxl_id in prm[4:]:
            s = self._find(dxl_id)
            if s is None or s.status_return_level < 1:
                continue
            err, data = s.read(addr, length)
            if err:
                continue  # a servo that cannot supply the block leaves its slot out
            parts.append((s, s.error_byte(err), data))
        if not parts or 10 + len(parts) * (length + 4) > dw.LONGEST_PACKET:
            return []
        return [(parts[0][0], dw.Status(dw.BROADCAST, parts[0][1], b"",
                                        dw.fast_status_packet([(s.id, e, d) for s, e, d in parts])))]

    def apply_load(self, dxl_id: int, stall_fraction: float) -> None:
        """An external load on a servo's horn, as a fraction of its stall torque (a pushed head)."""
        with self._lock:
            self._servo(dxl_id).external_load = max(-1.0, min(1.0, float(stall_fraction)))

    def temperature_c(self, dxl_id: int) -> float:
        with self._lock:
            return self._servo(dxl_id).temperature_c

    # ------------------------------------------------------------ the wire

    def _answer_frames(self, buf: bytearray, first_t: float) -> float:
        while buf:
            frame, drop = dw.next_packet(buf)
            if frame is None:
                if drop:
                    del buf[:drop]
                break
            del buf[:drop]
            self._handle_frame(frame, first_t)
            first_t = time.monotonic()
        return first_t

    def _handle_frame(self, frame: bytes, first_t: float) -> None:
        self.counters["packets"] += 1
        req_end = first_t + len(frame) * self._byte_time_s
        try:
            pkt = dw.parse_instruction(frame)
        except ProtocolError as exc:
            if "CRC" not in str(exc):
                return
            self.counters["crc_errors"] += 1
            with self._lock:
                s = self._find(frame[4])
                if s is None:
                    return
                replies = [self._status(s, dw.CRC_ERROR)]
        else:
            replies = self.process(pkt)
        if self.pace:
            _sleep_until(req_end)
        t = time.monotonic()
        for s, status in replies:
            if self.faults.drop_status_rate > 0 and self._rng.random() < self.faults.drop_status_rate:
                self.counters["dropped_status"] += 1
                continue
            wire = self._corrupt(status.wire())
            if self.pace:
                t += s.return_delay_s + len(wire) * self._byte_time_s
                _sleep_until(t)
            try:
                os.write(self._master, wire)
            except (OSError, TypeError):
                return
            self.counters["status_sent"] += 1


def _sleep_until(t_wall: float) -> None:
    # wire time of the bytes: the device's physics, on the wall clock, in the emulator thread only
    d = t_wall - time.monotonic()
    if d > 0:
        time.sleep(d)
