"""Device profiles: one TOML file says which devices a workcell has, on which wires, with which limits.

More in ``docs/modules.md`` (section ``drivers.profile``).
"""

from __future__ import annotations

import copy
import importlib
import logging
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from drivers.description.urdf import DescriptionFiles, UrdfError, resolve_description_file
from drivers.profile_overrides import OverrideError, apply_overrides
from drivers.validation import check_table, check_value, construct, show

log = logging.getLogger(__name__)

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"

_PLACEHOLDER = re.compile(r"\$\{sim\.([A-Za-z_][A-Za-z0-9_]*)\}")


class ProfileError(ValueError):
    """A profile that cannot be used; the message is one line naming file, section and field."""


# --------------------------------------------------------------------------------------------------
# joint limits


@dataclass(frozen=True, slots=True)
class JointLimits:
    """Position, velocity, acceleration and jerk limits of one joint (degrees, seconds)."""

    min_deg: float
    max_deg: float
    max_speed_deg_s: float
    max_accel_deg_s2: float
    max_jerk_deg_s3: float

    def validate(self) -> None:
        for name in ("min_deg", "max_deg", "max_speed_deg_s", "max_accel_deg_s2", "max_jerk_deg_s3"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: expected a finite number, got {getattr(self, name)}")
        if not self.min_deg < self.max_deg:
            raise ValueError(f"min_deg, max_deg: expected min_deg < max_deg, got [{self.min_deg}, {self.max_deg}]")
        for name in ("max_speed_deg_s", "max_accel_deg_s2", "max_jerk_deg_s3"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")

    def contains(self, deg: float) -> bool:
        return self.min_deg <= deg <= self.max_deg


# --------------------------------------------------------------------------------------------------
# tables -> dataclasses


_show = show


def convert_value(value: Any, tp: Any, path: str) -> Any:
    """Check ``value`` (from TOML) against the type hint ``tp``; returns the converted value.

    ``path`` names the field in errors (``ValueError("<path>: expected ..., got ...")``).
    """
    return check_value(value, tp, path, "profile")


def from_table(cls: type, table: Mapping[str, Any], where: str = "") -> Any:
    """Build the dataclass ``cls`` from a TOML table: fields by name, checked against their type hints.

    Unknown keys and missing required fields are refused; ``validate()`` runs afterwards if the class
    has one. Errors are ``ValueError("<where> <field>: ...")``.
    """
    prefix = f"{where} " if where and not where.endswith((".", " ")) else where
    kwargs = check_table(cls, table, where, style="profile")
    try:
        return construct(cls, kwargs)
    except ValueError as exc:  # checks in __post_init__ and validate()
        raise ValueError(f"{prefix}{exc}") from None


# --------------------------------------------------------------------------------------------------
# the device type registry


def resolve_dotted(spec: str | Any) -> Any:
    """``"package.module:attr"`` -> the object (anything else is returned as is)."""
    if not isinstance(spec, str):
        return spec
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ValueError(f"expected 'module:attribute', got {spec!r}")
    module = importlib.import_module(module_name)
    try:
        obj = module
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ValueError(f"{module_name} has no attribute {attr!r}") from None
    return obj


Kind = Literal["joints", "placer", "camera"]


@dataclass(frozen=True)
class DeviceType:
    """A device type of the registry: how a profile table becomes a config, and a config a device."""

    name: str
    kind: Kind
    config: str | type
    device: str | Callable | None = None
    #: ``build(config, *, name, clock) -> Device``; default ``device(config, clock)``
    build: str | Callable | None = None
    #: ``fill_limits(table, limits, where) -> joint names``: copies ``[limits]`` into the raw table
    fill_limits: Callable[[dict, Mapping[str, JointLimits], str], list[str]] | None = None

    def config_class(self) -> type:
        return resolve_dotted(self.config)

    def parse(self, table: Mapping[str, Any], where: str) -> Any:
        cls = self.config_class()
        from_dict = getattr(cls, "from_dict", None)
        if callable(from_dict):
            try:
                return from_dict(dict(table), where=where)
            except TypeError as exc:
                if "where" not in str(exc):
                    raise
                return from_dict(dict(table))
        return from_table(cls, table, where)

    def create(self, config: Any, *, name: str, clock: Any) -> Any:
        if self.build is not None:
            return resolve_dotted(self.build)(config, name=name, clock=clock)
        if self.device is None:
            raise ValueError(f"device type {self.name!r} has neither a device class nor a builder")
        return resolve_dotted(self.device)(config, clock)


_REGISTRY: dict[str, DeviceType] = {}
# each built-in device's config module registers its type; imported on first use of the registry
BUILTIN_CONFIG_MODULES = (
    "drivers.can_joints.config_can_joints",
    "drivers.dynamixel.config_dynamixel",
    "drivers.katana.config_katana",
    "drivers.camera.config",
)
_builtins_loaded = False


def _registry() -> dict[str, DeviceType]:
    global _builtins_loaded
    if not _builtins_loaded:
        _builtins_loaded = True
        for module in BUILTIN_CONFIG_MODULES:
            importlib.import_module(module)
    return _REGISTRY


def register_device_type(
    name: str,
    config: str | type,
    device: str | Callable | None = None,
    *,
    kind: Kind,
    build: str | Callable | None = None,
    fill_limits: Callable | None = None,
    replace: bool = False,
) -> DeviceType:
    """Register a device ``type`` for profiles. ``config``/``device``/``build`` may be ``"module:attr"``."""
    if kind not in ("joints", "placer", "camera"):
        raise ValueError(f"kind must be joints, placer or camera, got {kind!r}")
    if name in _REGISTRY and not replace:
        raise ValueError(f"device type {name!r} is already registered")
    dt = DeviceType(name, kind, config, device, build, fill_limits)
    _REGISTRY[name] = dt
    return dt


def device_types() -> dict[str, DeviceType]:
    return dict(_registry())


def _check_same(table: dict, key: str, value: Any, where: str, limit_where: str) -> None:
    if key not in table:
        table[key] = value
    elif not isinstance(table[key], (int, float)) or isinstance(table[key], bool):
        return  # the device's own parser reports the type error
    elif not math.isclose(float(table[key]), float(value), rel_tol=1e-9, abs_tol=1e-9):
        raise ValueError(f"{where} {key}: {table[key]} differs from {limit_where} {value}; give each limit once")


def fill_joint_tables(table: dict, limits: Mapping[str, JointLimits], where: str) -> list[str]:
    """CAN and Dynamixel buses: ``joints.<name>`` tables get min_deg, max_deg and max_speed_deg_s."""
    joints = table.get("joints")
    if not isinstance(joints, dict):
        return []
    for jname, jt in joints.items():
        if jname in limits and isinstance(jt, dict):
            lim = limits[jname]
            w = f"{where} joints.{jname}"
            lw = f"[limits.{jname}]"
            _check_same(jt, "min_deg", lim.min_deg, w, lw + " min_deg")
            _check_same(jt, "max_deg", lim.max_deg, w, lw + " max_deg")
            _check_same(jt, "max_speed_deg_s", lim.max_speed_deg_s, w, lw + " max_speed_deg_s")
    return [str(k) for k in joints]


def fill_katana(table: dict, limits: Mapping[str, JointLimits], where: str) -> list[str]:
    motors = [m for m in limits if m.startswith("katana_")]
    given = table.get("limits_deg")
    if given is None:
        table["limits_deg"] = {m: [limits[m].min_deg, limits[m].max_deg] for m in motors}
    elif isinstance(given, dict):
        for m in motors:
            if m not in given:
                given[m] = [limits[m].min_deg, limits[m].max_deg]
            elif given[m] != [limits[m].min_deg, limits[m].max_deg]:
                raise ValueError(f"{where} limits_deg.{m}: {given[m]} differs from [limits.{m}] "
                                 f"[{limits[m].min_deg}, {limits[m].max_deg}]; give each limit once")
    if table.get("max_speed_deg_s") is None:
        table["max_speed_deg_s"] = {m: limits[m].max_speed_deg_s for m in motors}
    return [m for m in motors if m != "katana_gripper"]


# --------------------------------------------------------------------------------------------------
# the profile


@dataclass
class DeviceSection:
    """One device table of a profile: ``section`` is its TOML name (``"joints.head"``)."""

    section: str
    name: str
    type: str
    table: dict
    label: str  # "profile sim.toml" for messages

    @property
    def where(self) -> str:
        return f"{self.label}: [{self.section}]"

    @property
    def device_type(self) -> DeviceType:
        return _registry()[self.type]

    def placeholders(self) -> list[tuple[str, str]]:
        """(field path, endpoint key) of every ``${sim.<key>}`` in the table."""
        out: list[tuple[str, str]] = []

        def walk(v: Any, path: str) -> None:
            if isinstance(v, str):
                out.extend((path, m.group(1)) for m in _PLACEHOLDER.finditer(v))
            elif isinstance(v, dict):
                for k, x in v.items():
                    walk(x, f"{path}.{k}" if path else str(k))
            elif isinstance(v, list):
                for i, x in enumerate(v):
                    walk(x, f"{path}[{i}]")

        walk(self.table, "")
        return out

    def resolved_table(self, endpoints: Mapping[str, Any] | None) -> dict:
        def sub(v: Any, path: str) -> Any:
            if isinstance(v, str) and "${" in v:
                if endpoints is None:
                    return v
                whole = _PLACEHOLDER.fullmatch(v)
                for m in _PLACEHOLDER.finditer(v):
                    if m.group(1) not in endpoints:
                        known = ", ".join(sorted(endpoints)) or "none"
                        raise ProfileError(f"{self.where} {path}: the simulated host gives no endpoint "
                                           f"{m.group(1)!r} (it gives: {known})")
                if whole:
                    return endpoints[whole.group(1)]
                return _PLACEHOLDER.sub(lambda m: str(endpoints[m.group(1)]), v)
            if isinstance(v, dict):
                return {k: sub(x, f"{path}.{k}" if path else str(k)) for k, x in v.items()}
            if isinstance(v, list):
                return [sub(x, f"{path}[{i}]") for i, x in enumerate(v)]
            return v

        return sub(self.table, "")

    def config(self, endpoints: Mapping[str, Any] | None = None) -> Any:
        """The device's config object, with the simulated host's endpoints substituted."""
        table = self.resolved_table(endpoints)
        dt = self.device_type
        try:
            return dt.parse(table, self.where)
        except ProfileError:
            raise
        except ImportError as exc:
            raise ProfileError(f"{self.where} type: device type {self.type!r} cannot be loaded ({exc})") from None
        except (ValueError, TypeError, KeyError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            if msg.startswith(self.where + "."):  # "<where>.<field>: ..." from a device's own parser
                msg = f"{self.where} {msg[len(self.where) + 1:]}"
            if msg.startswith(self.where):
                raise ProfileError(msg) from None
            raise ProfileError(f"{self.where} {msg}") from None


@dataclass
class Profile:
    """A parsed, validated device profile (see the module docstring for the layout)."""

    name: str
    path: Path | None
    label: str
    model: str
    placer_model: str
    description: str
    sim: dict | None
    joints: dict[str, DeviceSection]
    placer: DeviceSection | None
    cameras: dict[str, DeviceSection]
    stereo: Any  # drivers.camera.config.StereoConfig | None
    limits: dict[str, JointLimits]
    root_T_placer_base: np.ndarray
    joint_names: dict[str, list[str]] = field(default_factory=dict)  # section -> joints it drives
    description_files: DescriptionFiles = field(default_factory=DescriptionFiles)  # [description]: the URDFs
    raw: dict = field(default_factory=dict)
    raw_as_read: dict = field(default_factory=dict)  # the tables before the limits were copied in

    def sections(self) -> list[DeviceSection]:
        out = list(self.joints.values())
        if self.placer is not None:
            out.append(self.placer)
        out.extend(self.cameras.values())
        return out

    def section(self, name: str) -> DeviceSection:
        for s in self.sections():
            if s.section == name:
                return s
        raise KeyError(f"{self.label}: no section [{name}]")

    def device_config(self, section: str, endpoints: Mapping[str, Any] | None = None) -> Any:
        return self.section(section).config(endpoints)

    @property
    def simulated(self) -> bool:
        return self.sim is not None


_TOP_LEVEL = ("profile", "sim", "description", "joints", "placer", "cameras", "stereo", "limits", "placer_base")


def builtin_profiles() -> dict[str, Path]:
    """Built-in profile names -> files (``drivers/profiles/*.toml``)."""
    return {p.stem: p for p in sorted(PROFILES_DIR.glob("*.toml"))}


def _find(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path(".") or p.is_file():
        if p.is_file():
            return p
        raise ProfileError(f"profile {name_or_path}: no such file")
    builtins = builtin_profiles()
    if str(name_or_path) in builtins:
        return builtins[str(name_or_path)]
    raise ProfileError(f"unknown profile {str(name_or_path)!r}: not a file, and not one of: {', '.join(builtins)}")


def load_profile(name_or_path: str | Path | Profile, overrides: Mapping[str, Any] | None = None) -> Profile:
    """Load and validate a profile by built-in name (``"sim"``) or path; ``ProfileError`` otherwise.

    ``overrides`` change the profile's tables before it is validated: ``{"joints.head.bitrate": 500000}``
    (dotted keys name nested tables; a mapping value merges into the table it names).
    """
    if isinstance(name_or_path, Profile):
        if not overrides:
            return name_or_path
        try:
            raw = apply_overrides(name_or_path.raw_as_read, overrides)
        except OverrideError as exc:
            raise ProfileError(f"{name_or_path.label}: {exc}") from None
        return _build(raw, name_or_path.path, name_or_path.label)
    path = _find(name_or_path)
    label = f"profile {path.name}"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProfileError(f"{label}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ProfileError(f"{label}: not UTF-8 text (byte {exc.start})") from None
    return parse_profile(text, path=path, overrides=overrides)


def parse_profile(
    text: str, *, path: Path | None = None, label: str | None = None, overrides: Mapping[str, Any] | None = None
) -> Profile:
    """Parse profile TOML text (``path`` only names it in messages), with ``overrides`` applied."""
    label = label or (f"profile {path.name}" if path is not None else "profile <text>")
    try:
        raw = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:  # ValueError: e.g. Python's int/str digit limit
        raise ProfileError(f"{label}: {exc}") from None
    if overrides:
        try:
            raw = apply_overrides(raw, overrides)
        except OverrideError as exc:
            raise ProfileError(f"{label}: {exc}") from None
    return _build(raw, path, label)


def _table(raw: Mapping, key: str, label: str, where: str | None = None) -> dict:
    v = raw.get(key, {})
    if not isinstance(v, dict):
        raise ProfileError(f"{label}: [{where or key}] expected a table, got {_show(v)}")
    return v


def _build(raw: dict, path: Path | None, label: str) -> Profile:
    as_read = copy.deepcopy(raw)
    for key in raw:
        if key not in _TOP_LEVEL:
            raise ProfileError(f"{label}: [{key}] unknown section (expected one of: {', '.join(_TOP_LEVEL)})")

    head = _table(raw, "profile", label)
    meta = _meta(head, label, path)

    sim = raw.get("sim")
    if sim is not None:
        if not isinstance(sim, dict):
            raise ProfileError(f"{label}: [sim] expected a table, got {_show(sim)}")
        host = sim.get("host")
        if not isinstance(host, str) or ":" not in host:
            raise ProfileError(f"{label}: [sim] host: expected an entry point 'module:function', got {_show(host)}")

    limits = _limits(_table(raw, "limits", label), label)

    def sections(kind_key: str) -> dict[str, DeviceSection]:
        out = {}
        for name, t in _table(raw, kind_key, label).items():
            out[name] = _section(f"{kind_key}.{name}", name, t, label)
        return out

    joints = sections("joints")
    cameras = sections("cameras")
    placer = None
    if "placer" in raw:
        placer = _section("placer", "placer", _table(raw, "placer", label), label)

    expected_kind = {s.section: "joints" for s in joints.values()}
    expected_kind.update({s.section: "camera" for s in cameras.values()})
    if placer is not None:
        expected_kind["placer"] = "placer"
    joint_names: dict[str, list[str]] = {}
    seen: dict[str, str] = {}
    for s in [*joints.values(), *([placer] if placer else []), *cameras.values()]:
        dt = s.device_type
        if dt.kind != expected_kind[s.section]:
            want = expected_kind[s.section]
            raise ProfileError(f"{s.where} type: {s.type!r} is a {dt.kind} device, not a {want} one")
        if sim is None:
            for fpath, key in s.placeholders():
                raise ProfileError(f"{s.where} {fpath}: '${{sim.{key}}}' needs a simulated host, "
                                   f"but the profile has no [sim] section")
        if dt.fill_limits is not None:
            try:
                names = dt.fill_limits(s.table, limits, s.where)
            except ValueError as exc:
                raise ProfileError(str(exc)) from None
            joint_names[s.section] = names
            for j in names:
                if j in seen:
                    raise ProfileError(f"{s.where} joints.{j}: already driven by [{seen[j]}]")
                seen[j] = s.section
                if j not in limits:
                    raise ProfileError(f"{label}: [limits.{j}] missing: every joint of [{s.section}] needs "
                                       f"min_deg, max_deg, max_speed_deg_s, max_accel_deg_s2, max_jerk_deg_s3")
        s.config(None)  # validate now (endpoints are still placeholders)

    stereo = None
    if "stereo" in raw or cameras:
        # by name, as the registry loads every device's config: the profile depends on no device package
        stereo_config = resolve_dotted("drivers.camera.config:StereoConfig")
        try:
            stereo = from_table(stereo_config, _table(raw, "stereo", label), f"{label}: [stereo]")
        except ValueError as exc:
            raise ProfileError(str(exc)) from None
        for side in ("left", "right"):
            cam = getattr(stereo, side)
            if cam not in cameras:
                raise ProfileError(f"{label}: [stereo] {side}: no camera [cameras.{cam}] "
                                   f"(have: {', '.join(cameras) or 'none'})")

    root_T_placer_base = _placer_base(_table(raw, "placer_base", label), label)
    description_files = _description(_table(raw, "description", label), label, path)
    return Profile(
        name=meta["name"], path=path, label=label, model=meta["model"], placer_model=meta["placer_model"],
        description=meta["description"], sim=sim, joints=joints, placer=placer, cameras=cameras, stereo=stereo,
        limits=limits, root_T_placer_base=root_T_placer_base, joint_names=joint_names,
        description_files=description_files, raw=raw, raw_as_read=as_read,
    )


@dataclass
class ProfileHead:
    """The ``[profile]`` table: the profile's name and the nominal models the controllers assume."""

    name: str | None = None  # None: the file's stem
    model: str = "icub-v2"
    placer_model: str = "katana-450-6m90a"
    description: str = ""

    def validate(self) -> None:
        for key in ("name", "model", "placer_model"):
            if getattr(self, key) == "":
                raise ValueError(f"{key}: expected a non-empty string, got \"\"")


def _meta(head: dict, label: str, path: Path | None) -> dict:
    try:
        meta = from_table(ProfileHead, head, f"{label}: [profile]")
    except ValueError as exc:
        raise ProfileError(str(exc)) from None
    out = asdict(meta)
    if out["name"] is None:
        out["name"] = path.stem if path else "profile"
    return out


def _limits(table: dict, label: str) -> dict[str, JointLimits]:
    out = {}
    for joint, t in table.items():
        where = f"{label}: [limits.{joint}]"
        if not isinstance(t, dict):
            raise ProfileError(f"{label}: [limits] {joint}: expected a table, got {_show(t)}")
        try:
            out[joint] = from_table(JointLimits, t, where)
        except ValueError as exc:
            raise ProfileError(str(exc)) from None
    return out


def _section(section: str, name: str, table: Any, label: str) -> DeviceSection:
    where = f"{label}: [{section}]"
    if not isinstance(table, dict):
        raise ProfileError(f"{where} expected a table, got {_show(table)}")
    t = dict(table)
    dtype = t.pop("type", None)
    if dtype is None:
        raise ProfileError(f"{where} type: missing (one of: {', '.join(sorted(_registry()))})")
    if not isinstance(dtype, str) or dtype not in _registry():
        known = ", ".join(sorted(_registry()))
        raise ProfileError(f"{where} type: unknown device type {_show(dtype)} (known: {known})")
    return DeviceSection(section, name, str(dtype), t, label)


_DESCRIPTION_KEYS = ("humanoid_urdf", "placer_urdf")


def _description(table: dict, label: str, path: Path | None) -> DescriptionFiles:
    """The ``[description]`` URDF files (beside the profile, else among the shipped models), read and checked."""
    where = f"{label}: [description]"
    files = {}
    for key, value in table.items():
        if key not in _DESCRIPTION_KEYS:
            raise ProfileError(f"{where} {key}: unknown field (expected one of: {', '.join(_DESCRIPTION_KEYS)})")
        if not isinstance(value, str) or not value:
            raise ProfileError(f"{where} {key}: expected a file name, got {_show(value)}")
        try:
            files[key] = resolve_description_file(value, None if path is None else path.parent)
        except UrdfError as exc:
            raise ProfileError(f"{where} {key}: {exc}") from None
    out = DescriptionFiles(**files)
    for key, read in (("humanoid_urdf", out.humanoid), ("placer_urdf", out.placer)):
        try:
            read()
        except UrdfError as exc:
            raise ProfileError(f"{where} {key}: {exc}") from None
    return out


def _placer_base(table: dict, label: str) -> np.ndarray:
    where = f"{label}: [placer_base]"
    for key in table:
        if key not in ("xyz_m", "rpy_deg"):
            raise ProfileError(f"{where} {key}: unknown field (expected one of: xyz_m, rpy_deg)")
    try:
        xyz = convert_value(table.get("xyz_m", [0.0, 0.0, 0.0]), tuple[float, float, float], f"{where} xyz_m")
        rpy = convert_value(table.get("rpy_deg", [0.0, 0.0, 0.0]), tuple[float, float, float], f"{where} rpy_deg")
    except ValueError as exc:
        raise ProfileError(str(exc)) from None
    if not all(math.isfinite(v) for v in (*xyz, *rpy)):
        raise ProfileError(f"{where} xyz_m, rpy_deg: expected finite numbers, got {list(xyz)}, {list(rpy)}")
    return pose_from_xyz_rpy(xyz, rpy)


def pose_from_xyz_rpy(xyz_m: tuple[float, float, float], rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """A 4x4 pose: translation ``xyz_m`` and URDF roll-pitch-yaw ``Rz(yaw) Ry(pitch) Rx(roll)`` in degrees."""
    r, p, y = (math.radians(a) for a in rpy_deg)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    t = np.eye(4)
    t[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    t[:3, 3] = xyz_m
    return t
