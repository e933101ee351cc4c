"""Emulated chain of XM430-like Dynamixel servos on a pseudo-terminal, speaking Protocol 2.0 exactly.

More in ``docs/modules.md`` (section ``sim_devices.dxl_servos``).
"""

from __future__ import annotations

import logging
import math
import os
import select
import struct
import time
from dataclasses import dataclass
from typing import ClassVar

from drivers.base import Clock, ProtocolError
from sim_devices import dxl_wire as dw
from sim_devices import xm430 as x
from sim_devices.fault_table import FaultTable
from sim_devices.plant import JointPlant
from sim_devices.pty_device import PtyDevice

log = logging.getLogger(__name__)

_CLEAR_MULTI_TURN = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))


@dataclass(frozen=True)
class DxlServoSpec:
    """One servo: its id, the plant joint it drives, and how the horn is mounted on the joint."""

    id: int
    joint: str
    zero_pulse: int = x.CENTRE_PULSE  # pulse at joint angle 0
    direction: int = 1  # +1: pulses grow with the joint angle
    model_number: int = x.MODEL_XM430_W350
    firmware_version: int = 46
    return_delay_time: int = 250  # EEPROM default (x 2 us)

    def __post_init__(self) -> None:
        if not 0 <= self.id <= dw.LAST_ID:
            raise ValueError(f"DxlServoSpec.id must be 0..252, got {self.id}")
        if self.direction not in (1, -1):
            raise ValueError(f"DxlServoSpec.direction must be +1 or -1, got {self.direction}")

    def deg_to_pulse(self, deg: float) -> float:
        return self.zero_pulse + self.direction * deg / x.DEG_PER_PULSE

    def pulse_to_deg(self, pulse: float) -> float:
        return self.direction * (pulse - self.zero_pulse) * x.DEG_PER_PULSE


def servo_specs_from_config(config, return_delay_time: int = 250) -> list[DxlServoSpec]:
    """Servos matching a driver's ``DynamixelConfig`` (same ids, zero pulses and directions)."""
    return [
        DxlServoSpec(s.id, name, s.zero_pulse, s.direction, return_delay_time=return_delay_time)
        for name, s in config.joints.items()
    ]


@dataclass(frozen=True)
class DxlFaults(FaultTable):
    """Seeded faults of the servo bus."""

    RATES: ClassVar[tuple[str, ...]] = ("corrupt_byte_rate", "drop_status_rate")
    TABLE: ClassVar[str] = "faults.dxl"

    seed: int = 0
    corrupt_byte_rate: float = 0.0
    drop_status_rate: float = 0.0
    hardware_error_at_s: tuple[tuple[float, int], ...] = ()  # (clock time, servo id): overload error


REBOOT_TIME_S = 0.35  # a rebooting servo is deaf this long (wall clock: the servo's boot, not the world)
AMBIENT_C = 30.0
THERMAL_TAU_S = 150.0  # winding-to-case time constant
HEAT_C_PER_A2 = 35.0  # steady-state temperature rise per A^2 of motor current
STALL_CURRENT_A = 2.3  # at 12 V
IDLE_CURRENT_A = 0.05
SUPPLY_V = 12.0
SUPPLY_OHM = 0.25  # cable and supply resistance: the input voltage sags under load
A_ID, A_BAUD, A_DELAY, A_MODE = 7, 8, 9, 11
A_TORQUE, A_SRL, A_REGISTERED, A_HW_ERROR = 64, 68, 69, 70
A_GOAL_VELOCITY, A_GOAL_POSITION = 104, 116
INDIRECT_DATA_1, INDIRECT_DATA_28_END, INDIRECT_DATA_29 = 224, 252, 634
LIVE_START, LIVE_END = 120, 147  # Realtime Tick .. Present Temperature: computed on every read


class _Servo:
    def __init__(self, spec: DxlServoSpec, plant: JointPlant, baudrate: int, clock: Clock) -> None:
        self.spec = spec
        self.plant = plant
        self.clock = clock
        self.baud_index = next((k for k, v in x.BAUD_RATES.items() if v == baudrate), 3)
        self.registered: tuple[int, bytes] | None = None
        self.temperature_c = AMBIENT_C
        self.current_a = 0.0
        self.external_load = 0.0  # fraction of stall torque a load puts on the horn
        self.booting_until = 0.0  # wall clock
        self._factory(keep_id=False, keep_baud=False)
        self.table[A_ID] = spec.id
        self.table[A_BAUD] = self.baud_index
        self.table[A_DELAY] = spec.return_delay_time
        self._reset_ram()

    @property
    def id(self) -> int:
        return self.table[A_ID]

    def _factory(self, keep_id: bool, keep_baud: bool) -> None:
        old = getattr(self, "table", None)
        self.table = x.fresh_table(self.spec.model_number, self.spec.firmware_version)
        if old is not None:
            if keep_id:
                self.table[A_ID] = old[A_ID]
            if keep_baud:
                self.table[A_BAUD] = old[A_BAUD]

    def _reset_ram(self) -> None:
        fresh = x.fresh_table(self.spec.model_number, self.spec.firmware_version)
        for e in x.ENTRIES:
            if not e.eeprom:
                self.table[e.addr : e.addr + e.size] = fresh[e.addr : e.addr + e.size]
        self.registered = None
        self.plant.stop_joint(self.spec.joint)
        x.store(self.table, x.BY_NAME["goal_position"], self._present_pulse())

    def reboot(self) -> None:
        self._reset_ram()
        self.booting_until = time.monotonic() + REBOOT_TIME_S

    @property
    def booting(self) -> bool:
        return time.monotonic() < self.booting_until

    def factory_reset(self, option: int) -> None:
        self._factory(keep_id=option in (0x01, 0x02), keep_baud=option == 0x02)
        self._reset_ram()

    @property
    def torque_on(self) -> bool:
        return self.table[A_TORQUE] == 1

    @property
    def status_return_level(self) -> int:
        return self.table[A_SRL]

    @property
    def return_delay_s(self) -> float:
        return self.table[A_DELAY] * x.RETURN_DELAY_UNIT_S

    def error_byte(self, err: int) -> int:
        return err | (dw.ALERT if self.table[A_HW_ERROR] else 0)

    def set_hardware_error(self, bits: int) -> None:
        self.table[A_HW_ERROR] |= bits
        if self.table[x.BY_NAME["shutdown"].addr] & bits:
            self.table[A_TORQUE] = 0  # shutdown
            self.plant.stop_joint(self.spec.joint)

    def _present_pulse(self) -> int:
        return round(self.spec.deg_to_pulse(self.plant.joint_position_deg(self.spec.joint)))

    def _pwm(self) -> float:
        """Present PWM (units of 0.113 %): the position loop's P term on the position error, plus what an
        external load needs, clipped at the PWM limit."""
        if not self.torque_on:
            return 0.0
        limit = x.load(self.table, x.BY_NAME["pwm_limit"])
        pwm = self.external_load * 885.0
        if self.table[A_MODE] != x.VELOCITY_MODE:
            err = x.load(self.table, x.BY_NAME["goal_position"]) - self._present_pulse()
            pwm += x.load(self.table, x.BY_NAME["position_p_gain"]) / 128.0 * err
        elif x.load(self.table, x.BY_NAME["goal_velocity"]) and not self.plant.joint_moving(self.spec.joint):
            pwm += math.copysign(limit, x.load(self.table, x.BY_NAME["goal_velocity"]))  # stalled at the stop
        return max(-limit, min(limit, pwm))

    def physics(self, dt_s: float) -> None:
        """Motor current, input voltage and winding temperature over ``dt_s``; overheating trips."""
        pwm = self._pwm()
        amps = (IDLE_CURRENT_A if self.torque_on else 0.0) + STALL_CURRENT_A * abs(pwm) / 885.0
        cap = x.load(self.table, x.BY_NAME["current_limit"]) * x.MA_PER_CURRENT_UNIT / 1000.0
        self.current_a = math.copysign(min(amps, cap), pwm if pwm else 1.0)
        t_eq = AMBIENT_C + HEAT_C_PER_A2 * self.current_a**2
        self.temperature_c = t_eq + (self.temperature_c - t_eq) * math.exp(-dt_s / THERMAL_TAU_S)
        if self.temperature_c >= self.table[x.BY_NAME["temperature_limit"].addr]:
            if not self.table[A_HW_ERROR] & x.HW_OVERHEATING:
                log.info("dxl servo %d overheated (%.1f C)", self.id, self.temperature_c)
            self.set_hardware_error(x.HW_OVERHEATING)

    def refresh(self) -> None:
        """Update the read-only state fields from the plant and the electrical state."""
        e = x.BY_NAME
        j = self.spec.joint
        vel_units = round(self.spec.direction * self.plant.joint_velocity_deg_s(j) / x.DEG_S_PER_VELOCITY_UNIT)
        moving = self.plant.joint_moving(j)
        x.store(self.table, e["present_position"], self._present_pulse())
        x.store(self.table, e["present_velocity"], vel_units)
        x.store(self.table, e["velocity_trajectory"], vel_units)
        x.store(self.table, e["position_trajectory"], x.load(self.table, e["goal_position"]))
        x.store(self.table, e["moving"], 1 if moving else 0)
        x.store(self.table, e["moving_status"], 0x02 if moving else 0x01)
        x.store(self.table, e["realtime_tick"], int(self.clock.now() * 1000.0) % 32768)
        volts = SUPPLY_V - SUPPLY_OHM * abs(self.current_a)
        x.store(self.table, e["present_input_voltage"], round(volts * 10.0))
        x.store(self.table, e["present_temperature"], min(255, round(self.temperature_c)))
        x.store(self.table, e["present_pwm"], round(self._pwm()) if self.torque_on else 0)
        x.store(self.table, e["present_current"], round(self.current_a * 1000.0 / x.MA_PER_CURRENT_UNIT))

    def _resolve(self, addr: int) -> int:
        """The address an access to ``addr`` reaches (Indirect Data n reaches Indirect Address n)."""
        a = x.INDIRECT_DATA.get(addr)
        return addr if a is None else self.table[a] | self.table[a + 1] << 8

    def read(self, addr: int, length: int) -> tuple[int, bytes]:
        if length < 1 or addr + length > x.SIZE:
            return dw.ACCESS, b""
        end = addr + length
        if end <= INDIRECT_DATA_1 or INDIRECT_DATA_28_END <= addr and end <= INDIRECT_DATA_29:
            if addr < LIVE_END and end > LIVE_START:
                self.refresh()  # the block holds state the servo computes
            return 0, bytes(self.table[addr:end])  # no indirect data in the block
        self.refresh()
        return 0, bytes(self.table[self._resolve(a)] for a in range(addr, end))

    def check_write(self, addr: int, data: bytes) -> int:
        """The error number a write would produce (0 = it may be applied)."""
        end = addr + len(data)
        if not data or end > x.SIZE:
            return dw.ACCESS
        for target, chunk in self._targets(addr, data):
            err = self._check_direct(target, chunk)
            if err:
                return err
        return 0

    def _targets(self, addr: int, data: bytes) -> list[tuple[int, bytes]]:
        """The direct writes a write at ``addr`` amounts to (indirect data bytes go to their targets)."""
        if not any(a in x.INDIRECT_DATA for a in range(addr, addr + len(data))):
            return [(addr, bytes(data))]
        out: list[tuple[int, bytearray]] = []
        for k, a in enumerate(range(addr, addr + len(data))):
            t = self._resolve(a)
            if out and out[-1][0] + len(out[-1][1]) == t:
                out[-1][1].append(data[k])
            else:
                out.append((t, bytearray((data[k],))))
        return [(t, bytes(b)) for t, b in out]

    def _check_direct(self, addr: int, data: bytes) -> int:
        end = addr + len(data)
        pos = addr
        while pos < end:
            e = x.BY_ADDR.get(pos)
            if e is None or not e.writable or (e.eeprom and self.torque_on):
                return dw.ACCESS
            if pos + e.size > end:
                return dw.DATA_LENGTH
            v = int.from_bytes(data[pos - addr : pos - addr + e.size], "little", signed=e.signed)
            if not e.lo <= v <= e.hi:
                return dw.DATA_RANGE
            if e.addr == A_MODE and v not in x.OPERATING_MODES:
                return dw.DATA_RANGE
            if e.addr == A_GOAL_POSITION and self.table[A_MODE] == x.POSITION_MODE:
                lo = x.load(self.table, x.BY_NAME["min_position_limit"])
                hi = x.load(self.table, x.BY_NAME["max_position_limit"])
                if not lo <= v <= hi:
                    return dw.DATA_LIMIT
            if e.addr == A_GOAL_VELOCITY and abs(v) > x.load(self.table, x.BY_NAME["velocity_limit"]):
                return dw.DATA_LIMIT
            if e.addr == A_TORQUE and v == 1 and self.table[A_HW_ERROR]:
                return dw.RESULT_FAIL
            pos += e.size
        return 0

    def write(self, addr: int, data: bytes) -> int:
        err = self.check_write(addr, data)
        if err:
            return err
        for target, chunk in self._targets(addr, data):
            self._apply(target, chunk)
        return 0

    def _apply(self, addr: int, data: bytes) -> None:
        was_on = self.torque_on
        self.table[addr : addr + len(data)] = data
        end = addr + len(data)
        touched = lambda a: addr <= a < end  # noqa: E731
        if touched(A_TORQUE):
            if self.torque_on and not was_on:
                # hold where the horn is (Goal Position reads the present pulse; no sub-pulse jump)
                x.store(self.table, x.BY_NAME["goal_position"], self._present_pulse())
                j = self.spec.joint
                self.plant.set_joint_target_deg(j, self.plant.joint_position_deg(j))
                if self.table[A_MODE] == x.VELOCITY_MODE:
                    self._command_velocity()
            elif was_on and not self.torque_on:
                self.plant.stop_joint(self.spec.joint)
        if not self.torque_on:
            return
        if self.table[A_MODE] == x.VELOCITY_MODE:
            if touched(A_GOAL_VELOCITY):
                self._command_velocity()
        elif touched(A_GOAL_POSITION):
            self._command()

    def _command(self) -> None:
        e = x.BY_NAME
        goal = x.load(self.table, e["goal_position"])
        profile = x.load(self.table, e["profile_velocity"])
        vlimit = x.load(self.table, e["velocity_limit"])
        units = min(profile, vlimit) if profile > 0 else vlimit
        speed = units * x.DEG_S_PER_VELOCITY_UNIT if units > 0 else None
        self.plant.set_joint_target_deg(self.spec.joint, self.spec.pulse_to_deg(goal), speed)

    def _command_velocity(self) -> None:
        """Velocity mode: turn at Goal Velocity towards the end of the joint's travel (0 = hold)."""
        v = x.load(self.table, x.BY_NAME["goal_velocity"]) * self.spec.direction
        j = self.spec.joint
        if v == 0:
            self.plant.stop_joint(j)
            return
        far = 1e6 if v > 0 else -1e6  # the plant stops the joint at its mechanical limit
        self.plant.set_joint_target_deg(j, far, abs(v) * x.DEG_S_PER_VELOCITY_UNIT)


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
        self._servos = [_Servo(s, plant, baudrate, clock) for s in servos]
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

    def _servo(self, dxl_id: int) -> _Servo:
        for s in self._servos:
            if s.id == dxl_id:
                return s
        raise KeyError(f"no servo with id {dxl_id}")

    def _find(self, dxl_id: int) -> _Servo | None:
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

    def process(self, pkt: dw.Instruction) -> list[tuple[_Servo, dw.Status]]:
        """The status packets (in wire order) that answer one instruction; applies its effects."""
        with self._lock:
            self._update(self._clock.now())
            return self._process(pkt)

    def _targets(self, dxl_id: int) -> list[_Servo]:
        if dxl_id == dw.BROADCAST:
            return sorted((s for s in self._servos if s.id not in self._silent and not s.booting), key=lambda s: s.id)
        s = self._find(dxl_id)
        return [s] if s is not None else []

    @staticmethod
    def _status(s: _Servo, err: int, params: bytes = b"") -> tuple[_Servo, dw.Status]:
        return s, dw.Status(s.id, s.error_byte(err), params)

    def _process(self, pkt: dw.Instruction) -> list[tuple[_Servo, dw.Status]]:
        inst, prm, bcast = pkt.code, pkt.params, pkt.dxl_id == dw.BROADCAST
        out: list[tuple[_Servo, dw.Status]] = []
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

    def _single(self, s: _Servo, inst: int, prm: bytes) -> tuple[int, bytes, int] | None:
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

    def _group(self, inst: int, prm: bytes) -> list[tuple[_Servo, dw.Status]]:
        out: list[tuple[_Servo, dw.Status]] = []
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

    def _fast_sync_read(self, prm: bytes) -> list[tuple[_Servo, dw.Status]]:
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
