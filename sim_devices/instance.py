"""A particular simulated robot: how its true geometry and cameras differ from the nominal model.

Drivers, controllers and learners only ever see the nominal description (``drivers.kinematics``).
The world moves, measures and renders with a ``RobotInstance``: joint zero offsets (the encoder
reads q while the joint is at q + offset), DH link length errors, per-eye camera intrinsics with
lens distortion, and the placer's true base pose. The defaults are modelled on a real iCub: zeros
off by 1-2 deg on the head and eyes, links off by about 2 mm, focal lengths off by about 1.5 %,
principal points tens of pixels from the image centre, k1 about -0.32 and k2 about 0.08, and the
placer's base known to about 5 mm and 1 deg.

An instance is drawn from a seed (``RobotInstance.sample``) and saved as JSON; a saved file loads
back to exactly the same values.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from drivers import kinematics as kin
from drivers.kinematics import CameraIntrinsics, HumanoidGeometry, KatanaGeometry

FORMAT_NAME = "robot-instance"
FORMAT_VERSION = 1

# HumanoidGeometry fields that hold DH links, in a fixed order (keys of ``link_errors_m``).
LINK_FIELDS: tuple[str, ...] = (
    "torso_links",
    "eye_torso_yaw_link",
    "arm_torso_yaw_link",
    "neck_links",
    "left_eye_links",
    "right_eye_links",
    "left_arm_links",
)
HEAD_OFFSET_JOINTS: tuple[str, ...] = (
    "neck_pitch",
    "neck_roll",
    "neck_yaw",
    "eyes_tilt",
    "eyes_version",
    "eyes_vergence",
    *kin.EYE_OFFSET_NAMES,
)


class InstanceFileError(ValueError):
    """A robot instance file is missing or malformed (the message names the file and the field)."""


@dataclass(frozen=True)
class InstanceSpec:
    """How large the differences of a sampled robot are (magnitudes; signs and directions random)."""

    head_offset_deg: tuple[float, float] = (0.8, 2.0)  # |offset| uniform in range, head + eyes
    torso_offset_deg: tuple[float, float] = (0.2, 0.6)
    arm_offset_sigma_deg: float = 0.5
    link_error_sigma_m: float = 0.002  # on every non-zero a and d of the DH tables
    link_error_clip_m: float = 0.004
    focal_rel_sigma: float = 0.015
    aspect_rel_sigma: float = 0.003  # fy / fx - 1
    principal_offset_px: tuple[float, float] = (10.0, 45.0)  # |(cx, cy) - centre|; real iCub: 41 and 17 px
    k1_mean: float = -0.32
    k1_sigma: float = 0.01
    k2_mean: float = 0.08
    k2_sigma: float = 0.006
    tangential_sigma: float = 0.001
    placer_xyz_error_m: tuple[float, float] = (0.003, 0.007)  # |translation error|
    placer_rot_error_deg: tuple[float, float] = (0.6, 1.4)  # |rotation error| about a random axis


@dataclass(frozen=True)
class RobotInstance:
    """The true robot. All-zero differences and nominal cameras = ``RobotInstance.nominal()``."""

    seed: int | None
    joint_offsets_deg: dict[str, float] = field(default_factory=dict)
    link_errors_m: dict[str, float] = field(default_factory=dict)
    cameras: dict[str, CameraIntrinsics] = field(
        default_factory=lambda: {"left": kin.NOMINAL_CAMERA, "right": kin.NOMINAL_CAMERA}
    )
    placer_xyz_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    placer_rpy_error_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    layout: kin.WorkcellLayout = kin.NOMINAL_LAYOUT

    # construction ---------------------------------------------------------------------------------

    @classmethod
    def nominal(cls) -> RobotInstance:
        return cls(seed=None)

    @classmethod
    def sample(cls, seed: int, spec: InstanceSpec | None = None) -> RobotInstance:
        spec = InstanceSpec() if spec is None else spec
        rng = np.random.default_rng(int(seed))

        def signed(lo: float, hi: float) -> float:
            return float(rng.choice((-1.0, 1.0)) * rng.uniform(lo, hi))

        offsets: dict[str, float] = {}
        for name in kin.TORSO_JOINT_NAMES:
            offsets[name] = signed(*spec.torso_offset_deg)
        for name in HEAD_OFFSET_JOINTS:
            offsets[name] = signed(*spec.head_offset_deg)
        for name in kin.ARM_JOINT_NAMES:
            offsets[name] = float(rng.normal(0.0, spec.arm_offset_sigma_deg))

        errors: dict[str, float] = {}
        nominal = kin.NOMINAL_HUMANOID
        for key, value in _link_values(nominal).items():
            if value != 0.0:
                e = float(rng.normal(0.0, spec.link_error_sigma_m))
                errors[key] = float(np.clip(e, -spec.link_error_clip_m, spec.link_error_clip_m))

        cameras = {eye: _sample_camera(rng, spec) for eye in ("left", "right")}

        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        xyz = direction * rng.uniform(*spec.placer_xyz_error_m)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = math.radians(rng.uniform(*spec.placer_rot_error_deg))
        rpy = kin.matrix_to_rpy(_axis_angle(axis, angle))
        return cls(
            seed=int(seed),
            joint_offsets_deg=offsets,
            link_errors_m=errors,
            cameras=cameras,
            placer_xyz_error_m=tuple(float(v) for v in xyz),
            placer_rpy_error_deg=tuple(math.degrees(v) for v in rpy),
        )

    # the true robot -------------------------------------------------------------------------------

    def true_humanoid_geometry(self) -> HumanoidGeometry:
        geom = kin.NOMINAL_HUMANOID
        changes: dict[str, Any] = {}
        for fname in LINK_FIELDS:
            value = getattr(geom, fname)
            links = (value,) if isinstance(value, kin.DHLink) else tuple(value)
            new = []
            for i, link in enumerate(links):
                da = self.link_errors_m.get(f"{fname}.{i}.a_m", 0.0)
                dd = self.link_errors_m.get(f"{fname}.{i}.d_m", 0.0)
                new.append(replace(link, a_m=link.a_m + da, d_m=link.d_m + dd))
            changes[fname] = new[0] if isinstance(value, kin.DHLink) else tuple(new)
        return replace(geom, joint_offsets_deg=dict(self.joint_offsets_deg), **changes)

    def true_cameras(self) -> dict[str, CameraIntrinsics]:
        return dict(self.cameras)

    def true_katana_geometry(self) -> KatanaGeometry:
        return kin.NOMINAL_KATANA

    def placer_base_error(self) -> np.ndarray:
        """``nominal_base_T_true_base`` (4,4)."""
        r, p, y = (math.radians(v) for v in self.placer_rpy_error_deg)
        return kin.translation(*self.placer_xyz_error_m) @ kin.rpy_matrix(r, p, y)

    def true_placer_base(self) -> np.ndarray:
        """``root_T_katana_base`` (4,4) of the true robot."""
        return self.layout.root_T_katana_base() @ self.placer_base_error()

    def nominal_placer_base(self) -> np.ndarray:
        return self.layout.root_T_katana_base()

    # files ----------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "seed": self.seed,
            "joint_offsets_deg": dict(self.joint_offsets_deg),
            "link_errors_m": dict(self.link_errors_m),
            "cameras": {eye: cam.to_dict() for eye, cam in self.cameras.items()},
            "placer_xyz_error_m": list(self.placer_xyz_error_m),
            "placer_rpy_error_deg": list(self.placer_rpy_error_deg),
            "layout": _layout_to_dict(self.layout),
        }

    def to_json(self) -> str:
        # repr-precision floats: json round-trips them exactly
        return json.dumps(self.to_dict(), indent=2, sort_keys=False) + "\n"

    @classmethod
    def from_json(cls, text: str, source: str = "<string>") -> RobotInstance:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise InstanceFileError(f"{source}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
        return cls.from_dict(data, source)

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> RobotInstance:
        p = _Parser(source)
        if not isinstance(data, dict):
            raise InstanceFileError(f"{source}: top level must be a JSON object")
        if data.get("format") != FORMAT_NAME:
            raise InstanceFileError(f"{source}: field 'format' must be '{FORMAT_NAME}', got {data.get('format')!r}")
        if data.get("version") != FORMAT_VERSION:
            raise InstanceFileError(
                f"{source}: field 'version' must be {FORMAT_VERSION}, got {data.get('version')!r}"
            )
        seed = p.get(data, "seed")
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
            raise InstanceFileError(f"{source}: field 'seed' must be an integer or null, got {seed!r}")
        known_offsets = set(kin.HUMANOID_JOINT_NAMES) | set(kin.EYE_OFFSET_NAMES)
        offsets = p.float_map(data, "joint_offsets_deg", known_offsets)
        link_keys = set(_link_values(kin.NOMINAL_HUMANOID))
        errors = p.float_map(data, "link_errors_m", link_keys)
        cams_raw = p.get(data, "cameras")
        if not isinstance(cams_raw, dict) or set(cams_raw) != {"left", "right"}:
            raise InstanceFileError(f"{source}: field 'cameras' must hold exactly 'left' and 'right'")
        cameras = {eye: p.camera(cams_raw[eye], f"cameras.{eye}") for eye in ("left", "right")}
        xyz = p.vec3(data, "placer_xyz_error_m")
        rpy = p.vec3(data, "placer_rpy_error_deg")
        layout = p.layout(p.get(data, "layout"))
        return cls(seed, offsets, errors, cameras, xyz, rpy, layout)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.to_json(), encoding="utf-8")
        return path

    @classmethod
    def load(cls, path: str | Path) -> RobotInstance:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InstanceFileError(f"{path}: robot instance file not found") from None
        except (OSError, UnicodeDecodeError) as e:
            raise InstanceFileError(f"{path}: cannot read robot instance file ({e})") from None
        return cls.from_json(text, str(path))


# --------------------------------------------------------------------------------------------------
# helpers


def _link_values(geom: HumanoidGeometry) -> dict[str, float]:
    out: dict[str, float] = {}
    for fname in LINK_FIELDS:
        value = getattr(geom, fname)
        links = (value,) if isinstance(value, kin.DHLink) else tuple(value)
        for i, link in enumerate(links):
            out[f"{fname}.{i}.a_m"] = link.a_m
            out[f"{fname}.{i}.d_m"] = link.d_m
    return out


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    r = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
    t = np.eye(4)
    t[:3, :3] = r
    return t


def _sample_camera(rng: np.random.Generator, spec: InstanceSpec) -> CameraIntrinsics:
    nom = kin.NOMINAL_CAMERA
    fx = nom.fx_px * (1.0 + rng.normal(0.0, spec.focal_rel_sigma))
    fy = fx * (1.0 + rng.normal(0.0, spec.aspect_rel_sigma))
    r = rng.uniform(*spec.principal_offset_px)
    phi = rng.uniform(0.0, 2 * math.pi)
    cx = nom.cx_px + r * math.cos(phi)
    cy = nom.cy_px + r * math.sin(phi)
    while True:
        k1 = rng.normal(spec.k1_mean, spec.k1_sigma)
        k2 = rng.normal(spec.k2_mean, spec.k2_sigma)
        # keep the radial map monotonic (1 + 3 k1 r^2 + 5 k2 r^4 > 0 for all r) so the lens is invertible
        if k2 > 0 and 9 * k1 * k1 < 20 * k2:
            break
    p1, p2 = rng.normal(0.0, spec.tangential_sigma, size=2)
    return CameraIntrinsics(
        float(fx), float(fy), float(cx), float(cy), float(k1), float(k2), float(p1), float(p2), 0.0,
        nom.width_px, nom.height_px,
    )


def _layout_to_dict(layout: kin.WorkcellLayout) -> dict[str, Any]:
    d = asdict(layout)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


class _Parser:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, fieldname: str, what: str) -> InstanceFileError:
        return InstanceFileError(f"{self.source}: field '{fieldname}' {what}")

    def get(self, data: dict, key: str, prefix: str = "") -> Any:
        if key not in data:
            raise self.fail(prefix + key, "is missing")
        return data[key]

    def number(self, value: Any, fieldname: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(fieldname, f"must be a finite number, got {value!r}")
        return float(value)

    def float_map(self, data: dict, key: str, known: set[str]) -> dict[str, float]:
        raw = self.get(data, key)
        if not isinstance(raw, dict):
            raise self.fail(key, "must be an object of name: number")
        out = {}
        for name, value in raw.items():
            if name not in known:
                raise self.fail(f"{key}.{name}", "is not a known name")
            out[name] = self.number(value, f"{key}.{name}")
        return out

    def vec3(self, data: dict, key: str) -> tuple[float, float, float]:
        raw = self.get(data, key)
        if not isinstance(raw, list) or len(raw) != 3:
            raise self.fail(key, f"must be a list of 3 numbers, got {raw!r}")
        return tuple(self.number(v, f"{key}[{i}]") for i, v in enumerate(raw))  # type: ignore[return-value]

    def camera(self, raw: Any, prefix: str) -> CameraIntrinsics:
        if not isinstance(raw, dict):
            raise self.fail(prefix, "must be an object")
        kwargs: dict[str, Any] = {}
        for f in fields(CameraIntrinsics):
            value = self.get(raw, f.name, prefix + ".")
            if f.name in ("width_px", "height_px"):
                if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                    raise self.fail(f"{prefix}.{f.name}", f"must be a positive integer, got {value!r}")
                kwargs[f.name] = value
            else:
                kwargs[f.name] = self.number(value, f"{prefix}.{f.name}")
        extra = set(raw) - {f.name for f in fields(CameraIntrinsics)}
        if extra:
            raise self.fail(f"{prefix}.{sorted(extra)[0]}", "is not a camera parameter")
        for name in ("fx_px", "fy_px"):
            if kwargs[name] <= 0:
                raise self.fail(f"{prefix}.{name}", "must be positive")
        return CameraIntrinsics(**kwargs)

    def layout(self, raw: Any) -> kin.WorkcellLayout:
        if not isinstance(raw, dict):
            raise self.fail("layout", "must be an object")
        kwargs: dict[str, Any] = {}
        for f in fields(kin.WorkcellLayout):
            value = self.get(raw, f.name, "layout.")
            default = getattr(kin.NOMINAL_LAYOUT, f.name)
            if isinstance(default, tuple):
                if not isinstance(value, list) or len(value) != len(default):
                    raise self.fail(f"layout.{f.name}", f"must be a list of {len(default)} numbers")
                kwargs[f.name] = tuple(self.number(v, f"layout.{f.name}[{i}]") for i, v in enumerate(value))
            else:
                kwargs[f.name] = self.number(value, f"layout.{f.name}")
        extra = set(raw) - {f.name for f in fields(kin.WorkcellLayout)}
        if extra:
            raise self.fail(f"layout.{sorted(extra)[0]}", "is not a layout parameter")
        return kin.WorkcellLayout(**kwargs)
