"""The parametrised robot model that identification fits: what a real robot gets wrong about its description.

Parameters are named, in the robot's vocabulary, with their nominal value and a prior spread:
encoder zero offsets of the joints that move the eyes, per-eye camera mounting rotation, per-eye
intrinsics (focal lengths, principal point, radial distortion k1, k2), and the transform from the
frame the targets are given in (the placer's, or the humanoid's root through a registration) to the
humanoid's root frame. ``RobotModel`` projects target points into both eyes for many samples at once
(vectorised DH chains), which is what the reprojection objective and its Jacobian evaluate.

Conventions as ``drivers.description``: root frame x backward, y right, z up; eye optical frames z
forward, x image-right, y image-down; a mounting rotation post-multiplies the eye pose as
``Rz(roll) Ry(pan) Rx(tilt)`` in the optical frame (x tilt, y pan, z roll).
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from drivers import description as kin
from drivers.description import CameraIntrinsics, HumanoidGeometry

EYES = ("left", "right")
OFFSET_JOINTS: tuple[str, ...] = (*kin.TORSO_JOINT_NAMES, *kin.NECK_JOINT_NAMES, *kin.EYE_JOINT_NAMES)
CAMERA_FIELDS: tuple[str, ...] = ("fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2")
MOUNT_FIELDS: tuple[str, ...] = ("tilt_deg", "pan_deg", "roll_deg")
TARGET_FIELDS: tuple[str, ...] = ("tx_m", "ty_m", "tz_m", "rx_deg", "ry_deg", "rz_deg")

# The default free set. Left out: the per-eye mounting pans (the version and vergence offsets are
# the same two directions) and the left eye's mounting tilt (the shared eye-tilt offset is).
DEFAULT_FREE: tuple[str, ...] = (
    "offset.*",
    "mount.right.tilt_deg",
    "mount.*.roll_deg",
    "camera.*",
    "target.*",
)


class ModelError(ValueError):
    """A parameter name or free-set pattern is unknown, or a value is unusable."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    unit: str
    nominal: float
    prior_sigma: float  # spread of the prior around the nominal value (same unit)


def parameter_specs(camera: CameraIntrinsics = kin.NOMINAL_CAMERA, target_known: bool = True) -> list[ParamSpec]:
    """Every parameter of the model, in vector order. ``target_known``: the targets' frame is the
    root frame through a registration (small prior); otherwise the transform is free (e.g. the
    placer's frame of a recorded dataset, known only from an initial estimate)."""
    specs = [ParamSpec(f"offset.{j}_deg", "deg", 0.0, 10.0) for j in OFFSET_JOINTS]
    for eye in EYES:
        specs += [ParamSpec(f"mount.{eye}.{m}", "deg", 0.0, 5.0) for m in MOUNT_FIELDS]
    for eye in EYES:
        specs += [
            ParamSpec(f"camera.{eye}.fx_px", "px", camera.fx_px, 80.0),
            ParamSpec(f"camera.{eye}.fy_px", "px", camera.fy_px, 80.0),
            ParamSpec(f"camera.{eye}.cx_px", "px", camera.cx_px, 60.0),
            ParamSpec(f"camera.{eye}.cy_px", "px", camera.cy_px, 60.0),
            ParamSpec(f"camera.{eye}.k1", "", camera.k1, 0.5),
            ParamSpec(f"camera.{eye}.k2", "", camera.k2, 0.3),
        ]
    t_sigma, r_sigma = (0.02, 3.0) if target_known else (1.0, 90.0)
    specs += [ParamSpec(f"target.{f}", "m" if f.endswith("_m") else "deg", 0.0,
                        t_sigma if f.endswith("_m") else r_sigma) for f in TARGET_FIELDS]
    return specs


PARAMETER_NAMES: tuple[str, ...] = tuple(s.name for s in parameter_specs())


def select_free(patterns: Sequence[str]) -> list[str]:
    """Parameter names matched by glob patterns (``offset.*``, ``camera.left.fx_px``); ``!pattern``
    removes names. Raises ``ModelError`` for a pattern that matches nothing."""
    chosen: list[str] = []
    for raw in patterns:
        pat = raw.strip()
        if not pat:
            continue
        remove = pat.startswith("!")
        pat = pat.lstrip("!")
        hits = [n for n in PARAMETER_NAMES if fnmatch.fnmatchcase(n, pat)]
        if not hits:
            raise ModelError(f"free-parameter pattern '{pat}' matches no parameter "
                             f"(e.g. {', '.join(PARAMETER_NAMES[:3])})")
        if remove:
            chosen = [n for n in chosen if n not in hits]
        else:
            chosen += [n for n in hits if n not in chosen]
    return [n for n in PARAMETER_NAMES if n in chosen]


def target_transform(values: Mapping[str, float], root_T_target0: np.ndarray) -> np.ndarray:
    """``root_T_target`` = the correction (rotation vector in deg, translation in m) after the initial one."""
    delta = np.eye(4)
    rv = np.radians([values["target.rx_deg"], values["target.ry_deg"], values["target.rz_deg"]])
    delta[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    delta[:3, 3] = (values["target.tx_m"], values["target.ty_m"], values["target.tz_m"])
    return delta @ np.asarray(root_T_target0, dtype=float)


def mount_rotation(tilt_deg: float, pan_deg: float, roll_deg: float) -> np.ndarray:
    return kin.rpy_matrix(math.radians(tilt_deg), math.radians(pan_deg), math.radians(roll_deg))


def camera_from(values: Mapping[str, float], eye: str, base: CameraIntrinsics = kin.NOMINAL_CAMERA) -> CameraIntrinsics:
    return replace(base, **{f: float(values[f"camera.{eye}.{f}"]) for f in CAMERA_FIELDS})


def geometry_from(values: Mapping[str, float], base: HumanoidGeometry = kin.NOMINAL_HUMANOID) -> HumanoidGeometry:
    return base.with_joint_offsets({j: float(values[f"offset.{j}_deg"]) for j in OFFSET_JOINTS})


# --------------------------------------------------------------------------------------------------
# vectorised forward kinematics of the eye chains


def _dh_batch(link: kin.DHLink, q_rad: np.ndarray) -> np.ndarray:
    th = q_rad + link.offset_rad
    ct, st = np.cos(th), np.sin(th)
    ca, sa = math.cos(link.alpha_rad), math.sin(link.alpha_rad)
    out = np.zeros((q_rad.shape[0], 4, 4))
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2], out[:, 0, 3] = ct, -st * ca, st * sa, link.a_m * ct
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2], out[:, 1, 3] = st, ct * ca, -ct * sa, link.a_m * st
    out[:, 2, 1], out[:, 2, 2], out[:, 2, 3] = sa, ca, link.d_m
    out[:, 3, 3] = 1.0
    return out


def eye_poses_batch(
    geom: HumanoidGeometry, joints_deg: Mapping[str, np.ndarray], eye: str, mount: np.ndarray | None = None
) -> np.ndarray:
    """``root_T_eye`` (N, 4, 4) for joint angle arrays (deg, by canonical name), as ``kin.eye_pose``
    (including ``geom``'s offsets) followed by the mounting rotation ``mount`` (3x3 or 4x4)."""
    n = len(next(iter(joints_deg.values())))
    j = {name: np.asarray(joints_deg.get(name, np.zeros(n)), dtype=float)
         for name in (*kin.TORSO_JOINT_NAMES, *kin.HEAD_JOINT_NAMES)}
    o = geom.offset_deg
    sign = 1.0 if eye == "left" else -1.0
    pan = j["eyes_version"] + sign * 0.5 * j["eyes_vergence"]
    q = [j[nm] + o(nm) for nm in kin.TORSO_JOINT_NAMES]
    q += [j[nm] + o(nm) for nm in kin.NECK_JOINT_NAMES]
    q.append(j["eyes_tilt"] + o("eyes_tilt") + o(f"{eye}_eye_tilt"))
    q.append(pan + o("eyes_version") + sign * 0.5 * o("eyes_vergence") + o(f"{eye}_eye_pan"))
    eye_links = geom.left_eye_links if eye == "left" else geom.right_eye_links
    links = [*geom.torso_links, geom.eye_torso_yaw_link, *geom.neck_links, *eye_links]
    t = np.broadcast_to(geom.h0_matrix(), (n, 4, 4))
    for link, qd in zip(links, q, strict=True):
        t = t @ _dh_batch(link, np.radians(qd))
    if mount is not None:
        m = np.eye(4)
        m[:3, :3] = np.asarray(mount)[:3, :3]
        t = t @ m
    return t


def project_batch(cam: CameraIntrinsics, root_T_eye: np.ndarray, points_root: np.ndarray) -> np.ndarray:
    """Root points (N, 3) seen through per-sample eye poses (N, 4, 4) -> distorted pixels (N, 2)."""
    r = root_T_eye[:, :3, :3]
    pe = np.einsum("nji,nj->ni", r, points_root - root_T_eye[:, :3, 3])
    return cam.project(pe)


@dataclass
class RobotModel:
    """Full parameter vector <-> the robot it describes; projects targets for many samples at once."""

    specs: list[ParamSpec]
    root_T_target0: np.ndarray = field(default_factory=lambda: np.eye(4))
    base_geometry: HumanoidGeometry = kin.NOMINAL_HUMANOID
    base_camera: CameraIntrinsics = kin.NOMINAL_CAMERA

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.specs]

    def nominal_vector(self) -> np.ndarray:
        return np.array([s.nominal for s in self.specs])

    def as_dict(self, vector: np.ndarray) -> dict[str, float]:
        return {s.name: float(v) for s, v in zip(self.specs, vector, strict=True)}

    def _eye_views(self, vector: np.ndarray, joints_deg: Mapping[str, np.ndarray], targets: np.ndarray):
        """Per eye: (index, root_T_eye (N, 4, 4), camera, targets in root (N, 3))."""
        v = self.as_dict(vector)
        geom = geometry_from(v, self.base_geometry)
        rt = target_transform(v, self.root_T_target0)
        p_root = targets @ rt[:3, :3].T + rt[:3, 3]
        for k, eye in enumerate(EYES):
            mount = mount_rotation(*(v[f"mount.{eye}.{m}"] for m in MOUNT_FIELDS))
            yield k, eye_poses_batch(geom, joints_deg, eye, mount), camera_from(v, eye, self.base_camera), p_root

    def ray_residual(self, vector: np.ndarray, joints_deg: Mapping[str, np.ndarray], targets: np.ndarray,
                     uv: np.ndarray) -> np.ndarray:
        """(N, 6) focal length times the difference of the unit rays to the target and through the
        detected pixel, per eye: about the pixel error near the image centre, and smooth when the
        target is behind an eye (a start far from the solution)."""
        out = np.empty((targets.shape[0], 6))
        for k, poses, cam, p_root in self._eye_views(vector, joints_deg, targets):
            pe = np.einsum("nji,nj->ni", poses[:, :3, :3], p_root - poses[:, :3, 3])
            pe /= np.linalg.norm(pe, axis=1, keepdims=True)
            out[:, 3 * k : 3 * k + 3] = cam.fx_px * (pe - cam.rays(uv[:, 2 * k : 2 * k + 2]))
        return out

    def project(self, vector: np.ndarray, joints_deg: Mapping[str, np.ndarray], targets: np.ndarray) -> np.ndarray:
        """(N, 4) predicted pixels ``[u_l, v_l, u_r, v_r]`` of targets (N, 3) given in the targets' frame."""
        out = np.empty((targets.shape[0], 4))
        for k, poses, cam, p_root in self._eye_views(vector, joints_deg, targets):
            out[:, 2 * k : 2 * k + 2] = project_batch(cam, poses, p_root)
        return out
