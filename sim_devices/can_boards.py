"""Emulated MC4-style motor-control boards on the far side of a python-can bus.

More in ``docs/modules.md`` (section ``sim_devices.can_boards``).
"""

from __future__ import annotations

import logging
import math
import random
import threading
from collections import Counter, deque
from collections.abc import Mapping
from typing import Any

import can

from drivers.base import Clock, ProtocolError
from drivers.can_transport import CanFrame, nothing_waiting
from sim_devices import icub_can_wire as w
from sim_devices.can_faults import CanFaultConfig
from sim_devices.icub_can_wire import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED
from sim_devices.mc4_axis import HANDLERS, Axis, AxisCommands, AxisScale, Board
from sim_devices.plant import JointPlant
from sim_devices.service_thread import Served, ServiceThread

log = logging.getLogger(__name__)

BROADCAST_PERIOD_S = 0.005
FIRMWARE_VERSION = (1, 3, 0)  # board type (MC4), major, minor


class CanBoardsEmulator(Served):
    """The boards of a joint map, emulated behind a python-can bus.

    ``config`` is any record with ``host_address``, ``channel`` and ``joints`` (name -> ``address``,
    ``axis``, ``scale.encoder_ticks_per_deg``, ``scale.zero_deg``): the wiring and the boards' EEPROM.
    """

    def __init__(
        self,
        plant: JointPlant,
        config: Any,
        clock: Clock,
        *,
        channel: str | None = None,
        bus: can.BusABC | None = None,
        faults: CanFaultConfig | None = None,
        broadcast_period_s: float = BROADCAST_PERIOD_S,
        step_plant: bool = False,
        plant_joint_names: Mapping[str, str] | None = None,
        tick_s: float = 0.001,
    ) -> None:
        if broadcast_period_s <= 0 or tick_s <= 0:
            raise ValueError("broadcast_period_s and tick_s must be positive")
        self.plant = plant
        self.config = config
        self.clock = clock
        self.faults = faults or CanFaultConfig()
        self.broadcast_period_s = float(broadcast_period_s)
        self.step_plant = step_plant
        self.tick_s = float(tick_s)
        self._host = config.host_address
        names_in_plant = set(plant.joint_names())
        mapping = dict(plant_joint_names or {})
        self._boards: dict[int, Board] = {}
        for name, spec in config.joints.items():
            pname = mapping.get(name, name)
            if pname not in names_in_plant:
                raise KeyError(f"CAN joint '{name}' has no plant joint '{pname}'")
            board = self._boards.setdefault(spec.address, Board(spec.address))
            scale = AxisScale(float(spec.scale.encoder_ticks_per_deg), float(spec.scale.zero_deg))
            board.axes[spec.axis] = Axis(name, pname, scale)
        self._own_bus = bus is None
        self._bus = bus if bus is not None else can.Bus(interface="virtual", channel=channel or config.channel)
        self._rng = random.Random(self.faults.seed)
        self._lock = threading.RLock()
        self._out: deque[tuple[float, can.Message]] = deque()
        self._last_due = -math.inf
        self._last_t: float | None = None
        self._bus_off_until = -math.inf
        self._restart_pending = False
        self._bus_off_windows = sorted(self.faults.bus_off)
        self._next_random_bus_off = self._draw_interval(self.faults.bus_off_mean_interval_s)
        self._next_random_silence = self._draw_interval(self.faults.silent_mean_interval_s)
        self._scheduled_silences = sorted(self.faults.silent, key=lambda s: s[1])
        self._closed = False
        self._started = False
        self._service = ServiceThread(self._run, "can-boards")
        self.fault_counts: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self._axes = AxisCommands(plant, self.counts)

    # ------------------------------------------------------------------ lifecycle
    @property
    def addresses(self) -> tuple[int, ...]:
        return tuple(sorted(self._boards))

    def start(self) -> CanBoardsEmulator:
        """Run on the clock: a listener on lockstep clocks, otherwise a realtime thread."""
        if self._started:
            return self
        self._started = True
        add = getattr(self.clock, "add_listener", None)
        if callable(add):
            add(self._on_clock)
        else:
            self._service.start()
        return self

    def close(self) -> None:
        self._service.stop()
        with self._lock:
            self._closed = True
            if self._own_bus:
                self._bus.shutdown()

    def _on_clock(self, t_s: float) -> None:
        self.tick(t_s)

    def _run(self) -> None:
        while not self._service.stopping:
            try:
                self.tick(self.clock.now())
            except Exception:  # keep the firmware alive; a test sees the log
                log.exception("CAN board emulator cycle failed")
            self.clock.sleep(self.tick_s)

    # ------------------------------------------------------------------ fault controls
    def set_silent(self, address: int, silent: bool) -> None:
        """Make board ``address`` stop (or resume) broadcasting; it still answers polls."""
        with self._lock:
            self._boards[address].silenced = bool(silent)
            if silent:
                self.fault_counts["silent_periods"] += 1

    def trigger_bus_off(self, duration_s: float) -> None:
        with self._lock:
            self._enter_bus_off(self.clock.now(), duration_s)

    @property
    def bus_off(self) -> bool:
        return self.clock.now() < self._bus_off_until

    def _draw_interval(self, mean_s: float | None) -> float:
        return math.inf if not mean_s else self._rng.expovariate(1.0 / mean_s)

    def _enter_bus_off(self, t: float, duration_s: float) -> None:
        if t < self._bus_off_until:
            self._bus_off_until = max(self._bus_off_until, t + duration_s)
            return
        self._bus_off_until = t + duration_s
        self.fault_counts["bus_off_periods"] += 1
        self._out.clear()
        self._bus_send(CanFrame(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8, data=bytes(8)))
        self._restart_pending = True

    def _update_faults(self, t: float) -> None:
        f = self.faults
        while self._bus_off_windows and self._bus_off_windows[0][0] <= t:
            start, dur = self._bus_off_windows.pop(0)
            if start + dur > t:
                self._enter_bus_off(t, start + dur - t)
        if t >= self._next_random_bus_off:
            self._enter_bus_off(t, f.bus_off_duration_s)
            self._next_random_bus_off = t + f.bus_off_duration_s + self._draw_interval(f.bus_off_mean_interval_s)
        while self._scheduled_silences and self._scheduled_silences[0][1] <= t:
            addr, start, dur = self._scheduled_silences.pop(0)
            if addr in self._boards and start + dur > t:
                b = self._boards[addr]
                b.silent_until = max(b.silent_until, start + dur)
                self.fault_counts["silent_periods"] += 1
        if t >= self._next_random_silence:
            addrs = self.addresses
            b = self._boards[addrs[self._rng.randrange(len(addrs))]]
            b.silent_until = max(b.silent_until, t + f.silent_duration_s)
            self.fault_counts["silent_periods"] += 1
            self._next_random_silence = t + f.silent_duration_s + self._draw_interval(f.silent_mean_interval_s)
        if self._restart_pending and t >= self._bus_off_until:
            self._restart_pending = False
            self._bus_send(CanFrame(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True, dlc=8, data=bytes(8)))

    # ------------------------------------------------------------------ the firmware cycle
    def tick(self, t_s: float) -> None:
        """One firmware cycle at clock time ``t_s``: commands in, plant stepped, broadcasts and replies out.

        Commands that arrived since the previous cycle act from the start of the interval (a board
        handles a frame within its 1 ms loop), then the plant is stepped (with ``step_plant``) up to
        ``t_s`` and the broadcasts carry the positions at ``t_s``.
        """
        with self._lock:
            if self._closed:
                return
            t_prev = t_s if self._last_t is None else min(self._last_t, t_s)
            self._update_faults(t_s)
            in_bus_off = t_s < self._bus_off_until
            while not nothing_waiting(self._bus):
                msg = self._bus.recv(0)
                if msg is None:
                    break
                if in_bus_off:
                    self.fault_counts["frames_dropped_bus_off"] += 1
                    continue
                if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                    continue
                if self.faults.frame_loss and self._rng.random() < self.faults.frame_loss:
                    self.fault_counts["commands_lost"] += 1
                    continue
                self._on_frame(msg, t_s)
            if self.step_plant:
                # sub-steps: a long clock advance must not become one coarse integration step
                remaining = t_s - t_prev
                while remaining > 1e-12:
                    dt = min(self.tick_s, remaining)
                    self.plant.step(dt)  # type: ignore[attr-defined]
                    remaining -= dt
            self._last_t = t_s
            if not in_bus_off:
                self._broadcast(t_s)
            self._flush(t_s, in_bus_off)

    def _broadcast(self, t: float) -> None:
        period = self.broadcast_period_s
        for board in self._boards.values():
            if not board.bcast_mask or t < board.next_bcast_t:
                continue
            # keep the 5 ms grid; a long clock step yields one frame with the newest positions
            missed = math.floor((t - board.next_bcast_t) / period + 1e-9)
            board.next_bcast_t += (missed + 1) * period
            if board.silenced or t < board.silent_until:
                continue
            if board.bcast_mask & w.bcast_bit(w.POSITION):
                self._send_position(board, t)
            if board.bcast_mask & w.bcast_bit(w.STATUS):
                self._send_status(board, t)
            if board.bcast_mask & w.bcast_bit(w.VELOCITY):
                self._send_velocity(board, t)

    def _send_position(self, board: Board, t: float) -> None:
        ticks = (self._ticks(board.axes.get(0)), self._ticks(board.axes.get(1)))
        if ticks != board.last_ticks or board.last_frame is None:
            board.last_ticks = ticks
            board.last_frame = CanFrame(arbitration_id=board.position_id, data=w.position_payload(*ticks),
                                        is_extended_id=False, check=False)
        self._queue_frame(board.last_frame, t)
        self.counts["broadcasts_sent"] += 1

    def _status_payload(self, board: Board) -> bytes:
        axes = (board.axes.get(0), board.axes.get(1))
        faults = tuple(ax.faults if ax else 0 for ax in axes)
        modes = tuple((w.HW_FAULT if ax.faults else ax.mode) if ax else w.IDLE for ax in axes)
        return w.status_payload(faults, modes, rx_errors=board.rx_errors)  # type: ignore[arg-type]

    def _send_status(self, board: Board, t: float) -> None:
        """STATUS on change or every BOARDSTATUSTIME (5 s), like the DSP firmware."""
        data = self._status_payload(board)
        if data == board.last_status and t < board.next_status_t:
            return
        board.last_status = data
        board.next_status_t = t + w.STATUS_PERIOD_S
        self._queue(w.periodic_id(board.address, w.STATUS), data, t)
        self.counts["status_sent"] += 1

    def _send_velocity(self, board: Board, t: float) -> None:
        speeds, accels = [0, 0], [0, 0]
        for k in (0, 1):
            ax = board.axes.get(k)
            if ax is None:
                continue
            v = ax.scale.ticks_per_ms(self.plant.joint_velocity_deg_s(ax.plant_name))
            speeds[k] = round(v * 2**board.vel_shift)
            accels[k] = round((v - ax.last_speed) / self.broadcast_period_s * 2**board.vel_shift / 1000.0)
            ax.last_speed = v
        self._queue(w.periodic_id(board.address, w.VELOCITY), w.velocity_payload(tuple(speeds), tuple(accels)), t)
        self.counts["velocity_sent"] += 1

    def _ticks(self, ax: Axis | None) -> int:
        return self._axes.ticks(ax)

    def _queue(self, arbitration_id: int, data: bytes, t: float) -> None:
        self._queue_frame(CanFrame(arbitration_id=arbitration_id, data=data, is_extended_id=False, check=False), t)

    def _queue_frame(self, msg: can.Message, t: float) -> None:
        f = self.faults
        if f.frame_loss and self._rng.random() < f.frame_loss:
            self.fault_counts["frames_lost"] += 1
            return
        if f.delay_s or f.delay_jitter_s:
            due = t + f.delay_s + (f.delay_jitter_s * self._rng.random() if f.delay_jitter_s else 0.0)
            due = max(due, self._last_due)  # CAN keeps the order of a sender's frames
            self._last_due = due
            self._out.append((due, msg))
            self.fault_counts["frames_delayed"] += 1
        else:
            self._bus_send(msg)

    def _flush(self, t: float, in_bus_off: bool) -> None:
        if in_bus_off:
            self.fault_counts["frames_dropped_bus_off"] += len(self._out)
            self._out.clear()
            return
        while self._out and self._out[0][0] <= t:
            self._bus_send(self._out.popleft()[1])

    def _bus_send(self, msg: can.Message) -> None:
        try:
            self._bus.send(msg)
        except can.CanError as exc:
            self.counts["send_errors"] += 1
            log.debug("CAN board emulator could not send: %s", exc)

    # ------------------------------------------------------------------ board faults
    def inject_fault(self, name: str, bits: int = w.FAULT_OVERLOAD) -> None:
        """Put joint ``name``'s axis in hwFault with STATUS fault ``bits`` (0 clears): it brakes and
        ignores moves until the host sets a control mode again after the fault is cleared."""
        with self._lock:
            for board in self._boards.values():
                for ax in board.axes.values():
                    if ax.name == name:
                        ax.faults = int(bits) & 0xFF
                        if ax.faults:
                            self.plant.stop_joint(ax.plant_name)
                            ax.mode = w.HW_FAULT
                            self.fault_counts["axis_faults"] += 1
                        elif ax.mode == w.HW_FAULT:
                            ax.mode = w.IDLE
                        return
            raise KeyError(f"no CAN joint named {name!r}")

    # ------------------------------------------------------------------ commands
    def _on_frame(self, msg: can.Message, t: float) -> None:
        try:
            m = w.parse_poll(msg.arbitration_id, bytes(msg.data))
        except ProtocolError:
            self.counts["malformed_received"] += 1
            board = self._boards.get(msg.arbitration_id & 0xF)
            if board is not None:
                board.rx_errors += 1
            return
        if m is None or m.sender != self._host:
            return
        board = self._boards.get(m.board)
        if board is None:
            return
        self.counts["requests"] += 1
        cmd = m.command
        if cmd == w.SET_BCAST_POLICY:
            if not board.bcast_mask:
                board.next_bcast_t = t
            board.bcast_mask = m.args[0]
            board.last_status = None  # a newly enabled STATUS goes out at once
            return
        if cmd == w.GET_FIRMWARE_VERSION:
            self._reply(board, msg.data[0], FIRMWARE_VERSION, t)
            return
        if cmd == w.GET_BOARD_ID:
            self._reply(board, msg.data[0], (board.address,), t)
            return
        if cmd == w.SET_VEL_SHIFT:
            board.vel_shift = max(0, min(15, m.args[0]))
            return
        ax = board.axes.get(m.axis)
        if ax is None:
            self.counts["requests_unknown_axis"] += 1
            return
        handler = HANDLERS.get(cmd)
        if handler is None:
            self.counts["requests_unsupported"] += 1
            return
        reply = handler(self._axes, ax, m.args)
        if reply is not None:
            self._reply(board, msg.data[0], reply, t)

    def _reply(self, board: Board, first_byte: int, args: tuple[int, ...], t: float) -> None:
        self._queue(w.polling_id(board.address, self._host), w.reply_payload(first_byte, tuple(args)), t)
        self.counts["replies_sent"] += 1
