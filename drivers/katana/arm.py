"""The Katana placer arm over a serial line (pyserial), with KNI's retries, timeouts and checks.

More in ``docs/modules.md`` (section ``drivers.katana.arm``).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping

import serial

from drivers.base import (
    Clock,
    Device,
    DeviceError,
    DeviceFault,
    DeviceState,
    DeviceTimeout,
    LimitError,
    MotionInterlock,
    ProtocolError,
    Reading,
)
from drivers.katana import codec, spline
from drivers.katana.config_katana import KatanaConfig
from drivers.katana.placer import ArmIdentity, LinkStats

log = logging.getLogger(__name__)


class KatanaArm(MotionInterlock, Device):
    """A Katana arm controller on a serial port. See the module docstring."""

    def __init__(self, config: KatanaConfig, clock: Clock) -> None:
        super().__init__()
        self.config = config.validate()
        self.name = config.name
        self.clock = clock
        self.motor_names: tuple[str, ...] = tuple(m.name for m in config.motors)
        self.stats = LinkStats()
        self._ser: serial.SerialBase | None = None
        self._io_lock = threading.RLock()
        self._seq = 0
        self._calibrated = config.assume_calibrated
        self._firmware: codec.FirmwareVersion | None = None
        self._motor_versions: tuple[codec.MotorVersion, ...] = ()
        self._limits = {m.name: m.limits_deg for m in config.motors}
        self._limits.update({k: (float(v[0]), float(v[1])) for k, v in config.limits_deg.items()})
        self._speeds: dict[int, int] = {}  # speed limit last sent per motor index
        self._targets: dict[int, int] = {}  # encoder targets of the current move
        self._inhibit: str | None = None  # why motion is refused (the collision guard's interlock)

    # ------------------------------------------------------------ lifecycle hooks

    def _open(self) -> None:
        cfg = self.config
        try:
            self._ser = serial.serial_for_url(
                cfg.port, baudrate=cfg.baudrate, bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE, timeout=cfg.read_timeout_s, write_timeout=cfg.write_timeout_s,
                xonxoff=False, rtscts=False, dsrdtr=False,
            )
        except (serial.SerialException, ValueError) as exc:
            raise DeviceError(f"{self.name}: cannot open serial port {cfg.port}: {exc}") from exc
        try:
            fw = codec.FirmwareVersion.decode(self._transact(codec.req_version()))
            if fw.version > cfg.max_firmware_version:
                raise DeviceError(
                    f"{self.name}: master firmware version {fw.version} is newer than this {cfg.model} "
                    f"configuration accepts (max {cfg.max_firmware_version})"
                )
            self._firmware = fw
            versions = []
            for sid in range(1, codec.N_MOTORS + 1):
                # a 'V' reply whose byte 1 is 0 is tolerated (position controller assumed), a missing one is not
                versions.append(codec.MotorVersion.decode(self._transact(codec.req_motor_version(sid))))
            self._motor_versions = tuple(versions)
            self._transact(codec.req_set_motor(0, codec.FLAG_CLEAR_BUFFER, 0))
        except BaseException:
            self._close()
            raise

    def _close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            finally:
                self._ser = None

    def _activate(self) -> None:
        if not self._calibrated:
            raise DeviceError(f"{self.name}: calibrate() before activate() (the encoders are incremental)")
        self._check_crash(self.read_status().value)
        for i in range(codec.N_MOTORS):
            self._set_speed(i, self._speed_enc(self.motor_names[i], None))
            self._expect_ok(
                codec.ParamReply.decode(
                    self._transact(codec.req_set_param(i + 1, codec.S_ACCEL_LIMIT, self.config.accel_enc_per_10ms2))
                ).ok,
                f"acceleration limit of {self.motor_names[i]}",
            )
        self._hold_all()

    def _recover(self) -> None:
        self._clear_crashed_motors()

    # ------------------------------------------------------------ the wire

    def _transact(self, payload: bytes) -> bytes:
        """One request/reply exchange with KNI's retries; returns the checked reply payload."""
        if self._ser is None:
            raise DeviceError(f"{self.name}: serial port is not open")
        code = payload[0]
        frame = codec.encode_request(payload, self.config.address)
        size = codec.reply_frame_size(code)
        last: DeviceError | None = None
        with self._io_lock:
            for attempt in range(1 + self.config.retries):
                if attempt:
                    self.stats.retries += 1
                self.stats.requests += 1
                try:
                    self._ser.reset_input_buffer()
                    self._ser.write(frame)
                    data = self._ser.read(size)
                except (serial.SerialException, OSError) as exc:
                    last = DeviceError(f"{self.name}: serial I/O failed: {exc}")
                    continue
                if len(data) < size:
                    self.stats.timeouts += 1
                    self._drain()
                    last = DeviceTimeout(
                        f"{self.name}: reply to '{chr(code) if code < 128 else hex(code)}' incomplete "
                        f"({len(data)} of {size} bytes within {self.config.read_timeout_s * 1000:.0f} ms)"
                    )
                    continue
                try:
                    pending = self._ser.in_waiting
                except (serial.SerialException, OSError):
                    pending = 0
                if pending:
                    # more than one reply queued: the first may be a late answer to an earlier
                    # request (no sequence numbers), so neither can be trusted; resend
                    self.stats.protocol_errors += 1
                    self._drain()
                    last = ProtocolError(f"{self.name}: more bytes than one reply (a late reply?)")
                    continue
                try:
                    return codec.decode_reply(code, data)
                except ProtocolError as exc:
                    if "CRC" in str(exc):
                        self.stats.crc_errors += 1
                    else:
                        self.stats.protocol_errors += 1
                    last = ProtocolError(f"{self.name}: {exc}")
                    continue
        self.stats.failures += 1
        assert last is not None
        raise last

    def _drain(self) -> None:
        """After a short read, discard what still arrives until the line is quiet.

        The protocol has no sequence numbers: a reply that comes in late would otherwise be taken
        for the reply to the retried (or the next) request, an old value handed back as fresh.
        """
        ser = self._ser
        if ser is None:
            return
        old = ser.timeout
        try:
            ser.timeout = self.config.drain_quiet_s
            while ser.read(4096):
                self.stats.late_bytes_dropped += 1
        except (serial.SerialException, OSError):
            pass
        finally:
            ser.timeout = old
        ser.reset_input_buffer()

    def _reading(self, value):
        self._seq += 1
        return Reading(value, self.clock.now(), self._seq)

    @staticmethod
    def _expect_ok(ok: bool, what: str) -> None:
        if not ok:
            raise DeviceFault(f"katana: controller refused {what}")

    # ------------------------------------------------------------ identification and calibration

    def identify(self) -> ArmIdentity:
        self.require_connected()
        fw = codec.FirmwareVersion.decode(self._transact(codec.req_version()))
        ident = codec.Identification.decode(self._transact(codec.req_identification()))
        return ArmIdentity(self.config.model, fw.version, fw.revision, ident.text, self._motor_versions)

    @property
    def calibrated(self) -> bool:
        return self._calibrated

    def calibrate(self) -> None:
        """K4xx self calibration: ``'C' 0,4,32000``, then poll ``'D' 1`` until its status is no longer 4."""
        self.require_connected()
        if self._inhibit is not None:  # calibration drives every motor to its stop
            self.stats.inhibited_refusals += 1
            raise LimitError(f"{self.name}: motion is inhibited ({self._inhibit})")
        if self._state is DeviceState.ACTIVE:
            self.deactivate()
        ack = codec.CommandAck.decode(self._transact(codec.req_set_motor(0, codec.FLAG_CALIBRATE,
                                                                         codec.CALIBRATION_TARGET)))
        self._expect_ok(ack.ok, "the calibration command")
        self._calibrated = False
        self._speeds.clear()
        deadline = self.clock.now() + self.config.calibration_timeout_s
        while True:
            self.clock.sleep(self.config.calibration_poll_s)
            state = codec.MotorState.decode(self._transact(codec.req_read_motor(1)))
            if state.status == codec.STATUS_CRASHED:
                self.fault("crash during calibration")
                raise DeviceFault(f"{self.name}: crash during calibration")
            if state.status != codec.STATUS_CALIBRATING:
                break
            if self.clock.now() > deadline:
                raise DeviceTimeout(
                    f"{self.name}: calibration did not finish within {self.config.calibration_timeout_s} s"
                )
        flags = self.read_status().value
        if any(f in (codec.STATUS_CALIBRATING, codec.STATUS_CRASHED, codec.STATUS_OFF) for f in flags):
            raise DeviceFault(f"{self.name}: calibration ended with motor status {flags}")
        self._calibrated = True
        log.info("%s calibrated", self.name)

    # ------------------------------------------------------------ reading

    def read_positions_enc(self) -> Reading[tuple[int, ...]]:
        """All six encoder positions (``'N' 3``)."""
        self.require_connected()
        pos = codec.AllPositions.decode(self._transact(codec.req_all(codec.N_POSITIONS))).positions_enc
        return self._reading(pos)

    def read_positions_deg(self) -> Reading[dict[str, float]]:
        """All six motor angles in the URDF convention (see :mod:`drivers.katana.units`)."""
        if not self._calibrated:
            raise DeviceError(f"{self.name}: positions are relative until the arm is calibrated")
        r = self.read_positions_enc()
        value = {m.name: m.enc_to_deg(e) for m, e in zip(self.config.motors, r.value, strict=True)}
        return Reading(value, r.timestamp, r.sequence)

    def read_status(self) -> Reading[tuple[int, ...]]:
        """The status flag of every motor (``'N' 1``). A crash flag puts the device in ``FAULT``."""
        self.require_connected()
        flags = codec.AllStatus.decode(self._transact(codec.req_all(codec.N_STATUS))).flags
        if codec.STATUS_CRASHED in flags:
            crashed = [self.motor_names[i] for i, f in enumerate(flags) if f == codec.STATUS_CRASHED]
            self.fault(f"crash reported by {', '.join(crashed)}")
        return self._reading(flags)

    def read_motor(self, name: str) -> Reading[codec.MotorState]:
        self.require_connected()
        sid = self._index(name) + 1
        return self._reading(codec.MotorState.decode(self._transact(codec.req_read_motor(sid))))

    def is_moving(self) -> bool:
        return any(f in codec.MOVING_STATUSES for f in self.read_status().value)

    def crashed(self) -> bool:
        return codec.STATUS_CRASHED in self.read_status().value

    # ------------------------------------------------------------ limits

    def motor_limits_deg(self) -> dict[str, tuple[float, float]]:
        return dict(self._limits)

    def set_limits(self, name: str, lo_deg: float, hi_deg: float) -> None:
        """Host-side limits for one motor; they must lie inside its hardware range."""
        i = self._index(name)
        hw = self.config.motors[i].limits_deg
        if not (math.isfinite(lo_deg) and math.isfinite(hi_deg) and lo_deg < hi_deg):
            raise LimitError(f"{self.name}: limits of {name} must be finite with lo < hi, got ({lo_deg}, {hi_deg})")
        if lo_deg < hw[0] - 1e-6 or hi_deg > hw[1] + 1e-6:
            raise LimitError(
                f"{self.name}: limits ({lo_deg}, {hi_deg}) of {name} lie outside the hardware range "
                f"[{hw[0]:.2f}, {hw[1]:.2f}] deg"
            )
        self._limits[name] = (float(lo_deg), float(hi_deg))

    def _index(self, name: str) -> int:
        try:
            return self.motor_names.index(name)
        except ValueError:
            raise LimitError(
                f"{self.name}: no motor named '{name}' (expected one of {', '.join(self.motor_names)})"
            ) from None

    def max_speed_deg_s(self, name: str) -> float:
        """The fastest a motor may be commanded (profile limit, or the firmware maximum)."""
        i = self._index(name)
        top = self.config.motors[i].speed_deg_s(self.config.max_speed_enc_per_10ms)
        return min(top, self.config.max_speed_deg_s.get(name, top))

    def _speed_enc(self, name: str, speed_deg_s: float | None) -> int:
        m = self.config.motors[self._index(name)]
        limit = self.max_speed_deg_s(name)
        if speed_deg_s is None:
            speed_deg_s = limit
        if not (math.isfinite(speed_deg_s) and speed_deg_s > 0):
            raise LimitError(f"{self.name}: speed of {name} must be a positive number, got {speed_deg_s}")
        if speed_deg_s > limit + 1e-9:
            raise LimitError(
                f"{self.name}: speed {speed_deg_s:.2f} deg/s of {name} exceeds its limit {limit:.2f} deg/s"
            )
        # never round above the limit: the firmware unit is 1 encoder count / 10 ms
        enc = min(m.speed_enc_per_10ms(speed_deg_s), m.speed_enc_per_10ms(limit))
        return max(1, min(self.config.max_speed_enc_per_10ms, math.floor(enc + 1e-9)))

    # ------------------------------------------------------------ motion

    def move_to(
        self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None = None
    ) -> None:
        """Start a move of the named motors. Everything is checked before anything is sent."""
        plan = self._checked_plan(targets_deg, speeds_deg_s)
        for i, _, speed in plan:
            self._set_speed(i, speed)
        for i, enc, _ in plan:
            ack = codec.CommandAck.decode(self._transact(codec.req_set_motor(i + 1, codec.FLAG_ON, enc)))
            if not ack.ok:
                self._check_crash(self.read_status().value)
                raise DeviceFault(f"{self.name}: controller refused the move of {self.motor_names[i]} to {enc}")
            self._targets[i] = enc

    def move_spline(
        self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None = None
    ) -> float:
        """Move the named motors along one time-synchronised, jerk-limited trajectory (ruckig), sent as
        'G' spline segments and started on all motors at once with 0xC7, as KNI's trajectory runtime
        does. Returns the planned duration in seconds; :meth:`wait_arrived` waits for it."""
        plan = self._checked_plan(targets_deg, speeds_deg_s)
        if not plan:
            return 0.0
        start = self.read_positions_enc().value
        segments, duration_s = spline.plan_segments(
            [start[i] for i, _, _ in plan], [enc for _, enc, _ in plan], [speed for _, _, speed in plan],
            [self.config.accel_enc_per_10ms2] * len(plan))
        for (i, _, _), segs in zip(plan, segments, strict=True):
            for seg in segs:
                if not self.config.motors[i].enc_min <= seg.target_enc <= self.config.motors[i].enc_max:
                    raise LimitError(f"{self.name}: spline of {self.motor_names[i]} leaves the encoder range")
        for (i, _, _), segs in zip(plan, segments, strict=True):
            for seg in segs:
                reply = self._transact(codec.req_load_spline(i + 1, seg.target_enc, seg.duration_10ms, *seg.coeffs))
                if not codec.SimpleAck.decode(ord("G"), reply).ok:
                    self._check_crash(self.read_status().value)
                    raise DeviceFault(f"{self.name}: controller refused a spline segment of {self.motor_names[i]}")
        gripper = codec.N_MOTORS - 1
        exact = 1 | (0 if any(i == gripper for i, _, _ in plan) else 2)
        reply = self._transact(codec.req_start_spline(1, exact))
        self._expect_ok(codec.SimpleAck.decode(ord("G") + 128, reply).ok, "spline start")
        for i, enc, _ in plan:
            self._targets[i] = enc
        self.stats.splines += 1
        return duration_s

    def _checked_plan(
        self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None
    ) -> list[tuple[int, int, int]]:
        """(motor index, target encoder, speed enc/10 ms) per named motor, every limit checked."""
        self.require_active()
        if self._inhibit is not None:
            self.stats.inhibited_refusals += 1
            raise LimitError(f"{self.name}: motion is inhibited ({self._inhibit})")
        plan: list[tuple[int, int, int]] = []
        for name, deg in targets_deg.items():
            i = self._index(name)
            try:
                deg = float(deg)
            except (TypeError, ValueError):
                raise LimitError(f"{self.name}: target of {name} is not a number: {deg!r}") from None
            lo, hi = self._limits[name]
            if not (math.isfinite(deg) and lo - 1e-9 <= deg <= hi + 1e-9):
                raise LimitError(
                    f"{self.name}: target {deg} deg of {name} is outside its limits [{lo:.2f}, {hi:.2f}] deg"
                )
            m = self.config.motors[i]
            enc = m.deg_to_enc(deg)
            if not m.enc_min <= enc <= m.enc_max:
                raise LimitError(f"{self.name}: target encoder {enc} of {name} is outside [{m.enc_min}, {m.enc_max}]")
            if isinstance(speeds_deg_s, Mapping):
                v = speeds_deg_s.get(name)
            else:
                v = speeds_deg_s
            try:
                speed = self._speed_enc(name, None if v is None else float(v))
            except (TypeError, ValueError):
                raise LimitError(f"{self.name}: speed of {name} is not a number: {v!r}") from None
            plan.append((i, enc, speed))
        return plan

    def move_to_enc(
        self, targets_enc: Mapping[str, int], speeds_deg_s: Mapping[str, float] | float | None = None
    ) -> None:
        """The same as :meth:`move_to` with encoder targets."""
        self.move_to({n: self.config.motors[self._index(n)].enc_to_deg(e) for n, e in targets_enc.items()},
                     speeds_deg_s)

    def _set_speed(self, i: int, speed: int) -> None:
        if self._speeds.get(i) == speed:
            return
        reply = codec.ParamReply.decode(self._transact(codec.req_set_param(i + 1, codec.S_SPEED_LIMITS, speed, speed)))
        self._expect_ok(reply.ok, f"speed limit {speed} of {self.motor_names[i]}")
        self._speeds[i] = speed

    def _check_crash(self, flags: tuple[int, ...]) -> None:
        if codec.STATUS_CRASHED in flags:
            crashed = [self.motor_names[i] for i, f in enumerate(flags) if f == codec.STATUS_CRASHED]
            self.fault(f"crash reported by {', '.join(crashed)}")
            raise DeviceFault(f"{self.name}: crashed ({', '.join(crashed)})")

    def wait_arrived(self, timeout_s: float | None = None) -> Reading[dict[str, float]]:
        """Poll the status through the Clock until every moved motor holds its target."""
        self.require_connected()
        deadline = self.clock.now() + (self.config.move_timeout_s if timeout_s is None else timeout_s)
        while True:
            flags = self.read_status().value
            self._check_crash(flags)
            if all(flags[i] == codec.STATUS_HOLDING for i in self._targets):
                pos = self.read_positions_enc()
                tol = self.config.arrival_tolerance_enc
                if all(abs(pos.value[i] - enc) <= tol for i, enc in self._targets.items()):
                    self._targets.clear()
                    values = {m.name: m.enc_to_deg(e) for m, e in zip(self.config.motors, pos.value, strict=True)}
                    return Reading(values, pos.timestamp, pos.sequence)
            if self.clock.now() >= deadline:
                raise DeviceTimeout(f"{self.name}: motors did not arrive within {deadline:.1f} s (status {flags})")
            self.clock.sleep(self.config.poll_period_s)

    def stop(self) -> None:
        """Hold every motor that is not crashed where it is now (``'C' sid,8,pos``)."""
        self.require_connected()
        flags = self.read_status().value
        for i in range(codec.N_MOTORS):
            if flags[i] != codec.STATUS_CRASHED:
                self._hold(i)
        self._targets.clear()

    def _hold(self, i: int) -> None:
        st = codec.MotorState.decode(self._transact(codec.req_read_motor(i + 1)))
        ack = codec.CommandAck.decode(self._transact(codec.req_set_motor(i + 1, codec.FLAG_FREEZE, st.position_enc)))
        self._expect_ok(ack.ok, f"holding {self.motor_names[i]}")

    def _hold_all(self) -> None:
        for i in range(codec.N_MOTORS):
            self._hold(i)
        self._targets.clear()

    # ------------------------------------------------------------ crash handling

    def clear_crash(self) -> None:
        """Unblock crashed motors at their current position; the device goes back to ``CONNECTED``."""
        self.require_connected()
        if self._state is DeviceState.FAULT:
            self.recover()
        else:
            self._clear_crashed_motors()

    def _clear_crashed_motors(self) -> None:
        flags = codec.AllStatus.decode(self._transact(codec.req_all(codec.N_STATUS))).flags
        for i, f in enumerate(flags):
            if f == codec.STATUS_CRASHED:
                self._hold(i)
        flags = codec.AllStatus.decode(self._transact(codec.req_all(codec.N_STATUS))).flags
        if codec.STATUS_CRASHED in flags:
            raise DeviceFault(f"{self.name}: crash flag did not clear (status {flags})")
        self._targets.clear()
