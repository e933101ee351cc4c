"""The simulated workcell: one pybullet world that owns the TRUE state of both robots.

``World`` holds the humanoid and the placer (Katana) as ``JointPlant``s (kinematic servos that
follow position targets under velocity and acceleration limits; the positions are ENCODER
angles), a ``SimClock`` that steps those servos in fixed substeps whenever simulated time
advances (lockstep), and the true robot of a ``RobotInstance``: the humanoid URDF is generated
from the instance's true geometry (so pybullet's link poses are the true ones), and the placer
stands at the instance's true base pose.

Ground truth (``true_block_position_root``, ``true_eye_pose_root``, ``true_palm_position_root``)
comes from the true forward kinematics; contacts and distances come from pybullet's
``getClosestPoints`` on the true geometry. While the robots move, the world checks for contacts
every ``contact_check_period_s``; a placer that touches the humanoid or the table is frozen
where it is and ``placer_collided`` is raised (what the Katana firmware reports as a crash).

Everything is expressed in the humanoid's root frame (x backward, y right, z up). The pybullet
world frame has the floor at z = 0 and the root ``layout.root_height_m`` above it, same axes.
"""

from __future__ import annotations

import logging
import math
import tempfile
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
from pybullet_utils.bullet_client import BulletClient

from drivers import kinematics as kin
from drivers.base import ManualClock
from sim_devices.instance import RobotInstance
from sim_devices.models import build
from sim_devices.plant import ServoBank

log = logging.getLogger(__name__)

# The nominal placer base in the root frame (what a profile configures); the true one is
# ``RobotInstance.true_placer_base()``.
ROOT_T_KATANA_BASE_NOMINAL: np.ndarray = kin.NOMINAL_LAYOUT.root_T_katana_base()
KATANA_GRIPPER_SPEED_DEG_S = kin.KATANA_MAX_SPEED_DEG_S["katana_m5"]
KATANA_GRIPPER_ACCEL_DEG_S2 = kin.KATANA_MAX_ACCEL_DEG_S2["katana_m5"]


class WorldError(ValueError):
    """Bad input to the world (a pose outside the limits, a block outside the workspace)."""


class WorkspaceError(WorldError):
    """A block position outside the reference-point workspace or out of the placer's reach."""


@dataclass(frozen=True)
class Contact:
    """A pair of true-geometry shapes closer than the query distance (negative = penetrating)."""

    body_a: str
    link_a: str
    body_b: str
    link_b: str
    distance_m: float
    position_root: tuple[float, float, float]
    t_s: float = float("nan")


class SimClock(ManualClock):
    """Simulated time: every advance steps the world's servos in fixed substeps, then the listeners run.

    Servo time is kept in whole substeps; the remainder is carried to the next advance, so servo
    state never runs ahead of ``now()`` and lags it by less than one substep.
    """

    def __init__(self, world: World, substep_s: float = 0.002, start_s: float = 0.0) -> None:
        if not substep_s > 0:
            raise WorldError(f"substep_s must be positive, got {substep_s}")
        super().__init__(start_s)
        self._world = world
        self.substep_s = float(substep_s)
        self._carry_s = 0.0

    def advance(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot advance a clock by a negative time ({dt_s} s)")
        with self._lock:
            self._carry_s += dt_s
            n = int(math.floor(self._carry_s / self.substep_s + 1e-9))
            self._carry_s = max(0.0, self._carry_s - n * self.substep_s)
            t0 = self._t
            self._t += dt_s
            for i in range(n):
                self._world._substep(self.substep_s, t0 + (i + 1) * self.substep_s)
            t = self._t
        for fn in list(self._listeners):
            fn(t)


class World:
    """The true workcell. Build one per experiment; ``close()`` (or a ``with`` block) frees pybullet."""

    def __init__(
        self,
        instance: RobotInstance | None = None,
        *,
        substep_s: float = 0.002,
        contact_check_period_s: float = 0.01,
        stop_placer_on_collision: bool = True,
        humanoid_pose_deg: Mapping[str, float] | None = None,
        placer_motors_deg: Mapping[str, float] | None = None,
        renderer: str = "tiny",
    ) -> None:
        self.instance = RobotInstance.nominal() if instance is None else instance
        self.layout = self.instance.layout
        self.true_humanoid = self.instance.true_humanoid_geometry()
        self.true_katana = self.instance.true_katana_geometry()
        self.root_T_placer_base = self.instance.true_placer_base()
        self.world_T_root = kin.translation(0.0, 0.0, self.layout.root_height_m)
        self.contact_check_period_s = float(contact_check_period_s)
        self.stop_placer_on_collision = stop_placer_on_collision
        self.lock = threading.RLock()  # pybullet is not thread-safe; every client call holds this

        self.humanoid = ServoBank()
        for name in kin.HUMANOID_JOINT_NAMES:
            lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[name]
            self.humanoid.add_joint(
                name, kin.HUMANOID_HOME_DEG[name], kin.HUMANOID_MAX_SPEED_DEG_S[name],
                kin.HUMANOID_MAX_ACCEL_DEG_S2[name], lo, hi,
            )
        self.placer = ServoBank()
        for name in kin.KATANA_MOTOR_NAMES:
            lo, hi = kin.KATANA_MOTOR_LIMITS_DEG[name]
            self.placer.add_joint(
                name, kin.KATANA_PARK_DEG[name], kin.KATANA_MAX_SPEED_DEG_S[name],
                kin.KATANA_MAX_ACCEL_DEG_S2[name], lo, hi,
            )
        self.placer.add_joint(
            kin.KATANA_GRIPPER_NAME, 0.0, KATANA_GRIPPER_SPEED_DEG_S, KATANA_GRIPPER_ACCEL_DEG_S2,
            *kin.KATANA_GRIPPER_LIMITS_DEG,
        )

        self.client = BulletClient(connection_mode=p.DIRECT)
        self.renderer = "tiny"
        self._egl_plugin: int | None = None
        self._bodies_loaded = False
        self._synced: tuple[float, ...] | None = None
        self.use_renderer(renderer)
        if not self._bodies_loaded:
            self._load_bodies()
        self.clock = SimClock(self, substep_s)
        self.placer_collided = False
        self.contact_events: list[Contact] = []
        self._touching: set[tuple[str, str]] = set()
        self._last_contacts: dict[tuple[str, str], list[Contact]] = {}
        self._since_check_s = 0.0
        self._moved = {"humanoid": True, "placer": True}  # since the last contact check
        if humanoid_pose_deg:
            self.set_humanoid_pose_deg(humanoid_pose_deg)
        if placer_motors_deg:
            self.set_placer_motors_deg(placer_motors_deg)
        log.info(
            "world: instance seed %s, placer base %s m (root)",
            self.instance.seed, np.round(self.root_T_placer_base[:3, 3], 4).tolist(),
        )

    # construction ---------------------------------------------------------------------------------

    def use_renderer(self, renderer: str) -> str:
        """Select the renderer ('tiny', 'egl', or 'auto' = EGL where it loads); returns the one in use.

        The EGL plugin only draws bodies loaded after it, so switching to it reloads the bodies.
        'egl' raises ``RenderError`` when the plugin cannot load; 'auto' then falls back to 'tiny'.
        """
        if renderer not in ("tiny", "egl", "auto"):
            raise WorldError(f"renderer must be 'tiny', 'egl' or 'auto', not {renderer!r}")
        if renderer == "tiny":
            self.renderer = "tiny"
        elif self._egl_plugin is not None:
            self.renderer = "egl"
        else:
            from sim_devices.render import RenderError, load_egl_plugin

            with self.lock:
                try:
                    self._egl_plugin = load_egl_plugin(self.client)
                except RenderError as e:
                    if renderer == "egl":
                        raise
                    log.warning("EGL renderer unavailable (%s); using TinyRenderer", e)
                else:
                    self.renderer = "egl"
                    self.client.configureDebugVisualizer(p.COV_ENABLE_SHADOWS, 0)
                    if self._bodies_loaded:
                        for body in list(self.body_names):
                            self.client.removeBody(body)
                        self._load_bodies()
                        self._synced = None
        log.info("world renderer: %s", self.renderer)
        return self.renderer

    def _load_bodies(self) -> None:
        c = self.client
        with tempfile.TemporaryDirectory(prefix="workcell-urdf-") as tmp:
            folder = Path(tmp)

            def load(name: str, text: str, world_T_body: np.ndarray) -> int:
                path = folder / f"{name}.urdf"
                path.write_text(text, encoding="utf-8")
                pos, orn = _pose_to_pybullet(world_T_body)
                return c.loadURDF(str(path), pos, orn, useFixedBase=True)

            world_T_base = self.world_T_root @ self.root_T_placer_base
            self.body_humanoid = load("humanoid", build.humanoid_urdf(self.true_humanoid), self.world_T_root)
            self.body_placer = load("katana", build.katana_urdf(self.true_katana), world_T_base)
            self.body_mount = load("katana_mount", build.katana_mount_urdf(self.true_katana), world_T_base)
            self.body_table = load("table", build.table_urdf(self.layout), self.world_T_root)
        self._bodies_loaded = True
        self.body_names = {
            self.body_humanoid: "humanoid",
            self.body_placer: "placer",
            self.body_mount: "placer_mount",
            self.body_table: "table",
        }
        self._joint_index: dict[int, dict[str, int]] = {}
        self._link_index: dict[int, dict[str, int]] = {}
        self._link_name: dict[int, dict[int, str]] = {}
        base_names = {self.body_humanoid: "root", self.body_placer: "katana_base", self.body_mount: "katana_mount",
                      self.body_table: "table"}
        for body in self.body_names:
            joints, links, names = {}, {}, {-1: base_names[body]}
            for j in range(c.getNumJoints(body)):
                info = c.getJointInfo(body, j)
                joints[info[1].decode()] = j
                links[info[12].decode()] = j
                names[j] = info[12].decode()
            links[base_names[body]] = -1
            self._joint_index[body] = joints
            self._link_index[body] = links
            self._link_name[body] = names
        hj = self._joint_index[self.body_humanoid]
        self._humanoid_urdf_joints = [hj[n] for n in build.HUMANOID_URDF_JOINTS]
        pj = self._joint_index[self.body_placer]
        self._placer_urdf_joints = [pj[n] for n in build.KATANA_URDF_JOINTS]

    # pose setting ---------------------------------------------------------------------------------

    def set_humanoid_pose_deg(self, joints_deg: Mapping[str, float]) -> None:
        """Teleport humanoid joints (encoder angles); the others keep their positions."""
        try:
            kin.check_joint_limits(joints_deg)
        except kin.KinematicsError as e:
            raise WorldError(f"humanoid pose: {e}") from None
        with self.lock:
            for name, value in joints_deg.items():
                self.humanoid.set_joint_position_deg(name, float(value))
            self._moved["humanoid"] = True

    def set_placer_motors_deg(self, motors_deg: Mapping[str, float]) -> None:
        """Teleport placer motors (Katana motor angles, deg); the others keep their positions."""
        limits = {**kin.KATANA_MOTOR_LIMITS_DEG, kin.KATANA_GRIPPER_NAME: kin.KATANA_GRIPPER_LIMITS_DEG}
        try:
            kin.check_joint_limits(motors_deg, limits)
        except kin.KinematicsError as e:
            raise WorldError(f"placer pose: {e}") from None
        with self.lock:
            for name, value in motors_deg.items():
                self.placer.set_joint_position_deg(name, float(value))
            self._moved["placer"] = True

    def place_block_root(
        self, p_root: np.ndarray | tuple[float, float, float], gripper_pitch_deg: float | None = None,
        check_workspace: bool = True,
    ) -> dict[str, float]:
        """Teleport the placer so that the block's centre is truly at ``p_root``; returns the motors.

        Raises ``WorkspaceError`` when the point lies outside the reference-point workspace
        (``layout.block_workspace_*``, unless ``check_workspace`` is off) or out of reach.
        """
        pt = np.asarray(p_root, dtype=float).reshape(3)
        if not np.all(np.isfinite(pt)):
            raise WorkspaceError(f"block position {pt.tolist()} is not finite")
        if check_workspace and not self.layout.in_block_workspace(pt):
            lo, hi = self.layout.block_workspace_min_m, self.layout.block_workspace_max_m
            raise WorkspaceError(
                f"block position ({pt[0]:.3f}, {pt[1]:.3f}, {pt[2]:.3f}) m (root) is outside the workspace "
                f"x [{lo[0]}, {hi[0]}], y [{lo[1]}, {hi[1]}], z [{lo[2]}, {hi[2]}]"
            )
        base_T_root = kin.invert_transform(self.root_T_placer_base)
        base_p = base_T_root[:3, :3] @ pt + base_T_root[:3, 3]
        try:
            motors = kin.katana_ik(self.true_katana, base_p, gripper_pitch_deg)
        except kin.UnreachableError as e:
            raise WorkspaceError(str(e)) from None
        self.set_placer_motors_deg(motors)
        return motors

    def humanoid_joints_deg(self) -> dict[str, float]:
        return {n: self.humanoid.joint_position_deg(n) for n in kin.HUMANOID_JOINT_NAMES}

    def placer_motors_deg(self) -> dict[str, float]:
        return {n: self.placer.joint_position_deg(n) for n in (*kin.KATANA_MOTOR_NAMES, kin.KATANA_GRIPPER_NAME)}

    def is_moving(self) -> bool:
        return _bank_moving(self.humanoid) or _bank_moving(self.placer)

    # ground truth ---------------------------------------------------------------------------------

    def true_block_pose_root(self) -> np.ndarray:
        motors = {n: self.placer.joint_position_deg(n) for n in kin.KATANA_MOTOR_NAMES}
        return self.root_T_placer_base @ kin.katana_block_pose(self.true_katana, motors)

    def true_block_position_root(self) -> np.ndarray:
        return self.true_block_pose_root()[:3, 3].copy()

    def true_eye_pose_root(self, eye: str) -> np.ndarray:
        """``root_T_eye`` of the true robot (optical frame: z forward, x image-right, y image-down)."""
        return kin.eye_pose(self.true_humanoid, self.humanoid_joints_deg(), eye)

    def true_palm_pose_root(self) -> np.ndarray:
        return kin.palm_pose(self.true_humanoid, self.humanoid_joints_deg())

    def true_palm_position_root(self) -> np.ndarray:
        return self.true_palm_pose_root()[:3, 3].copy()

    def true_cameras(self) -> dict[str, kin.CameraIntrinsics]:
        return self.instance.true_cameras()

    # pybullet state -------------------------------------------------------------------------------

    def sync(self) -> None:
        """Push the servo positions into pybullet (cheap when nothing moved)."""
        j = self.humanoid_joints_deg()
        m = [self.placer.joint_position_deg(n) for n in kin.KATANA_MOTOR_NAMES]
        version, vergence = j["eyes_version"], j["eyes_vergence"]
        urdf_values = [
            j["torso_pitch"], j["torso_roll"], j["torso_yaw"], j["neck_pitch"], j["neck_roll"], j["neck_yaw"],
            j["eyes_tilt"], version + vergence / 2.0, j["eyes_tilt"], version - vergence / 2.0,
            *(j[n] for n in kin.ARM_JOINT_NAMES),
        ]
        state = tuple(urdf_values) + tuple(m)
        with self.lock:
            if state == self._synced:
                return
            cid = self.client._client  # direct calls: BulletClient's wrapper costs more than the call
            for idx, v in zip(self._humanoid_urdf_joints, urdf_values, strict=True):
                p.resetJointState(self.body_humanoid, idx, math.radians(v), physicsClientId=cid)
            for idx, v in zip(self._placer_urdf_joints, m, strict=True):
                p.resetJointState(self.body_placer, idx, math.radians(v), physicsClientId=cid)
            self._synced = state

    def link_pose_root(self, body: str, link: str) -> np.ndarray:
        """Pose (4,4) in root of a URDF link frame as pybullet has it (after ``sync``)."""
        bid = {v: k for k, v in self.body_names.items()}[body]
        self.sync()
        with self.lock:
            idx = self._link_index[bid][link]
            if idx == -1:
                pos, orn = self.client.getBasePositionAndOrientation(bid)
            else:
                st = self.client.getLinkState(bid, idx, computeForwardKinematics=True)
                pos, orn = st[4], st[5]
        return kin.invert_transform(self.world_T_root) @ _pybullet_to_pose(pos, orn)

    # contacts and distances -----------------------------------------------------------------------

    def _pairs(self) -> list[tuple[int, int]]:
        return [
            (self.body_humanoid, self.body_placer),
            (self.body_humanoid, self.body_table),
            (self.body_placer, self.body_table),
            (self.body_placer, self.body_mount),
        ]

    def _closest(self, a: int, b: int, max_distance_m: float) -> list[Contact]:
        with self.lock:
            pts = p.getClosestPoints(a, b, max_distance_m, physicsClientId=self.client._client)
        out = []
        if not pts:
            return out
        root_T_world = kin.invert_transform(self.world_T_root)
        for pt in pts:
            if a == self.body_placer and b == self.body_mount and pt[3] == self._link_index[a]["katana_pan_link"]:
                continue  # the turret stands on the column
            pos = root_T_world[:3, :3] @ np.asarray(pt[5]) + root_T_world[:3, 3]
            out.append(
                Contact(
                    self.body_names[a], self._link_name[a][pt[3]], self.body_names[b], self._link_name[b][pt[4]],
                    float(pt[8]), tuple(float(v) for v in pos), self.clock.now(),
                )
            )
        return out

    def true_min_distances(self, max_distance_m: float = 2.0) -> dict[str, float]:
        """Smallest true-geometry distances (m; negative = penetration; ``inf`` beyond max)."""
        self.sync()
        keys = ["humanoid-placer", "humanoid-table", "placer-table", "placer-mount"]
        out = {}
        for key, (a, b) in zip(keys, self._pairs(), strict=True):
            cs = self._closest(a, b, max_distance_m)
            out[key] = min((ct.distance_m for ct in cs), default=math.inf)
        out["arm-body"] = self._arm_body_distance(max_distance_m)
        return out

    def _arm_body_distance(self, max_distance_m: float) -> float:
        h = self.body_humanoid
        li = self._link_index[h]
        best = math.inf
        with self.lock:
            for arm_link in ("l_forearm", "l_hand"):
                for body_link in ("root", "torso_pitch_link", "chest", "head"):
                    pts = self.client.getClosestPoints(h, h, max_distance_m, li[arm_link], li[body_link])
                    for pt in pts:
                        best = min(best, float(pt[8]))
        return best

    def true_contacts(self, margin_m: float = 0.0) -> list[Contact]:
        """Shape pairs of different bodies closer than ``margin_m`` (0: touching or penetrating)."""
        self.sync()
        out = []
        for a, b in self._pairs():
            out.extend(self._closest(a, b, margin_m))
        return out

    def clear_placer_collision(self) -> None:
        self.placer_collided = False

    # stepping -------------------------------------------------------------------------------------

    def _substep(self, dt_s: float, t_s: float) -> None:
        with self.lock:
            for name, bank in (("humanoid", self.humanoid), ("placer", self.placer)):
                if _bank_moving(bank):
                    bank.step(dt_s)
                    self._moved[name] = True
            self._since_check_s += dt_s
            if self._since_check_s + 1e-12 >= self.contact_check_period_s:
                self._since_check_s = 0.0
                if self._moved["humanoid"] or self._moved["placer"]:
                    self._check_contacts(dict(self._moved))
                    self._moved = {"humanoid": False, "placer": False}

    def _check_contacts(self, moved: dict[str, bool]) -> None:
        self.sync()
        contacts = []
        for a, b in self._pairs():
            names = (self.body_names[a], self.body_names[b])
            if any(moved.get(n, False) for n in names):
                contacts.extend(self._closest(a, b, 0.0))
            else:  # neither body moved: whatever touched before still touches
                contacts.extend(self._last_contacts.get(names, []))
        self._last_contacts = {}
        for ct in contacts:
            self._last_contacts.setdefault((ct.body_a, ct.body_b), []).append(ct)
        touching = set()
        freeze = False
        for ct in contacts:
            key = (ct.body_a, ct.body_b)
            new = key not in self._touching and key not in touching
            touching.add(key)
            if new:
                self.contact_events.append(ct)
                log.warning(
                    "contact at t=%.3f s: %s/%s with %s/%s (%.4f m)",
                    ct.t_s, ct.body_a, ct.link_a, ct.body_b, ct.link_b, ct.distance_m,
                )
                # a new placer contact is a crash; once it is cleared the arm may back out of it
                freeze = freeze or "placer" in key
        if freeze:
            self.placer_collided = True
            if self.stop_placer_on_collision:
                log.warning("placer collided: motors frozen")
                for n in self.placer.joint_names():
                    self.placer.set_joint_position_deg(n, self.placer.joint_position_deg(n))
        self._touching = touching

    def step(self, dt_s: float) -> None:
        """Advance simulated time (same as ``world.clock.advance``)."""
        self.clock.advance(dt_s)

    # lifecycle ------------------------------------------------------------------------------------

    def close(self) -> None:
        with self.lock:
            if getattr(self, "client", None) is not None:
                try:
                    if getattr(self, "_egl_plugin", None) is not None:
                        self.client.unloadPlugin(self._egl_plugin)
                        self._egl_plugin = None
                    self.client.disconnect()
                except p.error:
                    pass
                self.client = None  # type: ignore[assignment]

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


def _bank_moving(bank: ServoBank) -> bool:
    """``any(bank.joint_moving(n))`` without the per-name lookups (this runs every substep)."""
    for s in bank._servos.values():
        if abs(s.velocity_deg_s) > 1e-9 or abs(s.target_deg - s.position_deg) > 1e-9:
            return True
    return False


def _pose_to_pybullet(t: np.ndarray) -> tuple[list[float], list[float]]:
    r, pch, y = kin.matrix_to_rpy(t)
    return [float(v) for v in t[:3, 3]], list(p.getQuaternionFromEuler([r, pch, y]))


def _pybullet_to_pose(pos, orn) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    t[:3, 3] = pos
    return t
