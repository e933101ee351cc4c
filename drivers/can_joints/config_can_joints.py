"""The ``can_joints`` device config: the python-can bus, the joint map and the driver's knobs, checked.

``CanJointsConfig.from_dict`` reads a profile's ``[joints.<part>]`` table (types through
:mod:`drivers.validation`); ``__post_init__`` checks ranges and the wire format. Registered here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from drivers.base import LimitError
from drivers.can_joints import codec
from drivers.can_joints.units import DEFAULT_TICKS_PER_DEG, JointScale
from drivers.joints.limits import LIMIT_POLICIES
from drivers.profile import fill_joint_tables, register_device_type
from drivers.validation import check_table, device_table

RECEIVE_MODES = ("auto", "thread", "poll")


class ConfigError(ValueError):
    """A ``can_joints`` configuration field is invalid; the message names the field."""


# ---------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class JointSpec:
    """Where a joint lives on the bus and what it may do."""

    address: int
    axis: int
    min_deg: float
    max_deg: float
    max_speed_deg_s: float
    encoder_ticks_per_deg: float = DEFAULT_TICKS_PER_DEG
    zero_deg: float = 0.0

    @property
    def scale(self) -> JointScale:
        return JointScale(self.encoder_ticks_per_deg, self.zero_deg)


@dataclass(frozen=True)
class CanJointsConfig:
    """Everything the driver needs: the python-can bus, the joint map and the behaviour knobs."""

    joints: Mapping[str, JointSpec]
    interface: str = "virtual"
    channel: str = "can0"
    bitrate: int = 1_000_000
    bus_kwargs: Mapping[str, Any] = field(default_factory=dict)
    host_address: int = codec.HOST_ADDRESS
    stale_after_s: float = 0.05
    limit_policy: str = "refuse"
    # positions and STATUS, as the standard iCub configs (broadcast_pos, broadcast_fault)
    broadcast_mask: int = codec.BCAST_POSITION | codec.bcast_bit(codec.PeriodicType.STATUS)
    status_timeout_s: float = 6.0  # BCAST_STATUS_TIMEOUT: a board's STATUS older than this is reported
    reply_timeout_s: float = 0.02
    retries: int = 5
    poll_step_s: float = 0.001
    connect_timeout_s: float = 1.0
    receive: str = "auto"
    verify_commands: bool = True
    send_limits_on_connect: bool = True
    stop_repeats: int = 3

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.joints)

    @property
    def addresses(self) -> tuple[int, ...]:
        return tuple(sorted({s.address for s in self.joints.values()}))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "can_joints") -> CanJointsConfig:
        """Build from a parsed TOML table; every error names ``where`` and the field."""
        return _from_dict(cls, data, where)


def _err(where: str, fld: str, problem: str) -> ConfigError:
    return ConfigError(f"{where}.{fld}: {problem}")


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


_DEFAULT_WHERE = "can_joints"


def _validate(cfg: CanJointsConfig, where: str = _DEFAULT_WHERE) -> None:
    if not isinstance(cfg.joints, Mapping) or not cfg.joints:
        raise _err(where, "joints", "must map at least one joint name to its spec")
    if not isinstance(cfg.interface, str) or not cfg.interface:
        raise _err(where, "interface", f"must be a python-can interface name, got {cfg.interface!r}")
    if not _is_int(cfg.bitrate) or cfg.bitrate <= 0:
        raise _err(where, "bitrate", f"must be a positive integer, got {cfg.bitrate!r}")
    if not isinstance(cfg.bus_kwargs, Mapping):
        raise _err(where, "bus_kwargs", "must be a table of python-can keyword arguments")
    if not _is_int(cfg.host_address) or not 0 <= cfg.host_address <= codec.MAX_ADDRESS:
        raise _err(where, "host_address", f"must be 0..15, got {cfg.host_address!r}")
    for fld in ("stale_after_s", "reply_timeout_s", "poll_step_s", "connect_timeout_s", "status_timeout_s"):
        v = getattr(cfg, fld)
        if not _is_num(v) or v <= 0:
            raise _err(where, fld, f"must be a positive number of seconds, got {v!r}")
    if cfg.limit_policy not in LIMIT_POLICIES:
        raise _err(where, "limit_policy", f"must be one of {', '.join(LIMIT_POLICIES)}, got {cfg.limit_policy!r}")
    if cfg.receive not in RECEIVE_MODES:
        raise _err(where, "receive", f"must be one of {', '.join(RECEIVE_MODES)}, got {cfg.receive!r}")
    if not _is_int(cfg.broadcast_mask) or not 0 <= cfg.broadcast_mask <= 0x7FFFFFFF:
        raise _err(where, "broadcast_mask", f"must be a non-negative int32, got {cfg.broadcast_mask!r}")
    if not cfg.broadcast_mask & codec.BCAST_POSITION:
        raise _err(where, "broadcast_mask", "must enable the POSITION broadcast (bit 0)")
    for fld in ("retries", "stop_repeats"):
        v = getattr(cfg, fld)
        if not _is_int(v) or v < (0 if fld == "retries" else 1):
            raise _err(where, fld, f"must be an integer >= {0 if fld == 'retries' else 1}, got {v!r}")
    for fld in ("verify_commands", "send_limits_on_connect"):
        if not isinstance(getattr(cfg, fld), bool):
            raise _err(where, fld, f"must be true or false, got {getattr(cfg, fld)!r}")
    slots: dict[tuple[int, int], str] = {}
    for name, spec in cfg.joints.items():
        jw = f"joints.{name}"
        if not isinstance(name, str) or not name:
            raise _err(where, "joints", f"joint names must be non-empty strings, got {name!r}")
        if not isinstance(spec, JointSpec):
            raise _err(where, jw, f"must be a JointSpec, got {type(spec).__name__}")
        if not _is_int(spec.address) or not 1 <= spec.address <= codec.MAX_ADDRESS:
            raise _err(where, f"{jw}.address", f"must be a board address 1..15, got {spec.address!r}")
        if spec.address == cfg.host_address:
            raise _err(where, f"{jw}.address", f"{spec.address} is the host's own address")
        if spec.axis not in (0, 1) or not _is_int(spec.axis):
            raise _err(where, f"{jw}.axis", f"must be 0 or 1, got {spec.axis!r}")
        other = slots.get((spec.address, spec.axis))
        if other is not None:
            raise _err(where, f"{jw}", f"address {spec.address} axis {spec.axis} is already joint '{other}'")
        slots[(spec.address, spec.axis)] = name
        for fld in ("min_deg", "max_deg", "max_speed_deg_s", "encoder_ticks_per_deg", "zero_deg"):
            if not _is_num(getattr(spec, fld)):
                raise _err(where, f"{jw}.{fld}", f"must be a finite number, got {getattr(spec, fld)!r}")
        if spec.min_deg >= spec.max_deg:
            raise _err(where, f"{jw}.max_deg", f"must exceed min_deg ({spec.max_deg} <= {spec.min_deg})")
        if spec.max_speed_deg_s <= 0:
            raise _err(where, f"{jw}.max_speed_deg_s", f"must be positive, got {spec.max_speed_deg_s}")
        if spec.encoder_ticks_per_deg == 0:
            raise _err(where, f"{jw}.encoder_ticks_per_deg", "must not be zero")
        scale = spec.scale
        try:
            scale.deg_to_ticks(spec.min_deg)
            scale.deg_to_ticks(spec.max_deg)
            scale.speed_to_wire(spec.max_speed_deg_s)
        except LimitError as exc:
            raise _err(where, jw, f"limits do not fit the wire format ({exc})") from None


def _from_dict(cls, data: Mapping[str, Any], where: str) -> CanJointsConfig:
    # bus-wide defaults of the joints' encoder scale and zero, beside the config's own fields
    extra = (("joints", Any, None), ("encoder_ticks_per_deg", float, DEFAULT_TICKS_PER_DEG), ("zero_deg", float, 0.0))
    kwargs = device_table(cls, data, where, "can_joints", skip=("joints",), extra=extra, error=ConfigError)
    defaults = {"encoder_ticks_per_deg": kwargs.pop("encoder_ticks_per_deg", DEFAULT_TICKS_PER_DEG),
                "zero_deg": kwargs.pop("zero_deg", 0.0)}
    joints_raw = kwargs.pop("joints", None)
    if not isinstance(joints_raw, Mapping) or not joints_raw:
        raise _err(where, "joints", "must be a table of joints (name -> {address, axis, min_deg, ...})")
    joints: dict[str, JointSpec] = {}
    for name, jd in joints_raw.items():
        jw = f"joints.{name}"
        if not isinstance(jd, Mapping):
            raise _err(where, jw, f"must be a table, got {jd!r}")
        joints[str(name)] = JointSpec(**{**defaults, **check_table(JointSpec, jd, where, prefix=jw, error=ConfigError)})
    try:
        return cls(joints=joints, **kwargs)
    except ConfigError as exc:
        # re-point the message at the caller's table (file, section)
        msg = str(exc)
        if msg.startswith(_DEFAULT_WHERE + "."):
            msg = where + msg[len(_DEFAULT_WHERE) :]
        raise ConfigError(msg) from None


register_device_type("can_joints", CanJointsConfig, "drivers.can_joints:JointBus", kind="joints",
                     fill_limits=fill_joint_tables, replace=True)
