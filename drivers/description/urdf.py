"""The robot description files: the URDFs of the humanoid and the placer, read, checked and edited.

The nominal models ship in ``drivers/description/robots/``; a profile names its own in ``[description]``.
Editing joint origins (a zero offset, a link error, a camera mounting) gives the URDF of one particular robot.

A URDF joint's ``origin`` is its frame in the parent link's frame before the joint moves (``xyz`` then
fixed-axis ``rpy``); a revolute joint turns about ``axis`` in that frame. Numbers are written rounded to
``URDF_DECIMALS`` so that the same edit gives the same bytes on every machine.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.description.errors import KinematicsError
from drivers.description.names import ARM_JOINT_NAMES, KATANA_MOTOR_NAMES, NECK_JOINT_NAMES, TORSO_JOINT_NAMES
from drivers.description.spatial import matrix_to_rpy, rpy_matrix, translation

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
NOMINAL_HUMANOID_URDF = ROBOTS_DIR / "icub_v2.urdf"
NOMINAL_PLACER_URDF = ROBOTS_DIR / "katana_450.urdf"

# Rounded to 1e-15 (m, rad): far below anything physical, and a fixed width, so that the files compare line by
# line; what a description computes from them agrees with the DH tables to ~1e-15. -0.0 becomes 0.0.
URDF_DECIMALS = 15

# The URDF joints of the humanoid; the eye pans are driven from version and vergence (HUMANOID_URDF_COUPLING).
HUMANOID_URDF_JOINTS: tuple[str, ...] = (
    *TORSO_JOINT_NAMES,
    *NECK_JOINT_NAMES,
    "left_eye_tilt",
    "left_eye_pan",
    "right_eye_tilt",
    "right_eye_pan",
    *ARM_JOINT_NAMES,
)
# Which encoder joints drive each URDF joint, with their factors (URDF angle = sum of factor * encoder angle).
HUMANOID_URDF_COUPLING: dict[str, tuple[tuple[str, float], ...]] = {
    **{n: ((n, 1.0),) for n in (*TORSO_JOINT_NAMES, *NECK_JOINT_NAMES)},
    "left_eye_tilt": (("eyes_tilt", 1.0),),
    "left_eye_pan": (("eyes_version", 1.0), ("eyes_vergence", 0.5)),
    "right_eye_tilt": (("eyes_tilt", 1.0),),
    "right_eye_pan": (("eyes_version", 1.0), ("eyes_vergence", -0.5)),
    **{n: ((n, 1.0),) for n in ARM_JOINT_NAMES},
}
# Named frames (URDF links) the rest of the toolkit uses: cameras are optical frames (z forward, x image-right).
HUMANOID_FRAME_LINKS: dict[str, str] = {
    "left_camera": "left_camera",
    "right_camera": "right_camera",
    "head": "head",
    "palm": "l_palm",
}
PLACER_URDF_JOINTS: tuple[str, ...] = KATANA_MOTOR_NAMES
PLACER_FRAME_LINKS: dict[str, str] = {"tool": "katana_tool", "block": "red_block"}
# The placer's chain: the link each motor turns, then the fixed tool and block frames (with their joints).
PLACER_CHAIN_LINKS: tuple[str, ...] = (
    "katana_pan_link", "katana_upper_arm", "katana_forearm", "katana_wrist_link", "katana_gripper", "katana_tool",
    "red_block",
)
PLACER_CHAIN_JOINTS: tuple[str, ...] = (*KATANA_MOTOR_NAMES, "katana_tool_joint", "red_block_joint")


class UrdfError(KinematicsError):
    """A description file that cannot be read or lacks what the description needs (names file and element)."""


def format_number(v: float) -> str:
    """A number as the description files write it (rounded to ``URDF_DECIMALS``)."""
    r = round(float(v), URDF_DECIMALS)
    return repr(r + 0.0)  # + 0.0 turns -0.0 into 0.0


def _floats(text: str | None, n: int, where: str) -> tuple[float, ...]:
    parts = (text or "").split()
    if text is None:
        return (0.0,) * n
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise UrdfError(f"{where}: expected {n} numbers, got {text!r}") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise UrdfError(f"{where}: expected {n} finite numbers, got {text!r}")
    return values


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of a URDF: its kind, links, origin (4,4), axis and limits (rad; infinite when none)."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    lower_rad: float = -math.inf
    upper_rad: float = math.inf


@dataclass
class UrdfDocument:
    """A parsed URDF: its text, links and joints, with the edits that give another robot's file."""

    source: str
    text: str
    tree: ET.ElementTree
    links: tuple[str, ...]
    joints: dict[str, UrdfJoint] = field(default_factory=dict)

    @classmethod
    def read(cls, path: str | Path) -> UrdfDocument:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise UrdfError(f"{path}: description file not found") from None
        except (OSError, UnicodeDecodeError) as e:
            raise UrdfError(f"{path}: cannot read description file ({e})") from None
        return cls.parse(text, str(path))

    @classmethod
    def parse(cls, text: str, source: str = "<urdf>") -> UrdfDocument:
        try:
            root = ET.fromstring(text)
        except ET.ParseError as e:
            line, col = e.position
            raise UrdfError(f"{source}: not valid XML (line {line}, column {col})") from None
        if root.tag != "robot":
            raise UrdfError(f"{source}: top element must be <robot>, got <{root.tag}>")
        links = tuple(str(el.get("name")) for el in root.findall("link"))
        joints = {}
        for el in root.findall("joint"):
            j = _joint(el, source)
            if j.parent not in links or j.child not in links:
                raise UrdfError(f"{source}: joint '{j.name}' names a link that is not in the file")
            joints[j.name] = j
        return cls(source, text, ET.ElementTree(root), links, joints)

    def require(self, joints: tuple[str, ...], links: tuple[str, ...], what: str) -> None:
        """Raise ``UrdfError`` naming the first joint (revolute) or link ``what`` needs that the file lacks."""
        for name in joints:
            j = self.joints.get(name)
            if j is None:
                raise UrdfError(f"{self.source}: joint '{name}' missing ({what} needs joints {', '.join(joints)})")
            if j.kind != "revolute":
                raise UrdfError(f"{self.source}: joint '{name}' must be revolute, not {j.kind}")
        for name in links:
            if name not in self.links:
                raise UrdfError(f"{self.source}: link '{name}' missing ({what} needs frames {', '.join(links)})")

    def kinematics_text(self) -> str:
        """The file without its shapes: the links, joints and limits a kinematics library needs (urdfdom
        knows no capsules, which pybullet draws)."""
        root = ET.fromstring(self.text)
        for link in root.findall("link"):
            for el in link.findall("visual") + link.findall("collision"):
                link.remove(el)
        return ET.tostring(root, encoding="unicode")

    def limits_deg(self) -> dict[str, tuple[float, float]]:
        """Joint limits (deg) of every revolute joint."""
        return {n: (math.degrees(j.lower_rad), math.degrees(j.upper_rad))
                for n, j in self.joints.items() if j.kind == "revolute"}

    def edited(self, edits: Mapping[str, OriginEdit], source: str | None = None) -> UrdfDocument:
        """A copy whose joint origins are ``pre @ origin @ post`` for each edited joint."""
        root = ET.fromstring(self.text)
        by_name = {el.get("name"): el for el in root.findall("joint")}
        for name, edit in edits.items():
            el = by_name.get(name)
            if el is None:
                raise UrdfError(f"{self.source}: cannot edit joint '{name}': not in the file")
            t = edit.pre @ self.joints[name].origin @ edit.post
            origin = el.find("origin")
            if origin is None:
                origin = ET.SubElement(el, "origin")
            x, y, z = t[:3, 3]
            origin.set("xyz", f"{format_number(x)} {format_number(y)} {format_number(z)}")
            origin.set("rpy", " ".join(format_number(v) for v in matrix_to_rpy(t)))
        text = '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
        return UrdfDocument.parse(text, source or self.source)


@dataclass(frozen=True)
class OriginEdit:
    """A change of one joint's origin: ``pre @ origin @ post`` (``pre`` in the parent link's frame,
    ``post`` in the joint's frame, e.g. a turn about its axis for a zero offset)."""

    pre: np.ndarray = field(default_factory=lambda: np.eye(4))
    post: np.ndarray = field(default_factory=lambda: np.eye(4))

    def then(self, other: OriginEdit) -> OriginEdit:
        """Both edits: ``other.pre @ self.pre @ origin @ self.post @ other.post``."""
        return OriginEdit(other.pre @ self.pre, self.post @ other.post)

    @classmethod
    def shift(cls, xyz_m) -> OriginEdit:
        return cls(pre=translation(*(float(v) for v in xyz_m)))

    @classmethod
    def turn_z(cls, angle_rad: float) -> OriginEdit:
        """A turn about the joint's z axis (the axis of every revolute joint of the shipped models)."""
        return cls(post=rpy_matrix(0.0, 0.0, float(angle_rad)))


def merge_edits(*groups: Mapping[str, OriginEdit]) -> dict[str, OriginEdit]:
    """Edits of several sources, composed per joint in the order given."""
    out: dict[str, OriginEdit] = {}
    for group in groups:
        for name, edit in group.items():
            out[name] = out[name].then(edit) if name in out else edit
    return out


def _joint(el: ET.Element, source: str) -> UrdfJoint:
    name = el.get("name")
    kind = el.get("type")
    where = f"{source}: joint '{name}'"
    if not name or not kind:
        raise UrdfError(f"{source}: a <joint> without a name or type")
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None:
        raise UrdfError(f"{where}: needs <parent link=...> and <child link=...>")
    origin = el.find("origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, f"{where} origin xyz")
    rpy = _floats(None if origin is None else origin.get("rpy"), 3, f"{where} origin rpy")
    t = translation(*xyz) @ rpy_matrix(*rpy)
    axis_el = el.find("axis")
    axis = _floats(None if axis_el is None else axis_el.get("xyz"), 3, f"{where} axis xyz")
    if axis_el is None:
        axis = (1.0, 0.0, 0.0)  # the URDF default
    lower, upper = -math.inf, math.inf
    if kind == "revolute":
        lim = el.find("limit")
        if lim is None:
            raise UrdfError(f"{where}: a revolute joint needs <limit lower=... upper=...>")
        lower = _floats(lim.get("lower", "0"), 1, f"{where} limit lower")[0]
        upper = _floats(lim.get("upper", "0"), 1, f"{where} limit upper")[0]
        if not lower <= upper:
            raise UrdfError(f"{where}: limit lower {lower} is above upper {upper}")
    return UrdfJoint(name, kind, str(parent.get("link")), str(child.get("link")), t,
                     (float(axis[0]), float(axis[1]), float(axis[2])), lower, upper)


@dataclass(frozen=True)
class DescriptionFiles:
    """The URDF files that describe the workcell's two robots (a profile's ``[description]``)."""

    humanoid_urdf: Path = NOMINAL_HUMANOID_URDF
    placer_urdf: Path = NOMINAL_PLACER_URDF

    def humanoid(self) -> UrdfDocument:
        doc = UrdfDocument.read(self.humanoid_urdf)
        doc.require(HUMANOID_URDF_JOINTS, tuple(HUMANOID_FRAME_LINKS.values()), "the humanoid description")
        return doc

    def placer(self) -> UrdfDocument:
        doc = UrdfDocument.read(self.placer_urdf)
        doc.require(PLACER_URDF_JOINTS, tuple(PLACER_FRAME_LINKS.values()), "the placer description")
        return doc


NOMINAL_FILES = DescriptionFiles()


def resolve_description_file(name: str, profile_dir: Path | None) -> Path:
    """A profile's file name: absolute as it is, else beside the profile, else among the shipped models."""
    p = Path(name)
    if p.is_absolute():
        return p
    if profile_dir is not None and (profile_dir / p).is_file():
        return (profile_dir / p).resolve()
    if (ROBOTS_DIR / p).is_file():
        return ROBOTS_DIR / p
    beside = f"beside the profile ({profile_dir}) or " if profile_dir is not None else ""
    raise UrdfError(f"{name}: no such file {beside}among the shipped models ({ROBOTS_DIR})")
