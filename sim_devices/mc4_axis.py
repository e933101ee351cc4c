"""An emulated MC4 board's state and its per-axis polling commands: modes, moves, limits, encoders, PIDs.

Written from the reference facts (robot-facts.md, the iCub CAN protocol), never from the driver's codec.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import can

from sim_devices import icub_can_wire as w
from sim_devices.plant import JointPlant

INT16_MAX, INT32_MIN, INT32_MAX = 2**15 - 1, -(2**31), 2**31 - 1
WIRE_SPEED_TICKS_PER_S = 10.0  # unit of the POSITION_MOVE / MAX_VELOCITY speed field (the host divides by 10)
DEFAULT_VEL_SHIFT = 4  # VELOCITY broadcasts carry ticks/ms scaled by 2**shift (SET_VEL_SHIFT)


@dataclass(frozen=True, slots=True)
class AxisScale:
    """YARP ControlBoardHelper's conversion (robot-facts 2.4): ticks = (deg + zero) * encoder."""

    encoder: float
    zero_deg: float

    def ticks(self, deg: float) -> int:
        if not math.isfinite(deg):
            return INT32_MAX
        return max(INT32_MIN, min(INT32_MAX, round((deg + self.zero_deg) * self.encoder)))

    def deg(self, ticks: int) -> float:
        return ticks / self.encoder - self.zero_deg

    def deg_s(self, wire_speed: int) -> float:
        return abs(wire_speed) * WIRE_SPEED_TICKS_PER_S / abs(self.encoder)

    def ticks_per_ms(self, deg_s: float) -> float:
        return deg_s * self.encoder / 1000.0


@dataclass
class Axis:
    name: str
    plant_name: str
    scale: AxisScale
    mode: int = w.IDLE
    desired_ticks: int | None = None
    min_ticks: int = INT32_MIN
    max_ticks: int = INT32_MAX
    max_speed_wire: int = INT16_MAX
    faults: int = 0  # STATUS fault bits; non-zero puts the axis in hwFault mode
    interaction: int = 0  # 0 stiff, 1 compliant
    desired_speed_wire: int = 0
    motor_params: dict[int, int] = field(default_factory=dict)
    pids: dict[int, tuple[int, int, int]] = field(default_factory=dict)
    last_speed: float = 0.0


@dataclass
class Board:
    address: int
    axes: dict[int, Axis] = field(default_factory=dict)
    bcast_mask: int = 0
    next_bcast_t: float = 0.0
    silenced: bool = False
    silent_until: float = -math.inf
    position_id: int = 0
    # the last POSITION frame and the ticks it carries: a board whose joints stand still sends the
    # same frame again (the bus copies it for every receiver)
    last_ticks: tuple[int, int] | None = None
    last_frame: can.Message | None = None
    last_status: bytes | None = None
    next_status_t: float = 0.0
    vel_shift: int = DEFAULT_VEL_SHIFT
    rx_errors: int = 0

    def __post_init__(self) -> None:
        self.position_id = w.periodic_id(self.address, w.POSITION)


class AxisCommands:
    """The polling commands addressed to one axis, acting on the plant; ``counts`` are the emulator's."""

    def __init__(self, plant: JointPlant, counts: Counter[str]) -> None:
        self.plant = plant
        self.counts = counts

    def ticks(self, ax: Axis | None) -> int:
        """The axis' encoder now (0 for a board's missing second axis)."""
        if ax is None:
            return 0
        return ax.scale.ticks(self.plant.joint_position_deg(ax.plant_name))

    def _current_ticks(self, ax: Axis) -> int:
        return self.ticks(ax)

    def _h_set_mode(self, ax: Axis, args: tuple[int, ...]) -> None:
        mode = args[0]
        if mode not in w.KNOWN_MODES:
            self.counts["bad_control_mode"] += 1
            return None
        if ax.faults:
            self.counts["moves_ignored_fault"] += 1
            return None
        if mode != ax.mode:
            if mode in (w.IDLE, w.FORCE_IDLE):
                self.plant.stop_joint(ax.plant_name)
            ax.desired_ticks = self._current_ticks(ax)
        ax.mode = mode
        return None

    def _h_get_mode(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (w.HW_FAULT if ax.faults else ax.mode,)

    def _clamp(self, ax: Axis, ticks: int) -> int:
        return min(max(ticks, ax.min_ticks), ax.max_ticks)

    def _h_position_move(self, ax: Axis, args: tuple[int, ...]) -> None:
        if ax.mode != w.POSITION_MODE:
            self.counts["moves_ignored_mode"] += 1
            return None
        ticks, speed = self._clamp(ax, args[0]), min(abs(args[1]), ax.max_speed_wire)
        if speed == 0:
            self.counts["moves_ignored_speed"] += 1
            return None
        ax.desired_ticks = ticks
        self.plant.set_joint_target_deg(ax.plant_name, ax.scale.deg(ticks), ax.scale.deg_s(speed))
        return None

    def _h_command_position(self, ax: Axis, args: tuple[int, ...]) -> None:
        if ax.mode != w.DIRECT_MODE:
            self.counts["moves_ignored_mode"] += 1
            return None
        ticks = self._clamp(ax, args[0])
        ax.desired_ticks = ticks
        speed = None if ax.max_speed_wire >= INT16_MAX else ax.scale.deg_s(ax.max_speed_wire)
        self.plant.set_joint_target_deg(ax.plant_name, ax.scale.deg(ticks), speed)
        return None

    def _h_stop(self, ax: Axis, args: tuple[int, ...]) -> None:
        self.plant.stop_joint(ax.plant_name)
        ax.desired_ticks = self._current_ticks(ax)
        return None

    def _speed_ticks_per_ms(self, ax: Axis) -> int:
        v = round(ax.scale.ticks_per_ms(self.plant.joint_velocity_deg_s(ax.plant_name)))
        return max(-INT16_MAX - 1, min(INT16_MAX, v))

    def _h_get_encoder(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (self._current_ticks(ax), self._speed_ticks_per_ms(ax))

    def _h_get_desired(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (self._current_ticks(ax) if ax.desired_ticks is None else ax.desired_ticks,)

    def _h_motion_done(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (0 if self.plant.joint_moving(ax.plant_name) else 1,)

    def _h_set_min(self, ax: Axis, args: tuple[int, ...]) -> None:
        ax.min_ticks = args[0]

    def _h_set_max(self, ax: Axis, args: tuple[int, ...]) -> None:
        ax.max_ticks = args[0]

    def _h_set_max_vel(self, ax: Axis, args: tuple[int, ...]) -> None:
        ax.max_speed_wire = max(1, min(abs(args[0]), INT16_MAX))

    def _h_get_min(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (ax.min_ticks,)

    def _h_get_max(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (ax.max_ticks,)

    def _h_get_max_vel(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (ax.max_speed_wire,)

    def _h_get_pid_error(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        if ax.desired_ticks is None or ax.mode in (w.IDLE, w.FORCE_IDLE, w.HW_FAULT):
            return (0,)
        err = ax.desired_ticks - self._current_ticks(ax)
        return (max(-INT16_MAX - 1, min(INT16_MAX, err)),)

    def _h_get_calibration_status(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (1,)  # absolute encoders: calibrated from power-up

    def _h_get_error_status(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (ax.faults,)

    def _h_get_encoder_velocity(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        v = ax.scale.ticks_per_ms(self.plant.joint_velocity_deg_s(ax.plant_name))
        return (self._speed_ticks_per_ms(ax), max(-INT16_MAX - 1, min(INT16_MAX, round(v - ax.last_speed))))

    def _h_set_desired_velocity(self, ax: Axis, args: tuple[int, ...]) -> None:
        ax.desired_speed_wire = args[0]

    def _h_get_desired_velocity(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (ax.desired_speed_wire,)

    def _h_set_interaction(self, ax: Axis, args: tuple[int, ...]) -> None:
        if args[0] in (0, 1):
            ax.interaction = args[0]

    def _h_get_interaction(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (ax.interaction,)

    def _h_set_motor_param(self, ax: Axis, args: tuple[int, ...]) -> None:
        ax.motor_params[args[0]] = args[1]

    def _h_get_motor_param(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        return (args[0], ax.motor_params.get(args[0], 0))

    def _h_set_pid(self, ax: Axis, args: tuple[int, ...]) -> None:
        ax.pids[args[0]] = (args[1], args[2], args[3])

    def _h_get_pid(self, ax: Axis, args: tuple[int, ...]) -> tuple[int, ...]:
        # MC4 position-loop defaults (kp, kd, ki) until the host sets them
        return (args[0], *ax.pids.get(args[0], (32, 50, 0)))


HANDLERS = {
    w.SET_CONTROL_MODE: AxisCommands._h_set_mode,
    w.GET_CONTROL_MODE: AxisCommands._h_get_mode,
    w.POSITION_MOVE: AxisCommands._h_position_move,
    w.SET_COMMAND_POSITION: AxisCommands._h_command_position,
    w.STOP_TRAJECTORY: AxisCommands._h_stop,
    w.GET_ENCODER_POSITION: AxisCommands._h_get_encoder,
    w.GET_DESIRED_POSITION: AxisCommands._h_get_desired,
    w.MOTION_DONE: AxisCommands._h_motion_done,
    w.SET_MIN_POSITION: AxisCommands._h_set_min,
    w.SET_MAX_POSITION: AxisCommands._h_set_max,
    w.SET_MAX_VELOCITY: AxisCommands._h_set_max_vel,
    w.GET_MIN_POSITION: AxisCommands._h_get_min,
    w.GET_MAX_POSITION: AxisCommands._h_get_max,
    w.GET_MAX_VELOCITY: AxisCommands._h_get_max_vel,
    w.GET_PID_ERROR: AxisCommands._h_get_pid_error,
    w.GET_CALIBRATION_STATUS: AxisCommands._h_get_calibration_status,
    w.GET_ERROR_STATUS: AxisCommands._h_get_error_status,
    w.GET_ENCODER_VELOCITY: AxisCommands._h_get_encoder_velocity,
    w.SET_DESIRED_VELOCITY: AxisCommands._h_set_desired_velocity,
    w.GET_DESIRED_VELOCITY: AxisCommands._h_get_desired_velocity,
    w.SET_INTERACTION_MODE: AxisCommands._h_set_interaction,
    w.GET_INTERACTION_MODE: AxisCommands._h_get_interaction,
    w.SET_MOTOR_PARAM: AxisCommands._h_set_motor_param,
    w.GET_MOTOR_PARAM: AxisCommands._h_get_motor_param,
    w.SET_PID: AxisCommands._h_set_pid,
    w.GET_PID: AxisCommands._h_get_pid,
}
