"""``JointBus``: the humanoid's joints on a CAN bus (iCub MC4-style boards) through python-can.

More in ``docs/modules.md`` (section ``drivers.can_joints.bus``).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping

import can

from drivers.base import (
    Clock,
    DeviceError,
    DeviceFault,
    DeviceTimeout,
    NotConnectedError,
    ProtocolError,
    Reading,
    StaleReadingError,  # noqa: F401 (part of this module's interface)
)
from drivers.can_joints import codec
from drivers.can_joints.codec import (
    Command,
    ControlMode,
    PollingReply,
    PollingRequest,
)
from drivers.can_joints.config_can_joints import (  # noqa: F401 (part of this module's interface)
    LIMIT_POLICIES,
    RECEIVE_MODES,
    CanJointsConfig,
    ConfigError,
    JointSpec,
)
from drivers.can_joints.receive import CanReceive, NotifierListener
from drivers.can_transport import CanFrame, nothing_waiting  # noqa: F401 (part of this module's interface)
from drivers.joints import JointsBase, Listener  # noqa: F401 (Listener: part of this module's interface)

log = logging.getLogger(__name__)

SEND_TIMEOUT_S = 0.5  # a send blocked this long means a full TX queue: bus-off or a dead adapter
RESEND_BCAST_EVERY_S = 0.1


# ---------------------------------------------------------------------------------------------
# the driver


class JointBus(CanReceive, JointsBase):
    """Joints on iCub-style CAN boards: latest timestamped positions, limit-checked moves, polling."""

    control_modes = ControlMode

    def __init__(self, config: CanJointsConfig, clock: Clock | None = None, *, name: str = "can_joints") -> None:
        if not isinstance(config, CanJointsConfig):
            raise TypeError(f"JointBus needs a CanJointsConfig, got {type(config).__name__}")
        super().__init__(config, config.joints, clock, name)
        self.config: CanJointsConfig = config
        self._scales = {n: s.scale for n, s in self._specs.items()}
        self._resolution_deg = {n: sc.resolution_deg for n, sc in self._scales.items()}
        self._slot_to_name = {(s.address, s.axis): n for n, s in self._specs.items()}
        self._host = config.host_address
        if config.receive == "auto":
            self._mode = "poll" if callable(getattr(self.clock, "add_listener", None)) else "thread"
        else:
            self._mode = config.receive
        if self._mode == "poll" and not callable(getattr(self.clock, "add_listener", None)):
            raise ValueError(
                f"{self.name}: receive='poll' needs a lockstep clock with add_listener (such as ManualClock); "
                f"{type(self.clock).__name__} runs free: use receive='thread' (or 'auto')"
            )
        self._replies: dict[tuple[int, int], tuple[int, PollingReply]] = {}
        self._reply_counter = 0
        self._encoder_seq = 0
        self._bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self._tick_registered = False
        self._reopen_pending = False  # a reopen in recover() failed: the next recover() tries again
        self._needs_reopen = False  # receive errors that a flush did not cure
        self._errors_in_row = 0
        self._modes: dict[str, ControlMode] = {}
        self._board_status: dict[int, tuple[float, bytes]] = {}  # address -> (receipt time, STATUS payload)
        self._status_since = 0.0  # when the STATUS broadcasts were (re)enabled
        self._faulted: dict[str, int] = {}  # joint -> STATUS fault bits of its axis
        self._reported_silent: set[int] = set()

    # ------------------------------------------------------------------ properties
    @property
    def receive_mode(self) -> str:
        return self._mode

    # ------------------------------------------------------------------ lifecycle hooks
    def _start_bus(self) -> None:
        """Open the python-can bus (and its Notifier thread in ``"thread"`` mode)."""
        cfg = self.config
        try:
            bus = can.Bus(interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate, **dict(cfg.bus_kwargs))
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise DeviceError(
                f"{self.name}: cannot open CAN interface {cfg.interface!r} channel {cfg.channel!r}: {exc}"
            ) from exc
        self._bus = bus
        self._needs_reopen = False
        self._errors_in_row = 0
        try:
            if self._mode == "thread":
                self._notifier = can.Notifier(bus, [NotifierListener(self)], timeout=0.05)
        except BaseException:
            self._shutdown_bus()
            raise

    def _open(self) -> None:
        cfg = self.config
        with self._lock:
            self._reset_readings()
            self._replies.clear()
            self._modes.clear()
            self._direct_last.clear()
            self._board_status.clear()
            self._faulted.clear()
            self._reported_silent.clear()
            self._status_since = self.clock.now()
        self._start_bus()
        try:
            if self._mode == "poll" and not self._tick_registered:
                self.clock.add_listener(self._on_tick)  # type: ignore[attr-defined]
                self._tick_registered = True
            self._send_bcast_policy()
            if cfg.send_limits_on_connect:
                self._send_limits()
            missing = self._wait_fresh(dict.fromkeys(self._specs, 0), cfg.connect_timeout_s)
            if missing:
                raise DeviceTimeout(
                    f"{self.name}: no position broadcast within {cfg.connect_timeout_s} s from joint(s) "
                    + ", ".join(f"{n} (address {self._specs[n].address})" for n in missing)
                )
        except BaseException:
            self._shutdown_bus()
            raise

    def _close(self) -> None:
        self._reopen_pending = False
        self._shutdown_bus()

    def _shutdown_bus(self) -> None:
        notifier, bus = self._notifier, self._bus
        self._notifier = None
        self._bus = None
        if notifier is not None:
            notifier.stop(timeout=1.0)
        if bus is not None:
            try:
                bus.shutdown()
            except can.CanError as exc:
                log.warning("%s: error while shutting the CAN bus down: %s", self.name, exc)

    def _activate(self) -> None:
        self.set_control_mode(ControlMode.POSITION)

    def _recover(self) -> None:
        reopen = self._reopen_pending or self._needs_reopen
        if self._bus is None and not reopen:
            raise NotConnectedError(f"{self.name}: not connected")
        if reopen:
            # the receive path failed: an interface may stay wedged after that (python-can's slcan
            # keeps an undecodable byte in its buffer for good), so open it afresh
            log.warning("%s: receive errors since the bus was opened: reopening it", self.name)
            self._reopen_pending = True  # until a reopen succeeds
            self._shutdown_bus()
            try:
                self._start_bus()
            except DeviceError as exc:
                raise DeviceFault(f"{self.name}: cannot reopen the CAN interface: {exc}") from None
            self._reopen_pending = self._needs_reopen = False
            self.stats["reopened"] += 1
        with self._lock:
            since = dict(self._seq)
        self._send_bcast_policy()
        missing = self._wait_fresh(since, self.config.connect_timeout_s)
        if missing:
            raise DeviceFault(f"{self.name}: still no position data from joint(s) {', '.join(missing)}")
        with self._lock:
            faulted = sorted(self._faulted)
        if faulted:
            raise DeviceFault(f"{self.name}: board fault persists on {', '.join(faulted)}")
        log.info("%s: recovered, every joint is broadcasting again", self.name)

    # ------------------------------------------------------------------ receive path
    def _on_tick(self, t_s: float) -> None:
        if self._bus is not None and self._mode == "poll":
            self._drain()

    def poll(self) -> int:
        """Drain every frame waiting on the bus (poll mode); returns how many were handled."""
        if self._mode != "poll" or self._bus is None:
            return 0
        return self._drain()

    def _service(self) -> None:
        if self._mode == "poll" and self._bus is not None:
            self._drain()

    # ------------------------------------------------------------------ sending and polling
    def _send(self, frame: codec.Frame) -> None:
        bus = self._bus
        if bus is None:
            raise NotConnectedError(f"{self.name}: not connected")
        msg = CanFrame(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)
        try:
            bus.send(msg, timeout=SEND_TIMEOUT_S)
        except can.CanError as exc:
            self.stats["send_errors"] += 1
            self.fault(f"CAN send failed: {exc}")
            raise DeviceFault(f"{self.name}: CAN send failed: {exc}") from exc
        self.stats["frames_sent"] += 1

    def _request(self, name: str, command: Command, *args: int) -> PollingRequest:
        s = self.spec(name)
        return PollingRequest(s.address, s.axis, command, tuple(args), sender=self._host)

    def _send_request(self, req: PollingRequest) -> None:
        self._send(codec.encode_request(req))

    def _poll_many(self, requests: list[PollingRequest]) -> list[PollingReply]:
        """Send every request, wait for all replies (through the clock), resend the missing ones."""
        cfg = self.config
        results: dict[int, PollingReply] = {}
        pending = dict(enumerate(requests))
        for attempt in range(cfg.retries + 1):
            with self._lock:
                marker = self._reply_counter
            for req in pending.values():
                self._send_request(req)
            deadline = self.clock.now() + cfg.reply_timeout_s
            while True:
                self._service()
                with self._lock:
                    for i, req in list(pending.items()):
                        key = (req.address, int(req.command) | (codec.ODD_AXIS_BIT if req.axis else 0))
                        entry = self._replies.get(key)
                        if entry is not None and entry[0] > marker:
                            results[i] = entry[1]
                            del pending[i]
                if not pending or self.clock.now() >= deadline:
                    break
                self.clock.sleep(cfg.poll_step_s)
            if not pending:
                return [results[i] for i in range(len(requests))]
            if attempt < cfg.retries:
                self.stats["poll_retries"] += len(pending)
        self.stats["poll_timeouts"] += 1
        what = ", ".join(
            f"{req.command.name} to {self._slot_to_name.get((req.address, req.axis), '?')}" for req in pending.values()
        )
        raise DeviceTimeout(
            f"{self.name}: no reply after {cfg.retries + 1} attempts of {cfg.reply_timeout_s} s: {what}"
        )

    def _send_bcast_policy(self) -> None:
        for addr in self.config.addresses:
            axis = min(s.axis for s in self._specs.values() if s.address == addr)
            req = PollingRequest(addr, axis, Command.SET_BCAST_POLICY, (self.config.broadcast_mask,), self._host)
            self._send_request(req)

    def _send_limits(self) -> None:
        for name, s in self._specs.items():
            sc = self._scales[name]
            lo, hi = sorted((sc.deg_to_ticks(s.min_deg), sc.deg_to_ticks(s.max_deg)))
            self._send_request(self._request(name, Command.SET_MIN_POSITION, lo))
            self._send_request(self._request(name, Command.SET_MAX_POSITION, hi))
            self._send_request(self._request(name, Command.SET_MAX_VELOCITY, sc.speed_to_wire(s.max_speed_deg_s)))

    def _wait_fresh(self, since_seq: Mapping[str, int], timeout_s: float) -> list[str]:
        """Wait until every joint has a position newer than ``since_seq``; return those that don't."""
        deadline = self.clock.now() + timeout_s
        next_resend = self.clock.now() + RESEND_BCAST_EVERY_S
        while True:
            self._service()
            with self._lock:
                missing = [n for n in self._specs if self._seq[n] <= since_seq.get(n, 0)]
            now = self.clock.now()
            if not missing or now >= deadline:
                return missing
            if now >= next_resend:
                self._send_bcast_policy()
                next_resend = now + RESEND_BCAST_EVERY_S
            self.clock.sleep(self.config.poll_step_s)

    # ------------------------------------------------------------------ positions
    def read_encoder(self, name: str) -> Reading[float]:
        """Ask the board for the joint's encoder (GET_ENCODER_POSITION), with timeout and retries."""
        self.require_connected()
        self._service()
        (rep,) = self._poll_many([self._request(name, Command.GET_ENCODER_POSITION)])
        with self._lock:
            self._encoder_seq += 1
            seq = self._encoder_seq
        return Reading(self._scales[name].ticks_to_deg(rep.args[0]), self.clock.now(), seq)

    # ------------------------------------------------------------------ commands
    def _refuse_faulted(self, names: list[str]) -> None:
        with self._lock:
            broken = [n for n in names if n in self._faulted]
        if broken:
            self.stats["fault_refusals"] += 1
            raise DeviceFault(f"{self.name}: refusing to move joint(s) whose board reports a fault: "
                              f"{', '.join(broken)}")

    def move_to(
        self,
        targets_deg: Mapping[str, float],
        speeds_deg_s: Mapping[str, float] | float | None = None,
        *,
        verify: bool | None = None,
    ) -> None:
        """Start a position move of each named joint (non-blocking); every target is checked first."""
        checked = self._checked_moves(targets_deg, speeds_deg_s)
        plan = [(n, self._scales[n].deg_to_ticks(t), self._scales[n].speed_to_wire(v)) for n, t, v in checked]
        if not plan:
            return
        self._check_can_move([p[0] for p in plan])
        for name, ticks, wire in plan:
            self._send_request(self._request(name, Command.POSITION_MOVE, ticks, wire))
        self.stats["moves"] += 1
        if self.config.verify_commands if verify is None else verify:
            self._verify_targets(plan)


    def _verify_targets(self, plan: list[tuple[str, int, int]]) -> None:
        todo = list(plan)
        for attempt in range(self.config.retries + 1):
            replies = self._poll_many([self._request(n, Command.GET_DESIRED_POSITION) for n, _, _ in todo])
            wrong = [p for p, rep in zip(todo, replies, strict=True) if rep.args[0] != p[1]]
            if not wrong:
                return
            if attempt == self.config.retries:
                break
            self.stats["resent_commands"] += len(wrong)
            for name, ticks, wire in wrong:
                self._send_request(self._request(name, Command.POSITION_MOVE, ticks, wire))
            todo = wrong
        raise DeviceFault(
            f"{self.name}: board did not take the move of joint(s) {', '.join(p[0] for p in wrong)} "
            f"after {self.config.retries + 1} attempts"
        )

    def move_direct(self, targets_deg: Mapping[str, float]) -> None:
        """Stream position-direct set points (SET_COMMAND_POSITION) to joints in DIRECT mode.

        Each step is refused (or clamped) when it lies outside the joint limits or implies a speed
        over the joint's limit, judged from the previous set point (or the measured position) over
        the time elapsed since it, but never less than 10 ms.
        """
        for n, t in self._checked_direct(targets_deg, self._modes, self._resolution_deg):
            self._send_request(self._request(n, Command.SET_COMMAND_POSITION, self._scales[n].deg_to_ticks(t)))


    def motion_done(self, names: Iterable[str] | None = None) -> bool:
        """True when every named joint (all by default) reports MOTION_DONE."""
        self.require_connected()
        wanted = self._check_names(names)
        self._service()
        replies = self._poll_many([self._request(n, Command.MOTION_DONE) for n in wanted])
        return all(rep.args[0] != 0 for rep in replies)

    def stop(self, names: Iterable[str] | None = None) -> None:
        """STOP_TRAJECTORY to each named joint, repeated ``stop_repeats`` times (a stop must get through)."""
        self.require_connected()
        wanted = self._check_names(names)
        self._service()
        error: DeviceError | None = None
        for _ in range(self.config.stop_repeats):
            for n in wanted:
                try:
                    self._send_request(self._request(n, Command.STOP_TRAJECTORY))
                except DeviceError as exc:
                    error = exc
        with self._lock:
            for n in wanted:
                self._direct_last.pop(n, None)
        self.stats["stops"] += 1
        if error is not None:
            raise error

    def set_control_mode(self, mode: ControlMode | int, names: Iterable[str] | None = None) -> None:
        """SET_CONTROL_MODE on each named joint; with ``verify_commands`` read back and resend."""
        self.require_connected()
        mode = self._control_mode_of(mode)
        wanted = self._check_names(names)
        self._service()
        todo = list(wanted)
        for attempt in range(self.config.retries + 1):
            for n in todo:
                self._send_request(self._request(n, Command.SET_CONTROL_MODE, int(mode)))
            if not self.config.verify_commands:
                break
            replies = self._poll_many([self._request(n, Command.GET_CONTROL_MODE) for n in todo])
            todo = [n for n, rep in zip(todo, replies, strict=True) if rep.args[0] != mode]
            if not todo:
                break
            if attempt == self.config.retries:
                raise DeviceFault(f"{self.name}: joint(s) {', '.join(todo)} did not enter {mode.name} mode")
            self.stats["resent_commands"] += len(todo)
        for n in wanted:
            self._modes[n] = mode
            self._direct_last.pop(n, None)

    def control_mode(self, name: str) -> ControlMode:
        self.require_connected()
        self._service()
        (rep,) = self._poll_many([self._request(name, Command.GET_CONTROL_MODE)])
        try:
            return ControlMode(rep.args[0])
        except ValueError:
            raise ProtocolError(
                f"{self.name}: joint '{name}' reports unknown control mode 0x{rep.args[0]:02X}"
            ) from None
