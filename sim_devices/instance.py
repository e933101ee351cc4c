"""A particular simulated robot: how its true geometry and cameras differ from the nominal model.

More in ``docs/modules.md`` (section ``sim_devices.instance``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from drivers import description as desc
from drivers.description import CameraIntrinsics, HumanoidGeometry, KatanaGeometry
from drivers.description.urdf import NOMINAL_FILES, DescriptionFiles, UrdfDocument
from drivers.description.urdf_geometry import humanoid_edits, placer_edits

FORMAT_NAME = "robot-instance"
FORMAT_VERSION = 2
READ_VERSIONS = (1, 2)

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
HEAD_OFFSET_JOINTS: tuple[str, ...] = (*desc.HEAD_JOINT_NAMES, *desc.EYE_OFFSET_NAMES)
# Joints read by incremental encoders that are zeroed at power-up (their offsets drift per session).
SESSION_DRIFT_JOINTS: tuple[str, ...] = desc.HEAD_JOINT_NAMES
KATANA_LINK_FIELDS: tuple[str, ...] = ("base_height_m", "link2_m", "link3_m", "link4_m", "link5_m")


class InstanceFileError(ValueError):
    """A robot instance file is missing or malformed (the message names the file and the field)."""


@dataclass(frozen=True)
class InstanceSpec:
    """How large the differences of a sampled robot are (magnitudes; signs and directions random)."""

    # severity s ~ U(0, 1) per robot scales the head's zero offsets and the focal error from a nearly
    # calibrated robot (s = 0) to the authors' real iCub (s = 1)
    severity: tuple[float, float] = (0.0, 1.0)
    head_offset_deg: tuple[float, float] = (0.05, 2.0)  # |offset| at s = 0 .. s = 1 (times U(0.6, 1))
    vergence_offset_deg: tuple[float, float] = (0.05, 6.0)  # real iCub: 4-8 deg
    tilt_offset_deg: tuple[float, float] = (0.05, 3.5)  # neck pitch and eye tilt, same sign: sum about 7 deg
    focal_shrink: tuple[float, float] = (0.0, 0.12)  # fx = 445 (1 - shrink); real iCub 372-419 px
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
    katana_link_sigma_m: float = 0.0003
    katana_zero_sigma_deg: float = 0.05  # per calibration
    seat_xyz_sigma_m: float = 0.0015  # per re-grasp, per axis
    seat_rot_sigma_deg: float = 2.0  # per re-grasp, about the fingers' grip point, per axis
    session_drift_deg: tuple[float, float] = (0.1, 0.3)  # |drift| per joint and power-up


@dataclass(frozen=True)
class RobotInstance:
    """The true robot. All-zero differences and nominal cameras = ``RobotInstance.nominal()``."""

    seed: int | None
    joint_offsets_deg: dict[str, float] = field(default_factory=dict)
    link_errors_m: dict[str, float] = field(default_factory=dict)
    cameras: dict[str, CameraIntrinsics] = field(
        default_factory=lambda: {"left": desc.NOMINAL_CAMERA, "right": desc.NOMINAL_CAMERA}
    )
    placer_xyz_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    placer_rpy_error_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    layout: desc.WorkcellLayout = desc.NOMINAL_LAYOUT
    katana_link_errors_m: dict[str, float] = field(default_factory=dict)
    variation_seed: int | None = None  # per-session, per-calibration and per-grasp draws (None: none)
    session: int = 1  # power-up of the humanoid (its encoders' zero drift)
    placer_calibration: int = 1  # the placer's calibration run (its encoder zeros)
    grasp: int = 1  # the block's grasp (its seating in the gripper)
    severity: float = 0.0  # how far off the sampled robot is (0 nearly calibrated .. 1 the real iCub)
    spec: InstanceSpec = field(default_factory=lambda: InstanceSpec(), compare=False, repr=False)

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

        def lerp(r: tuple[float, float], s: float) -> float:
            return r[0] + (r[1] - r[0]) * s

        severity = float(rng.uniform(*spec.severity))
        offsets: dict[str, float] = {}
        for name in desc.TORSO_JOINT_NAMES:
            offsets[name] = signed(*spec.torso_offset_deg)
        for name in HEAD_OFFSET_JOINTS:
            offsets[name] = signed(0.6, 1.0) * lerp(spec.head_offset_deg, severity)
        offsets["eyes_vergence"] = signed(0.65, 1.0) * lerp(spec.vergence_offset_deg, severity)
        tilt_sign = float(rng.choice((-1.0, 1.0)))
        for name in ("neck_pitch", "eyes_tilt"):
            offsets[name] = tilt_sign * rng.uniform(0.7, 1.0) * lerp(spec.tilt_offset_deg, severity)
        for name in desc.ARM_JOINT_NAMES:
            offsets[name] = float(rng.normal(0.0, spec.arm_offset_sigma_deg))

        errors: dict[str, float] = {}
        nominal = desc.NOMINAL_HUMANOID
        for key, value in _link_values(nominal).items():
            if value != 0.0:
                e = float(rng.normal(0.0, spec.link_error_sigma_m))
                errors[key] = float(np.clip(e, -spec.link_error_clip_m, spec.link_error_clip_m))

        cameras = {eye: _sample_camera(rng, spec, severity) for eye in ("left", "right")}

        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        xyz = direction * rng.uniform(*spec.placer_xyz_error_m)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = math.radians(rng.uniform(*spec.placer_rot_error_deg))
        rpy = desc.matrix_to_rpy(_axis_angle(axis, angle))
        katana_links = {name: float(rng.normal(0.0, spec.katana_link_sigma_m)) for name in KATANA_LINK_FIELDS}
        variation_seed = int(rng.integers(0, 2**31 - 1))
        return cls(
            seed=int(seed),
            joint_offsets_deg=offsets,
            link_errors_m=errors,
            cameras=cameras,
            placer_xyz_error_m=tuple(float(v) for v in xyz),
            placer_rpy_error_deg=tuple(math.degrees(v) for v in rpy),
            katana_link_errors_m=katana_links,
            variation_seed=variation_seed,
            severity=severity,
            spec=spec,
        )

    def in_session(self, session: int) -> RobotInstance:
        """The same robot after power-up ``session`` (its incremental encoders zeroed anew)."""
        return replace(self, session=int(session))

    def after_calibration(self, calibration: int) -> RobotInstance:
        """The same robot after the placer's calibration run ``calibration``."""
        return replace(self, placer_calibration=int(calibration))

    def regrasped(self, grasp: int) -> RobotInstance:
        """The same robot holding the block from grasp ``grasp``."""
        return replace(self, grasp=int(grasp))

    def _stream(self, what: str, index: int) -> np.random.Generator | None:
        if self.variation_seed is None:
            return None
        tag = int.from_bytes(what.encode()[:8].ljust(8, b"\0"), "little")
        return np.random.default_rng([int(self.variation_seed), tag, int(index)])

    def session_drift_deg(self) -> dict[str, float]:
        """Zero drift of the incremental encoders at this power-up (added to the joint offsets)."""
        rng = self._stream("session", self.session)
        if rng is None:
            return {}
        lo, hi = self.spec.session_drift_deg
        return {n: float(rng.choice((-1.0, 1.0)) * rng.uniform(lo, hi)) for n in SESSION_DRIFT_JOINTS}

    def katana_zero_errors_deg(self) -> dict[str, float]:
        """The placer's encoder-zero errors after this calibration (true angle = encoder + error)."""
        rng = self._stream("katcal", self.placer_calibration)
        if rng is None:
            return {}
        return {n: float(rng.normal(0.0, self.spec.katana_zero_sigma_deg)) for n in desc.KATANA_MOTOR_NAMES}

    def block_seat(self) -> np.ndarray:
        """``nominal_block_T_true_block`` (4,4) of this grasp: the block turned about the fingers' grip
        point and shifted (the nominal block centre is where the nominal model holds it)."""
        rng = self._stream("grasp", self.grasp)
        if rng is None:
            return np.eye(4)
        xyz = rng.normal(0.0, self.spec.seat_xyz_sigma_m, 3)
        rpy = np.radians(rng.normal(0.0, self.spec.seat_rot_sigma_deg, 3))
        # the fingers grip the block's back third: the turn is about a point 2/3 of a half-size behind
        grip = desc.translation(0.0, 0.0, -desc.NOMINAL_KATANA.block_size_m / 3.0)
        turn = grip @ desc.rpy_matrix(*rpy) @ desc.invert_transform(grip)
        return desc.translation(*xyz) @ turn

    # the true robot -------------------------------------------------------------------------------

    def true_humanoid_geometry(self) -> HumanoidGeometry:
        geom = desc.NOMINAL_HUMANOID
        changes: dict[str, Any] = {}
        for fname in LINK_FIELDS:
            value = getattr(geom, fname)
            links = (value,) if isinstance(value, desc.DHLink) else tuple(value)
            new = []
            for i, link in enumerate(links):
                da = self.link_errors_m.get(f"{fname}.{i}.a_m", 0.0)
                dd = self.link_errors_m.get(f"{fname}.{i}.d_m", 0.0)
                new.append(replace(link, a_m=link.a_m + da, d_m=link.d_m + dd))
            changes[fname] = new[0] if isinstance(value, desc.DHLink) else tuple(new)
        offsets = dict(self.joint_offsets_deg)
        for name, drift in self.session_drift_deg().items():
            offsets[name] = offsets.get(name, 0.0) + drift
        return replace(geom, joint_offsets_deg=offsets, **changes)

    def true_cameras(self) -> dict[str, CameraIntrinsics]:
        return dict(self.cameras)

    def true_katana_geometry(self) -> KatanaGeometry:
        """The placer's true chain (links and encoder zeros); the block's seating is ``block_seat``."""
        geom = desc.NOMINAL_KATANA
        changes = {n: getattr(geom, n) + self.katana_link_errors_m.get(n, 0.0) for n in KATANA_LINK_FIELDS}
        return replace(geom, joint_offsets_deg=self.katana_zero_errors_deg(), **changes)

    def placer_base_error(self) -> np.ndarray:
        """``nominal_base_T_true_base`` (4,4)."""
        r, p, y = (math.radians(v) for v in self.placer_rpy_error_deg)
        return desc.translation(*self.placer_xyz_error_m) @ desc.rpy_matrix(r, p, y)

    def true_placer_base(self) -> np.ndarray:
        """``root_T_katana_base`` (4,4) of the true robot."""
        return self.layout.root_T_katana_base() @ self.placer_base_error()

    def nominal_placer_base(self) -> np.ndarray:
        return self.layout.root_T_katana_base()

    # the true robot's URDF files ------------------------------------------------------------------

    def humanoid_urdf(self, files: DescriptionFiles = NOMINAL_FILES) -> UrdfDocument:
        """The true humanoid's URDF: the nominal file with its joint origins edited by this robot's zero
        offsets (this session's drift included; the per-eye ones are its cameras' mounting) and link errors."""
        doc = files.humanoid()
        edits = humanoid_edits(self.true_humanoid_geometry(), desc.NOMINAL_HUMANOID)
        return doc.edited(edits, f"{doc.source} (robot {self.seed})") if edits else doc

    def placer_urdf(self, files: DescriptionFiles = NOMINAL_FILES) -> UrdfDocument:
        """The true placer's URDF: the nominal file edited by its link errors, this calibration's encoder
        zeros and this grasp's seat of the block in the fingers."""
        doc = files.placer()
        seat = self.block_seat()
        seat_or_none = None if np.allclose(seat, np.eye(4), atol=0.0) else seat
        edits = placer_edits(self.true_katana_geometry(), desc.NOMINAL_KATANA, seat_or_none)
        return doc.edited(edits, f"{doc.source} (robot {self.seed})") if edits else doc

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
            "katana_link_errors_m": dict(self.katana_link_errors_m),
            "variation_seed": self.variation_seed,
            "session": self.session,
            "placer_calibration": self.placer_calibration,
            "grasp": self.grasp,
            "severity": self.severity,
            "spec": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.spec).items()},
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
        version = data.get("version")
        if isinstance(version, bool) or version not in READ_VERSIONS:
            raise InstanceFileError(
                f"{source}: field 'version' must be one of {', '.join(map(str, READ_VERSIONS))}, got {version!r}"
            )
        seed = p.get(data, "seed")
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
            raise InstanceFileError(f"{source}: field 'seed' must be an integer or null, got {seed!r}")
        known_offsets = set(desc.HUMANOID_JOINT_NAMES) | set(desc.EYE_OFFSET_NAMES)
        offsets = p.float_map(data, "joint_offsets_deg", known_offsets)
        link_keys = set(_link_values(desc.NOMINAL_HUMANOID))
        errors = p.float_map(data, "link_errors_m", link_keys)
        cams_raw = p.get(data, "cameras")
        if not isinstance(cams_raw, dict) or set(cams_raw) != {"left", "right"}:
            raise InstanceFileError(f"{source}: field 'cameras' must hold exactly 'left' and 'right'")
        cameras = {eye: p.camera(cams_raw[eye], f"cameras.{eye}") for eye in ("left", "right")}
        xyz = p.vec3(data, "placer_xyz_error_m")
        rpy = p.vec3(data, "placer_rpy_error_deg")
        layout = p.layout(p.get(data, "layout"))
        if version == 1:  # a robot without the placer, seating and drift errors of version 2
            return cls(seed, offsets, errors, cameras, xyz, rpy, layout)
        katana = p.float_map(data, "katana_link_errors_m", set(KATANA_LINK_FIELDS))
        variation = p.get(data, "variation_seed")
        if variation is not None and (not isinstance(variation, int) or isinstance(variation, bool)):
            raise InstanceFileError(f"{source}: field 'variation_seed' must be an integer or null, got {variation!r}")
        counters = {}
        for key in ("session", "placer_calibration", "grasp"):
            v = p.get(data, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InstanceFileError(f"{source}: field '{key}' must be a non-negative integer, got {v!r}")
            counters[key] = v
        severity = p.number(p.get(data, "severity"), "severity")
        spec = p.spec(p.get(data, "spec"))
        return cls(seed, offsets, errors, cameras, xyz, rpy, layout, katana, variation, severity=severity,
                   spec=spec, **counters)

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
        links = (value,) if isinstance(value, desc.DHLink) else tuple(value)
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


def _sample_camera(rng: np.random.Generator, spec: InstanceSpec, severity: float) -> CameraIntrinsics:
    nom = desc.NOMINAL_CAMERA
    shrink = spec.focal_shrink[0] + (spec.focal_shrink[1] - spec.focal_shrink[0]) * severity * rng.uniform(0.5, 1.3)
    fx = nom.fx_px * (1.0 - shrink) * (1.0 + rng.normal(0.0, spec.focal_rel_sigma))
    fy = fx * (1.0 + rng.normal(0.0, spec.aspect_rel_sigma))
    r = rng.uniform(*spec.principal_offset_px) * (0.25 + 0.75 * severity)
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


def _layout_to_dict(layout: desc.WorkcellLayout) -> dict[str, Any]:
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

    def numbers(self, raw: Any, cls: type, defaults: Any, section: str, what: str, required: bool) -> Any:
        """A dataclass of numbers (and tuples of numbers, shaped as in ``defaults``) from an object;
        ``required``: every field must be there, else a missing one keeps its default."""
        if not isinstance(raw, dict):
            raise self.fail(section, "must be an object")
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in raw and not required:
                continue  # a field added later keeps its default
            value = self.get(raw, f.name, f"{section}.")
            default = getattr(defaults, f.name)
            if isinstance(default, tuple):
                if not isinstance(value, list) or len(value) != len(default):
                    raise self.fail(f"{section}.{f.name}", f"must be a list of {len(default)} numbers")
                kwargs[f.name] = tuple(self.number(v, f"{section}.{f.name}[{i}]") for i, v in enumerate(value))
            else:
                kwargs[f.name] = self.number(value, f"{section}.{f.name}")
        extra = set(raw) - {f.name for f in fields(cls)}
        if extra:
            raise self.fail(f"{section}.{sorted(extra)[0]}", f"is not {what}")
        return cls(**kwargs)

    def spec(self, raw: Any) -> InstanceSpec:
        return self.numbers(raw, InstanceSpec, InstanceSpec(), "spec", "an instance spec parameter", required=False)

    def layout(self, raw: Any) -> desc.WorkcellLayout:
        return self.numbers(raw, desc.WorkcellLayout, desc.NOMINAL_LAYOUT, "layout", "a layout parameter",
                            required=True)
