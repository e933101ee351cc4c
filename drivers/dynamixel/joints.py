"""``DynamixelJoints``: a chain of XM430-like servos through dynamixel-sdk, behind the joints interface.

More in ``docs/modules.md`` (section ``drivers.dynamixel.joints``).
"""

from __future__ import annotations

import logging
import struct
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

from drivers.base import (
    Clock,
    DeviceError,
    DeviceFault,
    DeviceTimeout,
    Reading,
)
from drivers.can_joints import ControlMode
from drivers.dynamixel import control_table as ct
from drivers.dynamixel import protocol as p2
from drivers.dynamixel.config_dynamixel import (  # noqa: F401 (part of this module's interface)
    STANDARD_BAUD_RATES,
    DxlJointSpec,
    DynamixelConfig,
)
from drivers.dynamixel.transport import BlockingPortHandler, SdkTransport
from drivers.joints import JointsBase, Listener  # noqa: F401 (Listener: part of this module's interface)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ServoHealth:
    """What a servo reports about itself: motor current, supply voltage, winding temperature, error bits."""

    current_a: float
    input_voltage_v: float
    temperature_c: float
    hardware_error: int  # Hardware Error Status bits (0 = none)


class DynamixelJoints(SdkTransport, JointsBase):
    """Joints on a Dynamixel Protocol 2.0 chain. See the module docstring."""

    reading_verb = "read"
    control_modes = ControlMode

    def __init__(
        self,
        config: DynamixelConfig,
        clock: Clock | None = None,
        *,
        name: str | None = None,
        port_handler_factory: Callable[[str], PortHandler] = BlockingPortHandler,
    ) -> None:
        if not isinstance(config, DynamixelConfig):
            raise TypeError(f"DynamixelJoints needs a DynamixelConfig, got {type(config).__name__}")
        super().__init__(config.validate(), config.joints, clock, name or config.name)
        self.config: DynamixelConfig = config
        self._by_id = {s.id: n for n, s in self._specs.items()}
        self._ids = [s.id for s in self._specs.values()]
        self._resolution_deg = dict.fromkeys(self._specs, ct.DEG_PER_PULSE)
        self._port_factory = port_handler_factory
        self._port: PortHandler | None = None
        self._ph = PacketHandler(2.0)
        self._io = threading.RLock()
        self._last_poll_t: float | None = None
        self._modes: dict[str, ControlMode] = {}
        self._hw_error: dict[str, int] = {}
        self._suspects: set[int] = set()
        self._pending_mode: dict[str, ControlMode] = {}

    # ------------------------------------------------------------ properties

    def hardware_errors(self) -> dict[str, int]:
        """Hardware Error Status of the joints whose servo raised the alert bit."""
        return dict(self._hw_error)


    # ------------------------------------------------------------ alerts

    def _note_alert(self, dxl_id: int) -> None:
        name = self._by_id.get(dxl_id)
        if name is not None and name not in self._hw_error:
            self._hw_error[name] = -1  # the status byte says "alert"; the code is read on recover()
            self.stats["hardware_alerts"] += 1
            self.fault(f"hardware error on servo {dxl_id} ({name})")

    # ------------------------------------------------------------ lifecycle hooks

    def _open(self) -> None:
        cfg = self.config
        port = self._port_factory(cfg.port)
        try:
            ok = port.openPort()
        except Exception as exc:  # the SDK lets pyserial's exceptions through
            raise DeviceError(f"{self.name}: cannot open serial port {cfg.port}: {exc}") from exc
        if not ok or not port.setBaudRate(cfg.baudrate):
            raise DeviceError(f"{self.name}: cannot open {cfg.port} at {cfg.baudrate} baud")
        self._port = port
        self._reset_readings()
        self._hw_error.clear()
        self._modes.clear()
        self._pending_mode.clear()
        self._last_poll_t = None
        try:
            self._configure()
            self._poll_now()
            missing = [n for n in self._specs if n not in self._latest]
            if missing:
                raise DeviceTimeout(f"{self.name}: no position from joint(s) {', '.join(missing)}")
        except BaseException:
            self._close_port()
            raise

    def _configure(self) -> None:
        cfg = self.config
        missing = []
        for name, s in self._specs.items():
            try:
                model = self._txrx("ping", s.id, self._ph.ping)[0]
            except DeviceTimeout:
                missing.append(f"{name} (id {s.id})")
                continue
            if cfg.model_number is not None and model != cfg.model_number:
                raise DeviceError(f"{self.name}: servo {s.id} ({name}) is model {model}, expected {cfg.model_number}")
        if missing:
            raise DeviceTimeout(f"{self.name}: no answer to ping from {', '.join(missing)}")
        rdt = cfg.return_delay_time_us // 2
        first, last = ct.ADDR_RETURN_DELAY_TIME, ct.ADDR_HARDWARE_ERROR_STATUS
        for name, s in self._specs.items():
            # one READ of the block Return Delay Time .. Hardware Error Status
            block = self._read_block(s.id, first, last - first + 1, "read the control table")

            def at(addr: int, size: int, block=block) -> int:
                return int.from_bytes(block[addr - first : addr - first + size], "little")

            if at(ct.ADDR_HARDWARE_ERROR_STATUS, 1):
                self._hw_error[name] = at(ct.ADDR_HARDWARE_ERROR_STATUS, 1)
                self.fault(f"hardware error {self._hw_error[name]:#04x} on servo {s.id} ({name})")
            wanted = {ct.ADDR_RETURN_DELAY_TIME: (1, rdt), ct.ADDR_OPERATING_MODE: (1, ct.POSITION_MODE),
                      ct.ADDR_STATUS_RETURN_LEVEL: (1, 2)}
            if cfg.set_position_limits:
                lo, hi = sorted((s.deg_to_pulse(s.min_deg), s.deg_to_pulse(s.max_deg)))
                wanted[ct.ADDR_MIN_POSITION_LIMIT] = (4, lo)
                wanted[ct.ADDR_MAX_POSITION_LIMIT] = (4, hi)
            changes = {a: v for a, v in wanted.items() if at(a, v[0]) != v[1]}
            torque = at(ct.ADDR_TORQUE_ENABLE, 1)
            if any(ct.field_at(a).eeprom for a in changes) and torque:
                # EEPROM: writable only with the torque off
                self._write(s.id, ct.ADDR_TORQUE_ENABLE, 1, 0, "torque off")
                torque = 0
            for addr, (size, value) in changes.items():
                self._write(s.id, addr, size, value, f"control table address {addr}")
            self._modes[name] = ControlMode.POSITION if torque else ControlMode.IDLE

    def _read_block(self, dxl_id: int, addr: int, size: int, what: str) -> bytes:
        return self._read(dxl_id, addr, size, what).to_bytes(size, "little")

    def _close(self) -> None:
        if self._port is not None and self.config.torque_off_on_close:
            try:
                self._set_torque(self.joint_names, False)
            except DeviceError as exc:
                log.warning("%s: torque off on close failed: %s", self.name, exc)
        self._close_port()

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None and port.is_open:
            port.closePort()

    def _activate(self) -> None:
        if self._hw_error:
            raise DeviceFault(f"{self.name}: hardware error on {', '.join(self._hw_error)}; recover() first")
        self.set_control_mode(ControlMode.POSITION)

    def _recover(self) -> None:
        self._require_port()
        for name in list(self._hw_error):
            s = self._specs[name]
            with self._io:
                result, error = self._ph.reboot(self._require_port(), s.id)
            if result != COMM_SUCCESS:
                raise DeviceFault(f"{self.name}: reboot of servo {s.id} ({name}) failed: "
                                  f"{self._ph.getTxRxResult(result)}")
            self.stats["reboots"] += 1
            self._modes[name] = ControlMode.IDLE
            self._wait_booted(s.id, name)
        self._hw_error.clear()
        still = [n for n, s in self._specs.items()
                 if self._read(s.id, ct.ADDR_HARDWARE_ERROR_STATUS, 1, "read hardware error status")]
        if still:
            for n in still:
                self._hw_error[n] = -1
            raise DeviceFault(f"{self.name}: hardware error persists on {', '.join(still)}")
        self._last_poll_t = None
        self._poll_now()
        stale = [n for n in self._specs if not self._age_ok(n, self.clock.now())]
        if stale:
            raise DeviceFault(f"{self.name}: still no position data from joint(s) {', '.join(stale)}")

    def _wait_booted(self, dxl_id: int, name: str) -> None:
        """A rebooted servo is deaf while it boots (hundreds of ms): ping until it answers."""
        for _ in range(self.config.boot_pings):
            with self._io:
                _, result, _ = self._ph.ping(self._require_port(), dxl_id)
            if result == COMM_SUCCESS:
                return
        raise DeviceFault(f"{self.name}: servo {dxl_id} ({name}) did not answer after its reboot")

    def read_health(self, names: Iterable[str] | None = None) -> dict[str, ServoHealth]:
        """Present Current, Input Voltage and Temperature (one sync read of 126..146) and the Hardware
        Error Status of each named joint's servo. A servo reporting an error puts the device in FAULT."""
        wanted = self._check_names(names)
        ids = [self._specs[n].id for n in wanted]
        addr, length = ct.HEALTH_BLOCK
        block = self._sync_read(addr, length, ids)
        errors = self._sync_read(ct.ADDR_HARDWARE_ERROR_STATUS, 1, ids)
        out: dict[str, ServoHealth] = {}
        for n in wanted:
            i = self._specs[n].id
            data = block.data.get(i)
            if data is None:
                continue
            current = struct.unpack_from("<h", data, 0)[0]
            volts = struct.unpack_from("<H", data, ct.ADDR_PRESENT_INPUT_VOLTAGE - addr)[0]
            hw = errors.data[i][0] if i in errors.data else self._hw_error.get(n, 0)
            out[n] = ServoHealth(current * ct.CURRENT_UNIT_A, volts * ct.VOLTAGE_UNIT_V,
                                 float(data[ct.ADDR_PRESENT_TEMPERATURE - addr]), hw)
            if hw:
                if self._hw_error.get(n, 0) <= 0:
                    self.stats["hardware_alerts"] += n not in self._hw_error
                    self._hw_error[n] = hw
                    self.fault(f"hardware error on servo {i} ({n}): {ct.describe_hardware_error(hw)}")
        return out

    # ------------------------------------------------------------ readings

    def _poll_now(self) -> int:
        res = self._sync_read(ct.ADDR_PRESENT_POSITION, 4, self._ids)
        now = self.clock.now()
        self._last_poll_t = now
        updates = []
        for dxl_id, data in res.data.items():
            name = self._by_id[dxl_id]
            pulse = struct.unpack("<i", data)[0]
            updates.append((name, self._store(name, self._specs[name].pulse_to_deg(pulse), now)))
        if res.failed:
            self.stats["lost_readings"] += len(res.failed)
        self._publish(updates)
        return len(updates)

    def poll(self) -> int:
        """Read every joint's position now; returns how many fresh readings came back."""
        self._require_port()
        return self._poll_now()

    def _service(self) -> None:
        if self._port is None:
            return
        now = self.clock.now()
        if self._last_poll_t is None or now - self._last_poll_t >= self.config.poll_period_s:
            self._poll_now()

    def read_encoder(self, name: str) -> Reading[float]:
        """A direct READ of one servo's Present Position (with retries)."""
        self.require_connected()
        s = self.spec(name)
        pulse = self._read(s.id, ct.ADDR_PRESENT_POSITION, 4, "read present position")
        pulse = pulse - (1 << 32) if pulse & 0x80000000 else pulse
        return self._store(name, s.pulse_to_deg(pulse), self.clock.now())

    # ------------------------------------------------------------ commands

    def _refuse_faulted(self, names: list[str]) -> None:
        broken = [n for n in names if n in self._hw_error]
        if broken:
            self.stats["hardware_error_refusals"] += 1
            what = ", ".join(f"{n} (servo {self._specs[n].id}: {ct.describe_hardware_error(self._hw_error[n])})"
                             for n in broken)
            raise DeviceFault(f"{self.name}: refusing to move joint(s) in hardware-error state: {what}; "
                              f"recover() reboots them")

    def _before_move(self, names: list[str]) -> None:
        for n in [n for n in names if n in self._pending_mode]:
            self.set_control_mode(self._pending_mode[n], [n])  # heard again: apply the mode it missed
            if n in self._pending_mode:
                raise DeviceFault(f"{self.name}: joint '{n}' did not take its {self._pending_mode[n].name} mode")

    def move_to(
        self,
        targets_deg: Mapping[str, float],
        speeds_deg_s: Mapping[str, float] | float | None = None,
        *,
        verify: bool | None = None,
    ) -> None:
        """Start a move of each named joint (non-blocking); every target and speed is checked first."""
        plan: dict[int, bytes] = {}
        for name, t, v in self._checked_moves(targets_deg, speeds_deg_s):
            s = self._specs[name]
            units = max(1, ct.deg_s_to_velocity_units(v))
            plan[s.id] = struct.pack("<Ii", units, s.deg_to_pulse(t))
        if not plan:
            return
        self._check_can_move(list(targets_deg))
        verify = self.config.verify_commands if verify is None else verify
        self._send_verified(ct.ADDR_PROFILE_VELOCITY, 8, plan, verify)
        self.stats["moves"] += 1

    def move_direct(self, targets_deg: Mapping[str, float]) -> None:
        """Stream set points to joints in DIRECT mode (goal positions at the servo's full speed).

        A step is refused (or clamped) when it lies outside the limits or implies a speed over the
        joint's limit, judged over the time since the previous set point (never less than 10 ms).
        """
        steps = self._checked_direct(targets_deg, self._modes, self._resolution_deg)
        plan = {self._specs[n].id: struct.pack("<Ii", 0, self._specs[n].deg_to_pulse(t)) for n, t in steps}
        self._send_verified(ct.ADDR_PROFILE_VELOCITY, 8, plan, False)


    def _send_verified(
        self, addr: int, length: int, values: dict[int, bytes], verify: bool, allow_silent: bool = False
    ) -> set[int]:
        """Sync write, read back, resend what did not arrive. Returns the servos that never answered
        (only with ``allow_silent``; otherwise they raise ``DeviceFault``)."""
        todo = dict(values)
        silent: set[int] = set()
        for attempt in range(self.config.retries + 1):
            self._sync_write(addr, length, todo)
            if not verify:
                return set()
            back = self._sync_read(addr, length, list(todo))
            wrong = {i: d for i, d in todo.items() if back.data.get(i) != d}
            if not wrong:
                return set()
            refused = [i for i in wrong if i in back.errors]
            if refused:
                raise DeviceError(f"{self.name}: servo(s) {refused} refused the write: "
                                  f"{p2.describe_error(back.errors[refused[0]])}")
            silent = {i for i in wrong if i in back.failed}
            if attempt < self.config.retries:
                self.stats["resent_commands"] += len(wrong)
            todo = wrong
        if allow_silent and set(todo) == silent:
            return silent
        names = ", ".join(self._by_id[i] for i in todo)
        raise DeviceFault(f"{self.name}: servo(s) of {names} did not take the write after {self.config.retries + 1} "
                          "attempts")

    def motion_done(self, names: Iterable[str] | None = None) -> bool:
        """True when no named servo reports Moving (122)."""
        self.require_connected()
        wanted = self._check_names(names)
        ids = [self._specs[n].id for n in wanted]
        res = self._sync_read(ct.ADDR_MOVING, 1, ids)
        if res.failed or res.errors:
            missing = sorted(res.failed | set(res.errors))
            raise DeviceTimeout(f"{self.name}: no Moving status from servo(s) {missing}")
        return all(res.data[i][0] == 0 for i in ids)

    def stop(self, names: Iterable[str] | None = None) -> None:
        """Hold each named joint where it is: Goal Position = Present Position (any connected state)."""
        self.require_connected()
        wanted = [n for n in self._check_names(names) if n not in self._hw_error]
        if not wanted:
            return
        ids = [self._specs[n].id for n in wanted]
        res = self._sync_read(ct.ADDR_PRESENT_POSITION, 4, ids)
        plan = {}
        for i in ids:
            if i in res.data:
                pulse = struct.unpack("<i", res.data[i])[0]
                s = self._specs[self._by_id[i]]
                lo, hi = sorted((s.deg_to_pulse(s.min_deg), s.deg_to_pulse(s.max_deg)))
                plan[i] = struct.pack("<i", min(max(pulse, lo), hi))
        if plan:
            self._send_verified(ct.ADDR_GOAL_POSITION, 4, plan, self.config.verify_commands)
        for n in wanted:
            self._direct_last.pop(n, None)
        self.stats["stops"] += 1
        if res.failed:
            raise DeviceTimeout(f"{self.name}: could not read servo(s) {sorted(res.failed)} to stop them")

    def _set_torque(self, names: Iterable[str], on: bool, allow_silent: bool = False) -> set[int]:
        values = {self._specs[n].id: bytes((1 if on else 0,)) for n in names}
        return self._send_verified(ct.ADDR_TORQUE_ENABLE, 1, values, True, allow_silent)

    def set_control_mode(self, mode: ControlMode | int, names: Iterable[str] | None = None) -> None:
        """IDLE = torque off; POSITION = torque on, profiled moves; DIRECT = torque on, streamed set points."""
        self.require_connected()
        mode = self._control_mode_of(mode)
        if mode not in (ControlMode.IDLE, ControlMode.POSITION, ControlMode.DIRECT):
            raise DeviceError(f"{self.name}: control mode {mode.name} is not supported by a position servo chain")
        wanted = self._check_names(names)
        if mode is not ControlMode.IDLE and any(n in self._hw_error for n in wanted):
            raise DeviceFault(f"{self.name}: hardware error on {', '.join(self._hw_error)}; recover() first")
        # a servo that does not answer at all gets its mode when it is heard again (its joint is stale
        # meanwhile, so no move can reach it); a servo that answers wrongly is a fault
        silent = self._set_torque(wanted, mode is not ControlMode.IDLE, allow_silent=True)
        for n in wanted:
            self._direct_last.pop(n, None)
            if self._specs[n].id in silent:
                self._pending_mode[n] = mode
                log.warning("%s: joint '%s' did not answer; %s mode pending", self.name, n, mode.name)
            else:
                self._modes[n] = mode
                self._pending_mode.pop(n, None)

    def control_mode(self, name: str) -> ControlMode:
        self.require_connected()
        s = self.spec(name)
        torque = self._read(s.id, ct.ADDR_TORQUE_ENABLE, 1, "read torque enable")
        if not torque:
            return ControlMode.IDLE
        mode = self._modes.get(name, ControlMode.POSITION)
        return ControlMode.POSITION if mode is ControlMode.IDLE else mode
