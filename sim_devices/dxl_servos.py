"""Emulated chain of XM430-like Dynamixel servos on a pseudo-terminal, speaking Protocol 2.0 exactly.

Each servo owns an XM430-W350 control table (``drivers.dynamixel.control_table``) and drives one joint
of a ``JointPlant``. The chain answers what dynamixel-sdk (or any Protocol 2.0 host) sends on the pty:

* PING (always answered; broadcast ping answered by every servo in id order), READ, WRITE, REG_WRITE /
  ACTION, FACTORY_RESET, REBOOT, CLEAR, SYNC_READ and BULK_READ (one status packet per listed servo, in
  the listed order), SYNC_WRITE and BULK_WRITE (no status). FAST_SYNC_READ / FAST_BULK_READ are not
  implemented (no answer); an unknown instruction to one servo gets an instruction error.
* Status packets carry the error number (data range, data length, data limit = Goal Position outside
  the Min/Max Position Limit, access = read-only or undefined address or EEPROM written while torque
  is on, CRC = a packet to this servo with a bad checksum, instruction) and the alert bit while the
  Hardware Error Status is non-zero (cleared by REBOOT; torque cannot be enabled meanwhile).
* Status Return Level (68) and Return Delay Time (9, units of 2 us) are honoured. Byte stuffing and
  CRC-16/BUYPASS come from ``drivers.dynamixel.protocol``.
* Writing Torque Enable = 1 sets Goal Position to the present position; with torque on, a Goal Position
  write moves the joint at the Profile Velocity (0 = the plant's maximum, capped by Velocity Limit).
  Baud Rate writes are stored; the pty keeps the chain's pacing rate.

Timing: replies are paced on the wall clock at the chain's baud rate when ``pace`` is set (the request
counts as received one wire time after its first byte; each status packet is written whole when its
last byte is due, after the servo's return delay). Motion happens only when the ``Clock`` advances, as
for the Katana emulator (``step_plant=True`` steps a ``ServoBank`` from the clock; otherwise the plant's
owner steps it). Seeded faults: corrupted bytes (both directions), dropped status packets, scheduled
hardware errors.
"""

from __future__ import annotations

import logging
import os
import random
import select
import struct
import threading
import time
import tty
from dataclasses import dataclass

from drivers.base import Clock, ProtocolError
from drivers.dynamixel import control_table as ct
from drivers.dynamixel import protocol as p2
from sim_devices.katana_fw import fault_kwargs
from sim_devices.plant import JointPlant

log = logging.getLogger(__name__)

_CLEAR_MULTI_TURN = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))


@dataclass(frozen=True)
class DxlServoSpec:
    """One servo: its id, the plant joint it drives, and how the horn is mounted on the joint."""

    id: int
    joint: str
    zero_pulse: int = ct.CENTRE_PULSE  # pulse at joint angle 0
    direction: int = 1  # +1: pulses grow with the joint angle
    model_number: int = ct.XM430_W350_MODEL
    firmware_version: int = 46
    return_delay_time: int = 250  # EEPROM default (x 2 us)

    def __post_init__(self) -> None:
        if not 0 <= self.id <= p2.MAX_ID:
            raise ValueError(f"DxlServoSpec.id must be 0..252, got {self.id}")
        if self.direction not in (1, -1):
            raise ValueError(f"DxlServoSpec.direction must be +1 or -1, got {self.direction}")

    def deg_to_pulse(self, deg: float) -> float:
        return self.zero_pulse + self.direction * deg / ct.DEG_PER_PULSE

    def pulse_to_deg(self, pulse: float) -> float:
        return self.direction * (pulse - self.zero_pulse) * ct.DEG_PER_PULSE


def servo_specs_from_config(config, return_delay_time: int = 250) -> list[DxlServoSpec]:
    """Servos matching a driver's ``DynamixelConfig`` (same ids, zero pulses and directions)."""
    return [
        DxlServoSpec(s.id, name, s.zero_pulse, s.direction, return_delay_time=return_delay_time)
        for name, s in config.joints.items()
    ]


@dataclass(frozen=True)
class DxlFaults:
    seed: int = 0
    corrupt_byte_rate: float = 0.0
    drop_status_rate: float = 0.0
    hardware_error_at_s: tuple[tuple[float, int], ...] = ()  # (clock time, servo id): overload error

    def __post_init__(self) -> None:
        for name in ("corrupt_byte_rate", "drop_status_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"DxlFaults.{name} must be within [0, 1], got {v}")

    @classmethod
    def from_dict(cls, table: dict, where: str = "faults.dxl") -> DxlFaults:
        """From a profile table (``[sim.faults.dxl]``); errors name the field."""
        return cls(**fault_kwargs(cls, table, where))


class _Servo:
    def __init__(self, spec: DxlServoSpec, plant: JointPlant, baudrate: int, clock: Clock) -> None:
        self.spec = spec
        self.plant = plant
        self.clock = clock
        self.baud_index = next((k for k, v in ct.BAUD_RATES.items() if v == baudrate), 3)
        self.registered: tuple[int, bytes] | None = None
        self._factory(keep_id=False, keep_baud=False)
        self.table[ct.ADDR_ID] = spec.id
        self.table[ct.ADDR_BAUD_RATE] = self.baud_index
        self.table[ct.ADDR_RETURN_DELAY_TIME] = spec.return_delay_time
        self._reset_ram()

    @property
    def id(self) -> int:
        return self.table[ct.ADDR_ID]

    def _factory(self, keep_id: bool, keep_baud: bool) -> None:
        old = getattr(self, "table", None)
        self.table = ct.default_table(self.spec.model_number, self.spec.firmware_version)
        if old is not None:
            if keep_id:
                self.table[ct.ADDR_ID] = old[ct.ADDR_ID]
            if keep_baud:
                self.table[ct.ADDR_BAUD_RATE] = old[ct.ADDR_BAUD_RATE]

    def _reset_ram(self) -> None:
        fresh = ct.default_table(self.spec.model_number, self.spec.firmware_version)
        for f in ct.XM430_FIELDS:
            if not f.eeprom:
                self.table[f.addr : f.addr + f.size] = fresh[f.addr : f.addr + f.size]
        self.registered = None
        self.plant.stop_joint(self.spec.joint)
        ct.put(self.table, ct.FIELDS_BY_NAME["goal_position"], self._present_pulse())

    def reboot(self) -> None:
        self._reset_ram()

    def factory_reset(self, option: int) -> None:
        self._factory(keep_id=option in (0x01, 0x02), keep_baud=option == 0x02)
        self._reset_ram()

    @property
    def torque_on(self) -> bool:
        return self.table[ct.ADDR_TORQUE_ENABLE] == 1

    @property
    def status_return_level(self) -> int:
        return self.table[ct.ADDR_STATUS_RETURN_LEVEL]

    @property
    def return_delay_s(self) -> float:
        return self.table[ct.ADDR_RETURN_DELAY_TIME] * ct.RETURN_DELAY_UNIT_S

    def error_byte(self, err: int) -> int:
        return err | (p2.ERRBIT_ALERT if self.table[ct.ADDR_HARDWARE_ERROR_STATUS] else 0)

    def set_hardware_error(self, bits: int) -> None:
        self.table[ct.ADDR_HARDWARE_ERROR_STATUS] |= bits
        self.table[ct.ADDR_TORQUE_ENABLE] = 0  # shutdown
        self.plant.stop_joint(self.spec.joint)

    def _present_pulse(self) -> int:
        return round(self.spec.deg_to_pulse(self.plant.joint_position_deg(self.spec.joint)))

    def refresh(self) -> None:
        """Update the read-only state fields from the plant."""
        f = ct.FIELDS_BY_NAME
        j = self.spec.joint
        vel_units = round(self.spec.direction * self.plant.joint_velocity_deg_s(j) / ct.DEG_S_PER_VELOCITY_UNIT)
        moving = self.plant.joint_moving(j)
        ct.put(self.table, f["present_position"], self._present_pulse())
        ct.put(self.table, f["present_velocity"], vel_units)
        ct.put(self.table, f["velocity_trajectory"], vel_units)
        ct.put(self.table, f["position_trajectory"], ct.get(self.table, f["goal_position"]))
        ct.put(self.table, f["moving"], 1 if moving else 0)
        ct.put(self.table, f["moving_status"], 0x02 if moving else 0x01)
        ct.put(self.table, f["realtime_tick"], int(self.clock.now() * 1000.0) % 32768)
        ct.put(self.table, f["present_input_voltage"], 120)
        ct.put(self.table, f["present_temperature"], 36)
        ct.put(self.table, f["present_pwm"], 0)
        ct.put(self.table, f["present_current"], 0)

    def read(self, addr: int, length: int) -> tuple[int, bytes]:
        if length < 1 or addr + length > ct.TABLE_SIZE:
            return p2.ERR_ACCESS, b""
        self.refresh()
        return p2.ERR_NONE, bytes(self.table[addr : addr + length])

    def check_write(self, addr: int, data: bytes) -> int:
        """The error number a write would produce (0 = it may be applied)."""
        end = addr + len(data)
        if not data or end > ct.TABLE_SIZE:
            return p2.ERR_ACCESS
        pos = addr
        while pos < end:
            f = ct.field_at(pos)
            if f is None:
                return p2.ERR_ACCESS
            if pos + f.size > end:
                return p2.ERR_DATA_LENGTH
            if not f.writable or (f.eeprom and self.torque_on):
                return p2.ERR_ACCESS
            v = int.from_bytes(data[pos - addr : pos - addr + f.size], "little", signed=f.signed)
            if not f.lo <= v <= f.hi:
                return p2.ERR_DATA_RANGE
            if f.addr == ct.ADDR_OPERATING_MODE and v not in ct.OPERATING_MODES:
                return p2.ERR_DATA_RANGE
            if f.addr == ct.ADDR_GOAL_POSITION and self.table[ct.ADDR_OPERATING_MODE] == ct.POSITION_MODE:
                lo = ct.get(self.table, ct.FIELDS_BY_NAME["min_position_limit"])
                hi = ct.get(self.table, ct.FIELDS_BY_NAME["max_position_limit"])
                if not lo <= v <= hi:
                    return p2.ERR_DATA_LIMIT
            if f.addr == ct.ADDR_TORQUE_ENABLE and v == 1 and self.table[ct.ADDR_HARDWARE_ERROR_STATUS]:
                return p2.ERR_RESULT_FAIL
            pos += f.size
        return p2.ERR_NONE

    def write(self, addr: int, data: bytes) -> int:
        err = self.check_write(addr, data)
        if err:
            return err
        was_on = self.torque_on
        self.table[addr : addr + len(data)] = data
        end = addr + len(data)
        touched = lambda a: addr <= a < end  # noqa: E731
        if touched(ct.ADDR_TORQUE_ENABLE):
            if self.torque_on and not was_on:
                # hold where the horn is (Goal Position reads the present pulse; no sub-pulse jump)
                ct.put(self.table, ct.FIELDS_BY_NAME["goal_position"], self._present_pulse())
                j = self.spec.joint
                self.plant.set_joint_target_deg(j, self.plant.joint_position_deg(j))
            elif was_on and not self.torque_on:
                self.plant.stop_joint(self.spec.joint)
        if touched(ct.ADDR_GOAL_POSITION) and self.torque_on:
            self._command()
        return p2.ERR_NONE

    def _command(self) -> None:
        f = ct.FIELDS_BY_NAME
        goal = ct.get(self.table, f["goal_position"])
        profile = ct.get(self.table, f["profile_velocity"])
        vlimit = ct.get(self.table, f["velocity_limit"])
        units = min(profile, vlimit) if profile > 0 else vlimit
        speed = ct.velocity_units_to_deg_s(units) if units > 0 else None
        self.plant.set_joint_target_deg(self.spec.joint, self.spec.pulse_to_deg(goal), speed)


class DxlServoChain:
    """A chain of emulated servos on one pty. ``start()`` opens it; ``port`` is the path to open."""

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
        self.faults = faults or DxlFaults()
        self.baudrate = baudrate
        self.pace = pace
        self._plant = plant
        self._clock = clock
        self._step_plant = step_plant
        self._rng = random.Random(self.faults.seed)
        self._lock = threading.RLock()
        self._byte_time_s = 10.0 / baudrate
        self._servos = [_Servo(s, plant, baudrate, clock) for s in servos]
        self._hw_errors = sorted(self.faults.hardware_error_at_s)
        self._silent: set[int] = set()
        self._last_t = clock.now()
        self.counters: dict[str, int] = {
            "packets": 0, "status_sent": 0, "crc_errors": 0, "corrupted_bytes": 0, "dropped_status": 0,
            "hardware_errors": 0,
        }
        self._master: int | None = None
        self._slave: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._busy = False  # the service thread holds unhandled bytes
        self._has_listener = hasattr(clock, "add_listener")
        if self._has_listener:
            clock.add_listener(self._on_tick)

    # ------------------------------------------------------------ lifecycle

    @property
    def port(self) -> str:
        if self._slave is None:
            raise RuntimeError("DxlServoChain not started")
        return os.ttyname(self._slave)

    def start(self) -> DxlServoChain:
        if self._thread is None:
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            self._thread = threading.Thread(target=self._serve, name="dxl-chain", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    def __enter__(self) -> DxlServoChain:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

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

    def inject_hardware_error(self, dxl_id: int, bits: int = ct.HW_OVERLOAD) -> None:
        with self._lock:
            self._servo(dxl_id).set_hardware_error(bits)
            self.counters["hardware_errors"] += 1

    def _servo(self, dxl_id: int) -> _Servo:
        for s in self._servos:
            if s.id == dxl_id:
                return s
        raise KeyError(f"no servo with id {dxl_id}")

    def _find(self, dxl_id: int) -> _Servo | None:
        for s in self._servos:
            if s.id == dxl_id and s.id not in self._silent:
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
        if master is None or self._thread is None:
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
        dt = t - self._last_t
        if dt > 0:
            self._last_t = t
            if self._step_plant and hasattr(self._plant, "step"):
                self._plant.step(dt)
        while self._hw_errors and t >= self._hw_errors[0][0]:
            _, dxl_id = self._hw_errors.pop(0)
            s = self._find(dxl_id)
            if s is not None:
                s.set_hardware_error(ct.HW_OVERLOAD)
                self.counters["hardware_errors"] += 1

    # ------------------------------------------------------------ instructions

    def process(self, pkt: p2.InstructionPacket) -> list[tuple[_Servo, p2.StatusPacket]]:
        """The status packets (in wire order) that answer one instruction; applies its effects."""
        with self._lock:
            self._update(self._clock.now())
            return self._process(pkt)

    def _targets(self, dxl_id: int) -> list[_Servo]:
        if dxl_id == p2.BROADCAST_ID:
            return sorted((s for s in self._servos if s.id not in self._silent), key=lambda s: s.id)
        s = self._find(dxl_id)
        return [s] if s is not None else []

    @staticmethod
    def _status(s: _Servo, err: int, params: bytes = b"") -> tuple[_Servo, p2.StatusPacket]:
        return s, p2.StatusPacket(s.id, s.error_byte(err), params)

    def _process(self, pkt: p2.InstructionPacket) -> list[tuple[_Servo, p2.StatusPacket]]:
        inst, prm, bcast = pkt.instruction, pkt.params, pkt.id == p2.BROADCAST_ID
        out: list[tuple[_Servo, p2.StatusPacket]] = []
        if inst == p2.INST_PING:
            for s in self._targets(pkt.id):
                out.append(self._status(s, 0, struct.pack("<HB", s.spec.model_number, s.spec.firmware_version)))
            return out
        if inst in (p2.INST_SYNC_READ, p2.INST_SYNC_WRITE, p2.INST_BULK_READ, p2.INST_BULK_WRITE):
            if bcast:
                return self._group(inst, prm)
            return [self._status(s, p2.ERR_INSTRUCTION) for s in self._targets(pkt.id)]
        targets = self._targets(pkt.id)
        for s in targets:
            level_before = s.status_return_level  # a write of the level itself answers at the old level
            reply = self._single(s, inst, prm)
            if reply is None or bcast:
                continue
            err, params, level = reply
            if level_before >= level:
                out.append(self._status(s, err, params))
        # REBOOT / FACTORY_RESET take effect after the status packet has been built
        if inst == p2.INST_REBOOT:
            for s in targets:
                s.reboot()
        elif inst == p2.INST_FACTORY_RESET and prm and prm[0] in (0x01, 0x02, 0xFF):
            for s in targets:
                if not s.torque_on:
                    s.factory_reset(prm[0])
        return out

    def _single(self, s: _Servo, inst: int, prm: bytes) -> tuple[int, bytes, int] | None:
        """(error, params, minimum status return level) of one servo's answer."""
        if inst == p2.INST_READ:
            if len(prm) != 4:
                return p2.ERR_DATA_LENGTH, b"", 1
            addr, length = struct.unpack("<HH", prm)
            err, data = s.read(addr, length)
            return err, data, 1
        if inst == p2.INST_WRITE:
            if len(prm) < 3:
                return p2.ERR_DATA_LENGTH, b"", 2
            return s.write(prm[0] | prm[1] << 8, prm[2:]), b"", 2
        if inst == p2.INST_REG_WRITE:
            if len(prm) < 3:
                return p2.ERR_DATA_LENGTH, b"", 2
            addr = prm[0] | prm[1] << 8
            err = s.check_write(addr, prm[2:])
            if not err:
                s.registered = (addr, prm[2:])
                s.table[69] = 1
            return err, b"", 2
        if inst == p2.INST_ACTION:
            if s.registered is None:
                return p2.ERR_RESULT_FAIL, b"", 2
            addr, data = s.registered
            s.registered = None
            s.table[69] = 0
            return s.write(addr, data), b"", 2
        if inst == p2.INST_REBOOT:
            return p2.ERR_NONE, b"", 2
        if inst == p2.INST_FACTORY_RESET:
            if len(prm) != 1 or prm[0] not in (0x01, 0x02, 0xFF):
                return p2.ERR_DATA_RANGE, b"", 2
            return (p2.ERR_ACCESS if s.torque_on else p2.ERR_NONE), b"", 2
        if inst == p2.INST_CLEAR:
            return (p2.ERR_NONE if prm == _CLEAR_MULTI_TURN else p2.ERR_DATA_RANGE), b"", 2
        return p2.ERR_INSTRUCTION, b"", 2

    def _group(self, inst: int, prm: bytes) -> list[tuple[_Servo, p2.StatusPacket]]:
        out: list[tuple[_Servo, p2.StatusPacket]] = []
        if inst in (p2.INST_SYNC_READ, p2.INST_SYNC_WRITE):
            if len(prm) < 4:
                return out
            addr, length = struct.unpack("<HH", prm[:4])
            rest = prm[4:]
            if inst == p2.INST_SYNC_READ:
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
        if inst == p2.INST_BULK_READ:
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

    # ------------------------------------------------------------ the wire

    def _corrupt(self, data: bytes) -> bytes:
        rate = self.faults.corrupt_byte_rate
        if rate <= 0:
            return data
        out = bytearray(data)
        for k in range(len(out)):
            if self._rng.random() < rate:
                out[k] ^= 1 << self._rng.randrange(8)
                self.counters["corrupted_bytes"] += 1
        return bytes(out)

    def _serve(self) -> None:
        buf = bytearray()
        first_t = last_t = 0.0
        master = self._master
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([master], [], [], 0.01)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if ready:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    time.sleep(0.01)
                    continue
                if not buf:
                    first_t = now
                self._busy = True
                buf += self._corrupt(data)
                last_t = now
            elif buf and now - last_t > 0.05:
                buf.clear()  # a partial packet that will never complete
            if not ready and not self._has_listener:
                with self._lock:
                    self._update(self._clock.now())
            while buf:
                frame, drop = p2.find_packet(buf)
                if frame is None:
                    if drop:
                        del buf[:drop]
                    break
                del buf[:drop]
                self._handle_frame(frame, first_t)
                first_t = time.monotonic()
            self._busy = bool(buf)

    def _handle_frame(self, frame: bytes, first_t: float) -> None:
        self.counters["packets"] += 1
        req_end = first_t + len(frame) * self._byte_time_s
        try:
            pkt = p2.decode_instruction(frame)
        except ProtocolError as exc:
            if "CRC" not in str(exc):
                return
            self.counters["crc_errors"] += 1
            with self._lock:
                s = self._find(frame[4])
                if s is None:
                    return
                replies = [self._status(s, p2.ERR_CRC)]
        else:
            replies = self.process(pkt)
        if self.pace:
            _sleep_until(req_end)
        t = time.monotonic()
        for s, status in replies:
            if self.faults.drop_status_rate > 0 and self._rng.random() < self.faults.drop_status_rate:
                self.counters["dropped_status"] += 1
                continue
            wire = self._corrupt(p2.encode_status(status))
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
