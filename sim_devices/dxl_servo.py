"""One emulated XM430-like servo: its control table (EEPROM and RAM rules, indirect addresses), the
position and velocity loops on a plant joint, and its current, supply sag and winding temperature."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

from drivers.base import Clock
from sim_devices import dxl_wire as dw
from sim_devices import xm430 as x
from sim_devices.plant import JointPlant

log = logging.getLogger(__name__)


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


class Servo:
    """One servo's control table and physics, driving one joint of the plant."""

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
