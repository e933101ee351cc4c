"""Emulated Katana motor controller on a pseudo-terminal, moving its motors through a ``JointPlant``.

More in ``docs/modules.md`` (section ``sim_devices.katana_fw``).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable

from drivers.base import Clock
from sim_devices import katana_wire as kw
from sim_devices.katana_axis import SPLINE_BUFFER_SEGMENTS, MotorAxis, SplineSegment
from sim_devices.katana_config import KatanaFirmwareConfig, SerialFaults, katana_joint_dynamics
from sim_devices.katana_motors import K450_CALIBRATION_ORDER, MAX_ACCEL_ENC_PER_10MS2, MAX_SPEED_ENC_PER_10MS
from sim_devices.plant import JointPlant, ServoBank
from sim_devices.pty_device import PtyDevice

log = logging.getLogger(__name__)


class KatanaFirmware(PtyDevice):
    """The emulated controller. ``start()`` opens the pty; ``port`` is the path a driver opens."""

    thread_name = "katana-fw"

    def __init__(
        self,
        plant: JointPlant,
        clock: Clock,
        *,
        config: KatanaFirmwareConfig | None = None,
        collided: Callable[[], bool] | None = None,
        clear_collided: Callable[[], None] | None = None,
        faults: SerialFaults | None = None,
        step_plant: bool = False,
    ) -> None:
        self.config = config or KatanaFirmwareConfig()
        self._clear_collided = clear_collided
        super().__init__(plant, clock, faults or SerialFaults(), self.config.baudrate, step_plant)
        self._collided = collided
        self._internal = ServoBank()  # motors the plant does not have
        names = set(plant.joint_names())
        dyn = katana_joint_dynamics(self.config.motors)
        self._motors: list[MotorAxis] = []
        for cal, joint in zip(self.config.motors, self.config.motor_joints, strict=True):
            if joint is None or joint not in names:
                d = dyn[cal.name]
                self._internal.add_joint(
                    cal.name, cal.deg_of_enc(cal.enc_after_calibration), d["max_speed_deg_s"], d["max_accel_deg_s2"],
                    d["lower_deg"], d["upper_deg"],
                )
                self._motors.append(MotorAxis(cal, self._internal, cal.name))
            else:
                self._motors.append(MotorAxis(cal, plant, joint))
        for m in self._motors:
            if self.config.calibrated:
                m.calibrated = m.on = True
                m.target_enc = m.true_enc()
            else:
                m.offset_enc = round(m.true_enc())  # incremental counter reads 0 at power-up
        self._crash_limits = self.config.crash_limits_enabled
        self._cal_queue: list[int] = []
        self._cal_phase = ""
        self._was_colliding = False
        self._crash_times = sorted(self.faults.crash_at_s)
        self._last_t = clock.now()
        self.counters: dict[str, int] = {
            "requests": 0, "replies": 0, "bad_frames": 0, "corrupted_bytes": 0, "dropped_replies": 0,
            "refused": 0, "crashes": 0, "calibrations": 0, "late_replies": 0, "splines": 0,
        }
        self._listen()

    # ------------------------------------------------------------ state seen by tests and the world

    @property
    def calibrated(self) -> bool:
        with self._lock:
            return all(m.calibrated for m in self._motors) and not self._cal_queue

    def status_flags(self) -> tuple[int, ...]:
        with self._lock:
            self._update(self._clock.now())
            return tuple(self._status(i) for i in range(kw.N_MOTORS))

    def inject_crash(self, motor: int | None = None) -> None:
        """Crash one motor (1..6) or, with ``None``, every motor that is on."""
        with self._lock:
            self._crash(motor)

    # ------------------------------------------------------------ firmware cycle

    def _on_tick(self, t: float) -> None:
        if self._closed:
            return
        with self._lock:
            self._update(t)

    def _update(self, t: float) -> None:
        dt = self._advance_plant(t)
        if dt > 0:
            self._internal.step(dt)
        while self._crash_times and t >= self._crash_times[0]:
            self._crash_times.pop(0)
            self._crash(self.faults.crash_motor)
        if self._collided is not None:
            colliding = bool(self._collided())
            if colliding and not self._was_colliding and self._crash_limits:
                self._crash(None)
            self._was_colliding = colliding
        self._advance_calibration()
        self._advance_splines(t)

    def _crash(self, motor: int | None) -> None:
        targets = range(kw.N_MOTORS) if motor is None else [motor - 1]
        hit = False
        for i in targets:
            m = self._motors[i]
            if motor is None and not m.on and not self._cal_queue:
                continue
            m.crashed, m.on = True, False
            m.end_spline()
            m.loaded.clear()
            m.brake()
            hit = True
        if hit:
            self.counters["crashes"] += 1
            if self._cal_queue:  # a crash aborts a running calibration
                self._cal_queue.clear()
                self._cal_phase = ""
            log.info("katana emulator: crash (motor %s)", motor if motor is not None else "all")

    def _start_calibration(self) -> None:
        if self._cal_queue:
            return  # repeated command while calibrating: keep going
        self.counters["calibrations"] += 1
        for m in self._motors:
            m.crashed = False
            m.calibrated = False
        self._cal_queue = list(K450_CALIBRATION_ORDER)
        self._begin_stop_search()

    def _begin_stop_search(self) -> None:
        m = self._motors[self._cal_queue[0]]
        m.on = True
        self._cal_phase = "stop"
        m.command(m.cal.encoder_offset)  # the stop is where the calibrated encoder reads encoderOffset

    def _advance_calibration(self) -> None:
        while self._cal_queue:
            m = self._motors[self._cal_queue[0]]
            if m.moving():
                return
            if self._cal_phase == "stop":
                m.offset_enc = 0.0  # counter set to encoderOffset at the stop
                m.calibrated = True
                self._cal_phase = "after"
                m.command(m.cal.enc_after_calibration)
                return
            self._cal_queue.pop(0)
            if self._cal_queue:
                self._begin_stop_search()
            else:
                self._cal_phase = ""

    def _status(self, i: int) -> int:
        m = self._motors[i]
        if m.crashed:
            return kw.ST_CRASHED
        if i in self._cal_queue:
            return kw.ST_CALIBRATING
        if not m.on:
            return kw.ST_OFF
        if m.running:
            return kw.ST_MOVING
        if len(m.loaded) >= SPLINE_BUFFER_SEGMENTS:
            return kw.ST_SPLINE_BUFFER_FULL
        if m.moving():
            return kw.ST_MOVING
        return kw.ST_SPLINE_DONE if m.spline_done else kw.ST_HOLDING

    # ------------------------------------------------------------ command handling

    def handle(self, payload: bytes) -> bytes | None:
        """Reply payload for one request payload (``None`` = no reply). Runs the firmware cycle first."""
        with self._lock:
            self._update(self._clock.now())
            return self._dispatch(payload)

    def _dispatch(self, p: bytes) -> bytes | None:
        c = p[0]
        if c == ord("B"):
            return kw.reply(c, bytes((self.config.firmware_version, self.config.revision)))
        if c == ord("Y"):
            return kw.reply(c, self.config.identification.encode("ascii")[:83])
        if c == ord("Z"):
            return b"z"
        if c == ord("X"):
            return kw.command_table()
        if c == ord("C"):
            return self._cmd_set_motor(p[1], p[2], int.from_bytes(p[3:5], "big", signed=True))
        if c == ord("D"):
            return self._cmd_read_motor(p[1])
        if c == ord("E"):
            return self._cmd_sensors(p[1])
        if c == ord("V"):
            ok = 1 <= p[1] <= kw.N_MOTORS
            # byte 2 reserved; version, subversion, revision, controller type 0 (position), subtype
            return kw.reply(c, bytes((1 if ok else 0, 0, 1 if ok else 0, 0, 2 if ok else 0, 0, 0)))
        if c == ord("N"):
            if p[1] == 1:
                return kw.reply(c, bytes(self._status(i) for i in range(kw.N_MOTORS)))
            if p[1] == 3:
                return kw.reply(c, b"".join(kw.i16(m.counter()) for m in self._motors))
            return None
        if c == ord("S"):
            return self._cmd_param(p[1], p[2], p[3], p[4], p[5])
        if c == ord("A"):
            self._crash_limits = p[2] != 0
            return kw.ok_reply(c, True)
        if c == ord("G"):
            return self._cmd_load_spline(p[1], kw.u16_words(p[2:14]))
        if c == ord("G") + 128:
            return self._cmd_start_spline(p[1], p[2])
        self.counters["refused"] += 1  # 'H', 'I', 'M', 'T': no polynomial engine, Modbus or digital I/O here
        return kw.ok_reply(c, False)

    def _refuse(self, sid: int) -> bytes:
        self.counters["refused"] += 1
        return kw.ok_reply(ord("C"), False, sid)

    def _ack(self, sid: int) -> bytes:
        return kw.ok_reply(ord("C"), True, sid)

    def _cmd_set_motor(self, sid: int, flag: int, pos: int) -> bytes:
        if sid == 0:
            if flag == kw.CALIBRATE and pos == kw.SELF_CALIBRATION_TARGET:
                self._start_calibration()
                return self._ack(sid)
            if flag == kw.CLEAR_MOVE_BUFFER:
                for m in self._motors:
                    m.loaded.clear()
                return self._ack(sid)
            if flag == kw.OFF:
                for m in self._motors:
                    self._switch_off(m)
                return self._ack(sid)
            if flag == kw.FREEZE:
                for m in self._motors:
                    self._freeze(m, m.true_enc())
                return self._ack(sid)
            return self._refuse(sid)
        if kw.SET_ACTUAL_POSITION < sid <= kw.SET_ACTUAL_POSITION + kw.N_MOTORS:
            # APS: the counter is set to ``pos`` where the motor stands (K300 host-side calibration)
            i = sid - kw.SET_ACTUAL_POSITION - 1
            if i in self._cal_queue:
                return self._refuse(sid)
            m = self._motors[i]
            m.offset_enc = m.true_enc() - pos
            m.calibrated = True
            return self._ack(sid)
        if not 1 <= sid <= kw.N_MOTORS:
            return self._refuse(sid)
        i = sid - 1
        m = self._motors[i]
        true_target = pos + m.offset_enc
        if flag == kw.ON:
            if not m.calibrated or m.crashed or i in self._cal_queue:
                return self._refuse(sid)
            if not m.cal.enc_min <= pos <= m.cal.enc_max:
                return self._refuse(sid)
            m.on = True
            m.end_spline()
            m.command(true_target)
            return self._ack(sid)
        if flag == kw.FREEZE:
            if i in self._cal_queue:
                return self._refuse(sid)
            self._freeze(m, true_target)
            return self._ack(sid)
        if flag == kw.OFF:
            self._switch_off(m)
            return self._ack(sid)
        if flag == kw.CLEAR_MOVE_BUFFER:
            m.loaded.clear()
            return self._ack(sid)
        return self._refuse(sid)

    def _switch_off(self, m: MotorAxis) -> None:
        # switching a crashed motor off leaves collision mode: it reports 0 (off), not 40
        was_crashed = m.crashed
        m.crashed = m.on = False
        m.end_spline()
        m.brake()
        if was_crashed:
            self._crash_consumed()

    def _freeze(self, m: MotorAxis, true_target: float) -> None:
        if m.crashed:
            m.crashed = False
            self._crash_consumed()
        m.on = True
        m.end_spline()
        m.command(true_target)

    def _crash_consumed(self) -> None:
        if self._clear_collided is not None and not any(x.crashed for x in self._motors):
            # a sticky collision flag of the world is consumed by the crash it caused
            self._clear_collided()
            self._was_colliding = False

    def _cmd_read_motor(self, sid: int) -> bytes:
        if not 1 <= sid <= kw.N_MOTORS:
            return kw.ok_reply(ord("D"), False)
        m = self._motors[sid - 1]
        v = m.velocity_enc_per_10ms()
        pwm = max(-127, min(127, round(127 * v / MAX_SPEED_ENC_PER_10MS)))
        body = bytes((1, self._status(sid - 1))) + kw.i16(m.counter()) + kw.i16(v) + bytes((pwm & 0xFF,))
        return kw.reply(ord("D"), body)

    def _cmd_sensors(self, controller: int) -> bytes:
        if controller != kw.SENSOR_CONTROLLER_ID:
            self.counters["refused"] += 1
            return kw.ok_reply(ord("E"), False)
        return kw.ok_reply(ord("E"), True, *self._gripper_sensors())

    def _gripper_sensors(self) -> tuple[int, ...]:
        """16 sensor bytes of the gripper board: 4 force readings (rising with the gripper's effort) and
        8 infrared proximity readings (rising as the fingers close), with a little ADC noise."""
        g = self._motors[-1]
        # the fingers close as the gripper encoder falls (open 30770, closed 12240 on a K4xx)
        closed = (g.cal.enc_max - g.true_enc()) / max(g.cal.enc_max - g.cal.enc_min, 1)
        effort = min(1.0, abs(g.velocity_enc_per_10ms()) / MAX_SPEED_ENC_PER_10MS)
        force = [round(40 + 150 * effort) for _ in range(4)]
        ir = [round(20 + 200 * max(0.0, min(1.0, closed))) for _ in range(8)]
        raw = force + ir + [0, 0, 0, 0]
        return tuple(max(0, min(255, v + self._rng.randint(-2, 2))) if k < 12 else v for k, v in enumerate(raw))

    def _cmd_load_spline(self, sid: int, words: tuple[int, ...]) -> bytes:
        """'G': append one segment (target, duration in 10 ms, p1..p4) to a motor's move buffer."""
        code = ord("G")
        if not 1 <= sid <= kw.N_MOTORS:
            return self._refuse_code(code)
        i = sid - 1
        m = self._motors[i]
        target, duration, *coeffs = words
        if not m.calibrated or m.crashed or i in self._cal_queue or duration <= 0:
            return self._refuse_code(code)
        if len(m.loaded) >= SPLINE_BUFFER_SEGMENTS:
            return self._refuse_code(code)
        if not m.cal.enc_min <= target <= m.cal.enc_max:
            return self._refuse_code(code)
        m.loaded.append(SplineSegment(target, duration, tuple(coeffs)))
        return kw.ok_reply(code, True)

    def _cmd_start_spline(self, moreflag: int, exactflag: int) -> bytes:
        """0xC7: start the loaded segments on all motors at once (moreflag 2 = keep loading)."""
        code = ord("G") + 128
        if moreflag not in (0, 1, 2):
            return self._refuse_code(code)
        if moreflag == 2:
            return kw.ok_reply(code, True)
        t = self._clock.now()
        with_gripper = not exactflag & 2
        started = False
        for k, m in enumerate(self._motors):
            if not m.loaded or (k == kw.N_MOTORS - 1 and not with_gripper):
                continue
            if m.crashed:
                m.loaded.clear()
                continue
            if not m.running:
                m.spline_t0 = t
            m.running.extend(m.loaded)
            m.loaded.clear()
            m.on, m.spline_done, m.spline_exact = True, False, bool(exactflag & 1)
            started = True
        if started:
            self.counters["splines"] += 1
            self._advance_splines(t)
        return kw.ok_reply(code, started)

    def _advance_splines(self, t: float) -> None:
        for m in self._motors:
            if m.running:
                m.follow_spline(t)

    def _refuse_code(self, code: int) -> bytes:
        self.counters["refused"] += 1
        return kw.ok_reply(code, False)

    def _cmd_param(self, sid: int, sub: int, b1: int, b2: int, b3: int) -> bytes:
        code = ord("S")
        if not 1 <= sid <= kw.N_MOTORS or sub >= 240:
            self.counters["refused"] += 1
            return kw.ok_reply(code, False, sub)
        m = self._motors[sid - 1]
        if sub == kw.SPEED_LIMITS:
            if not (1 <= b1 <= MAX_SPEED_ENC_PER_10MS and 1 <= b2 <= MAX_SPEED_ENC_PER_10MS):
                self.counters["refused"] += 1
                return kw.ok_reply(code, False, sub)
            m.speed_pos, m.speed_neg = b1, b2
        elif sub == kw.ACCEL_LIMIT:
            if not 1 <= b1 <= MAX_ACCEL_ENC_PER_10MS2:
                self.counters["refused"] += 1
                return kw.ok_reply(code, False, sub)
            m.accel = b1
            setter = getattr(m.plant, "set_joint_max_accel_deg_s2", None)
            if setter is not None:
                setter(m.joint, m.cal.deg_s2_of(b1))
        m.params[sub] = (b1, b2, b3)
        return kw.ok_reply(code, True, sub, b1, b2, b3)

    # ------------------------------------------------------------ the wire

    def _partial_timeout_s(self) -> float:
        return self.config.inter_byte_timeout_s

    def _drop_partial(self, buf: bytearray) -> None:
        self.counters["bad_frames"] += 1
        buf.clear()

    def _answer_frames(self, buf: bytearray, first_t: float) -> float:
        while buf:
            frame = self._take_frame(buf)
            if frame is None:
                break
            self._answer(frame, first_t)
            first_t = time.monotonic()
        return first_t

    def _take_frame(self, buf: bytearray) -> bytes | None:
        frame, bad = kw.take_request(buf, self.config.address)
        self.counters["bad_frames"] += bad
        return frame

    def _answer(self, frame: bytes, first_byte_t: float) -> None:
        self.counters["requests"] += 1
        if self.config.pace:
            _sleep_until(first_byte_t + len(frame) * self._byte_time_s)
        _, payload = kw.parse_request(frame)
        reply = self.handle(payload)
        if reply is None:
            return
        if self.faults.drop_reply_rate > 0 and self._rng.random() < self.faults.drop_reply_rate:
            self.counters["dropped_replies"] += 1
            return
        wire = self._corrupt(kw.reply_frame(reply))
        if self.faults.late_reply_rate > 0 and self._rng.random() < self.faults.late_reply_rate:
            self.counters["late_replies"] += 1
            _sleep_until(time.monotonic() + self.faults.late_reply_s)
        self._write(wire)
        self.counters["replies"] += 1

    def _write(self, data: bytes) -> None:
        master = self._master
        if master is None:
            return
        try:
            if not self.config.pace:
                os.write(master, data)
                return
            t0 = time.monotonic()
            for k in range(len(data)):
                _sleep_until(t0 + (k + 1) * self._byte_time_s)
                os.write(master, data[k : k + 1])
        except OSError:
            pass


def _sleep_until(t_wall: float) -> None:
    # the device's own physics: bytes take wire time (wall clock, emulator thread only)
    d = t_wall - time.monotonic()
    if d > 0:
        time.sleep(d)
