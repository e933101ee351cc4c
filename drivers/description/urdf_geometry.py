"""A particular robot's URDF: the nominal description file with its joint origins edited by how that
robot differs (joint zero offsets, link length errors, the block's seat), and its pinocchio model.

Which origin carries which length is the one piece of the DH tables this module knows: a DH link's
``a`` and ``d`` are the ``x`` and ``z`` of the next joint's origin (turned for the arm's branch off the torso).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

import numpy as np

from drivers.description.chains import DHLink
from drivers.description.errors import KinematicsError
from drivers.description.names import (
    EYE_OFFSET_NAMES,
    HUMANOID_JOINT_NAMES,
    KATANA_GRIPPER_NAME,
    KATANA_MOTOR_NAMES,
    joint_vector,
)
from drivers.description.pinocchio_model import UrdfModel
from drivers.description.spatial import rot_z
from drivers.description.urdf import (
    HUMANOID_URDF_COUPLING,
    HUMANOID_URDF_JOINTS,
    NOMINAL_FILES,
    DescriptionFiles,
    OriginEdit,
    UrdfDocument,
    merge_edits,
)

_X, _Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
_ARM_BRANCH = None  # the arm chain leaves the torso yaw link turned by the difference of its two DH offsets

# HumanoidGeometry link fields -> per link: the URDF joints whose origin holds its a and d, and the
# rotation (3, 3) of the parent frame those lengths are along.
HUMANOID_LINK_ORIGINS: dict[str, tuple[tuple[tuple[str, ...], np.ndarray | None], ...]] = {
    "torso_links": ((("torso_roll",), np.eye(3)), (("torso_yaw",), np.eye(3))),
    "eye_torso_yaw_link": ((("neck_pitch",), np.eye(3)),),
    "arm_torso_yaw_link": ((("l_shoulder_pitch",), _ARM_BRANCH),),
    "neck_links": ((("neck_roll",), np.eye(3)), (("neck_yaw",), np.eye(3)),
                   (("head_center_joint", "left_eye_tilt", "right_eye_tilt"), np.eye(3))),
    "left_eye_links": ((("left_eye_pan",), np.eye(3)), (("left_camera_joint",), np.eye(3))),
    "right_eye_links": ((("right_eye_pan",), np.eye(3)), (("right_camera_joint",), np.eye(3))),
    "left_arm_links": tuple(((j,), np.eye(3)) for j in (
        "l_shoulder_roll", "l_shoulder_yaw", "l_elbow", "l_wrist_prosup", "l_wrist_pitch", "l_wrist_yaw",
        "l_palm_joint")),
}
# KatanaGeometry lengths -> (URDF joint whose origin holds it, the direction in its parent frame).
KATANA_LENGTH_ORIGINS: dict[str, tuple[str, np.ndarray]] = {
    "base_height_m": ("katana_m1", _Z),
    "link2_m": ("katana_m3", _X),
    "link3_m": ("katana_m4", _X),
    "link4_m": ("katana_m5", _X),
    "link5_m": ("katana_tool_joint", _X),
    "block_offset_m": ("red_block_joint", _Z),
}


def humanoid_urdf_offsets_deg(offsets_deg: Mapping[str, float]) -> dict[str, float]:
    """Zero offsets by URDF joint (deg) from offsets by encoder joint and per-eye name."""
    out: dict[str, float] = {}
    for urdf_joint, sources in HUMANOID_URDF_COUPLING.items():
        v = sum(f * float(offsets_deg.get(n, 0.0)) for n, f in sources)
        eye = urdf_joint.split("_")[0]
        if eye in ("left", "right"):  # per-eye misalignments on top of the shared joints
            v += float(offsets_deg.get(f"{eye}_eye_{urdf_joint.rsplit('_', 1)[1]}", 0.0))
        if v != 0.0:
            out[urdf_joint] = v
    return out


def humanoid_edits(geom: Any, nominal: Any) -> dict[str, OriginEdit]:
    """The origin edits that turn the nominal humanoid URDF (of ``HumanoidGeometry`` ``nominal``) into
    ``geom``'s: its a/d changes and zero offsets."""
    if geom.h0 != nominal.h0:
        raise KinematicsError("a humanoid geometry with another base frame (h0) is not an edit of the URDF")
    shifts: dict[str, np.ndarray] = {}
    for fname, origins in HUMANOID_LINK_ORIGINS.items():
        links, ref = _links(geom, fname), _links(nominal, fname)
        for (joints, rot), link, nom in zip(origins, links, ref, strict=True):
            if (link.alpha_rad, link.offset_rad) != (nom.alpha_rad, nom.offset_rad):
                raise KinematicsError(f"{fname}: only the a and d of a link are edits of the URDF")
            if rot is None:
                rot = rot_z(nominal.arm_torso_yaw_link.offset_rad - nominal.eye_torso_yaw_link.offset_rad)[:3, :3]
            delta = rot @ ((link.a_m - nom.a_m) * _X + (link.d_m - nom.d_m) * _Z)
            if np.any(delta != 0.0):
                for j in joints:
                    shifts[j] = shifts.get(j, np.zeros(3)) + delta
    known = set(HUMANOID_JOINT_NAMES) | set(EYE_OFFSET_NAMES)
    unknown = set(geom.joint_offsets_deg) - known
    if unknown:
        raise KinematicsError(f"joint offset for unknown joint '{sorted(unknown)[0]}'")
    offsets = humanoid_urdf_offsets_deg(geom.joint_offsets_deg)
    turns = {j: OriginEdit.turn_z(math.radians(v)) for j, v in offsets.items()}
    return merge_edits({j: OriginEdit.shift(d) for j, d in shifts.items()}, turns)


def placer_edits(geom: Any, nominal: Any, block_seat: np.ndarray | None = None) -> dict[str, OriginEdit]:
    """The origin edits that turn the nominal placer URDF (of ``KatanaGeometry`` ``nominal``) into
    ``geom``'s, the block sitting at ``block_seat`` (``nominal_block_T_true_block``) in the fingers."""
    shifts = {}
    for name, (joint, direction) in KATANA_LENGTH_ORIGINS.items():
        d = getattr(geom, name) - getattr(nominal, name)
        if d != 0.0:
            shifts[joint] = OriginEdit.shift(d * direction)
    if geom.block_size_m != nominal.block_size_m:
        raise KinematicsError("a placer with another block size is not an edit of the URDF")
    turns = {n: OriginEdit.turn_z(math.radians(float(v))) for n, v in geom.joint_offsets_deg.items() if v != 0.0}
    unknown = set(turns) - set(KATANA_MOTOR_NAMES)
    if unknown:
        raise KinematicsError(f"joint offset for unknown Katana motor '{sorted(unknown)[0]}'")
    seat = {} if block_seat is None else {"red_block_joint": OriginEdit(post=np.asarray(block_seat, dtype=float))}
    return merge_edits(shifts, turns, seat)


def _links(geom: Any, fname: str) -> tuple[DHLink, ...]:
    value = getattr(geom, fname)
    return (value,) if isinstance(value, DHLink) else tuple(value)


def _key(geom) -> tuple:
    return tuple((f.name, tuple(sorted(v.items())) if isinstance(v := getattr(geom, f.name), dict) else v)
                 for f in fields(geom))


_DOCS: dict[tuple, UrdfDocument] = {}
_THREAD = threading.local()  # a model holds its last configuration: one set of models per thread
_CACHE_SIZE = 64


def _cached(cache: dict, key: tuple, make):
    value = cache.get(key)
    if value is None:
        if len(cache) >= _CACHE_SIZE:
            cache.pop(next(iter(cache)))
        value = cache[key] = make()
    return value


def nominal_document(which: str, files: DescriptionFiles = NOMINAL_FILES) -> UrdfDocument:
    """The nominal description file of ``"humanoid"`` or ``"placer"``, read once."""
    return _cached(_DOCS, (which, files), files.humanoid if which == "humanoid" else files.placer)


def humanoid_document(geom: Any, nominal: Any, files: DescriptionFiles = NOMINAL_FILES) -> UrdfDocument:
    """The humanoid URDF of ``geom``: the nominal file, its origins edited (the nominal file itself when
    ``geom`` is ``nominal``)."""
    def make() -> UrdfDocument:
        base = nominal_document("humanoid", files)
        edits = humanoid_edits(geom, nominal)
        return base.edited(edits, f"{base.source} (edited)") if edits else base

    return _cached(_DOCS, ("humanoid-edited", files, _key(geom)), make)


def placer_document(geom: Any, nominal: Any, block_seat: np.ndarray | None = None,
                    files: DescriptionFiles = NOMINAL_FILES) -> UrdfDocument:
    def make() -> UrdfDocument:
        base = nominal_document("placer", files)
        edits = placer_edits(geom, nominal, block_seat)
        return base.edited(edits, f"{base.source} (edited)") if edits else base

    seat = None if block_seat is None else np.asarray(block_seat, dtype=float).tobytes()
    return _cached(_DOCS, ("placer-edited", files, _key(geom), seat), make)


class HumanoidUrdf:
    """The humanoid's pinocchio model driven by its encoder joints (deg, by canonical name): the URDF
    joints are the encoder angles through ``HUMANOID_URDF_COUPLING`` (the eye pans from version and
    vergence); frames by URDF link name (``HUMANOID_FRAME_LINKS``)."""

    def __init__(self, model: UrdfModel) -> None:
        self.urdf = model
        coupling = np.zeros((len(HUMANOID_URDF_JOINTS), len(HUMANOID_JOINT_NAMES)))
        for r, joint in enumerate(HUMANOID_URDF_JOINTS):
            for name, factor in HUMANOID_URDF_COUPLING[joint]:
                coupling[r, HUMANOID_JOINT_NAMES.index(name)] = math.radians(factor)
        self._coupling = coupling
        self._qi = np.array([model.q_index[j] for j in HUMANOID_URDF_JOINTS])
        self._nq = model.model.nq

    def update(self, joints_deg, jacobians: bool = False) -> None:
        """Forward kinematics of one configuration (a mapping by name, or a (16,) array in canonical order)."""
        v = joint_vector(joints_deg, HUMANOID_JOINT_NAMES, "humanoid joint")
        if v.ndim != 1:
            raise KinematicsError(f"expected one humanoid configuration, got shape {v.shape}")
        q = np.zeros(self._nq)
        q[self._qi] = self._coupling @ v
        self.urdf.update(q, jacobians)

    def update_rad(self, angles_rad: Mapping[str, float], jacobians: bool = False) -> None:
        """Forward kinematics from URDF joint angles (rad) by name (for loops that keep their own vector)."""
        self.urdf.update(self.urdf.configuration(angles_rad), jacobians)

    def pose(self, link: str) -> np.ndarray:
        return self.urdf.frame_pose(link)

    def jacobian(self, link: str, joints) -> np.ndarray:
        """(6, n) of the link frame's origin per rad of the named torso / arm joints (their own URDF joints)."""
        return self.urdf.frame_jacobian(link, joints)


class PlacerUrdf:
    """The placer's pinocchio model driven by its motor angles (deg; the gripper entry of a mapping is ignored)."""

    def __init__(self, model: UrdfModel) -> None:
        self.urdf = model
        self._qi = np.array([model.q_index[n] for n in KATANA_MOTOR_NAMES])
        self._nq = model.model.nq

    def update(self, motors_deg) -> None:
        m = joint_vector(motors_deg, KATANA_MOTOR_NAMES, "Katana motor", ignore=(KATANA_GRIPPER_NAME,))
        if m.ndim != 1:
            raise KinematicsError(f"expected 5 Katana motor angles, got shape {m.shape}")
        q = np.zeros(self._nq)
        q[self._qi] = np.radians(m)
        self.urdf.update(q)

    def pose(self, link: str) -> np.ndarray:
        return self.urdf.frame_pose(link)


def humanoid_model(geom: Any, nominal: Any) -> HumanoidUrdf:
    """The pinocchio model of humanoid geometry ``geom`` (cached per geometry and thread)."""
    return _model_of(geom, "humanoid", lambda: HumanoidUrdf(UrdfModel(humanoid_document(geom, nominal))))


def placer_model(geom: Any, nominal: Any) -> PlacerUrdf:
    return _model_of(geom, "placer", lambda: PlacerUrdf(UrdfModel(placer_document(geom, nominal))))


def _model_of(geom, which: str, make):
    # the same geometry object again (the common case in loops) is found by identity, without its key
    last = getattr(_THREAD, "last", None)
    if last is None:
        last = _THREAD.last = {}
    hit = last.get(which)
    if hit is not None and hit[0] is geom:
        return hit[1]
    model = _cached(_models(), (which, _key(geom)), make)
    last[which] = (geom, model)
    return model


def _models() -> dict[tuple, object]:
    models = getattr(_THREAD, "models", None)
    if models is None:
        models = _THREAD.models = {}
    return models
