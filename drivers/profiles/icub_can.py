"""The iCub's joint placement on CAN (board address, axis), as the built-in ``sim`` profile gives it.

The head as in icub_head.ini (CanAddresses 1 2 3), the torso (yaw, roll, pitch, YARP order) on 4-5
and the left arm on 6-9; the profile's ``[joints.<part>]`` tables are the one place it is written.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from drivers.can_joints.bus import CanJointsConfig, ConfigError, JointSpec
from drivers.can_joints.units import DEFAULT_TICKS_PER_DEG

SIM_PROFILE = Path(__file__).resolve().parent / "sim.toml"


def address_map(profile_toml: Path = SIM_PROFILE) -> dict[str, tuple[int, int]]:
    """Joint -> (board address, axis) of every ``can_joints`` section of a profile, in file order."""
    raw = tomllib.loads(profile_toml.read_text(encoding="utf-8"))
    out: dict[str, tuple[int, int]] = {}
    for part in raw.get("joints", {}).values():
        if part.get("type") == "can_joints":
            for name, spec in part.get("joints", {}).items():
                out[name] = (int(spec["address"]), int(spec["axis"]))
    return out


HUMANOID_ADDRESS_MAP: dict[str, tuple[int, int]] = address_map()


def humanoid_can_config(
    names: Iterable[str],
    limits_deg: Mapping[str, tuple[float, float]],
    max_speed_deg_s: Mapping[str, float],
    *,
    encoder_ticks_per_deg: float = DEFAULT_TICKS_PER_DEG,
    zero_deg: Mapping[str, float] | None = None,
    **config_kwargs: Any,
) -> CanJointsConfig:
    """A config for some of the humanoid's joints on the :data:`HUMANOID_ADDRESS_MAP` placement."""
    joints = {}
    for n in names:
        if n not in HUMANOID_ADDRESS_MAP:
            raise ConfigError(f"can_joints.joints.{n}: no CAN address for this joint")
        addr, axis = HUMANOID_ADDRESS_MAP[n]
        lo, hi = limits_deg[n]
        joints[n] = JointSpec(addr, axis, float(lo), float(hi), float(max_speed_deg_s[n]),
                              encoder_ticks_per_deg, float((zero_deg or {}).get(n, 0.0)))
    return CanJointsConfig(joints=joints, **config_kwargs)


def head_torso_config(
    limits_deg: Mapping[str, tuple[float, float]], max_speed_deg_s: Mapping[str, float], **kwargs: Any
) -> CanJointsConfig:
    """The head and torso joints (every mapped joint but the arm's ``l_*``)."""
    names = [n for n in HUMANOID_ADDRESS_MAP if not n.startswith("l_")]
    return humanoid_can_config(names, limits_deg, max_speed_deg_s, **kwargs)
