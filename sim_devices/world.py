"""The simulated workcell: one pybullet world that owns the TRUE state of both robots.

More in ``docs/modules.md`` (section ``sim_devices.world``).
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

from drivers import description as kin
from drivers.base import ManualClock
from drivers.description.pinocchio_model import UrdfModel
from drivers.description.urdf import (
    HUMANOID_FRAME_LINKS,
    HUMANOID_URDF_COUPLING,
    HUMANOID_URDF_JOINTS,
    NOMINAL_FILES,
    PLACER_FRAME_LINKS,
    PLACER_URDF_JOINTS,
    DescriptionFiles,
)
from drivers.description.urdf_geometry import HumanoidUrdf, PlacerUrdf
from sim_devices.instance import RobotInstance
from sim_devices.models import build
from sim_devices.plant import ServoBank

log = logging.getLogger(__name__)

# The nominal placer base in the root frame (what a profile configures); the true one is
# ``RobotInstance.true_placer_base()``.
ROOT_T_KATANA_BASE_NOMINAL: np.ndarray = kin.NOMINAL_LAYOUT.root_T_katana_base()
KATANA_GRIPPER_SPEED_DEG_S = kin.KATANA_MAX_SPEED_DEG_S["katana_m5"]
KATANA_GRIPPER_ACCEL_DEG_S2 = kin.KATANA_MAX_ACCEL_DEG_S2["katana_m5"]
# Contact checks measure clearances up to this distance (m); a pair of bodies farther apart than
# that is measured again once its links may have travelled this far. A longer query finds more
# shape pairs to measure (getClosestPoints costs some 10% more at 0.1 m than at 0.05 m) but
# halves the checks.
CLEARANCE_QUERY_M = 0.1
# A measured clearance below this (m) is asked again with pybullet's own contact query (distance
# 0), so that what counts as a contact is exactly pybullet's verdict.
CONTACT_QUERY_BELOW_M = 1e-3
def _servo_bank(names, start_deg: Mapping[str, float], speed_deg_s: Mapping[str, float],
                accel_deg_s2: Mapping[str, float], limits_deg: Mapping[str, tuple[float, float]]) -> ServoBank:
    """A bank of the named joints, each at its start angle with its speed, acceleration and limits."""
    bank = ServoBank()
    for name in names:
        lo, hi = limits_deg[name]
        bank.add_joint(name, start_deg[name], speed_deg_s[name], accel_deg_s2[name], lo, hi)
    return bank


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
            self._t += dt_s
            self._world._substeps(self.substep_s, n)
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
        stop_placer_on_collision: bool = True,
        humanoid_pose_deg: Mapping[str, float] | None = None,
        placer_motors_deg: Mapping[str, float] | None = None,
        renderer: str = "tiny",
        description_files: DescriptionFiles = NOMINAL_FILES,
    ) -> None:
        self.instance = RobotInstance.nominal() if instance is None else instance
        self.description_files = description_files
        self.layout = self.instance.layout
        self.true_humanoid = self.instance.true_humanoid_geometry()
        self.true_katana = self.instance.true_katana_geometry()
        seat = self.instance.block_seat()
        self.block_seat = None if np.allclose(seat, np.eye(4), atol=0.0) else seat  # None: the nominal seat
        self.root_T_placer_base = self.instance.true_placer_base()
        self.world_T_root = kin.translation(0.0, 0.0, self.layout.root_height_m)
        self.stop_placer_on_collision = stop_placer_on_collision
        self.lock = threading.RLock()  # pybullet is not thread-safe; every client call holds this

        self.humanoid = _servo_bank(kin.HUMANOID_JOINT_NAMES, kin.HUMANOID_HOME_DEG, kin.HUMANOID_MAX_SPEED_DEG_S,
                                    kin.HUMANOID_MAX_ACCEL_DEG_S2, kin.HUMANOID_JOINT_LIMITS_DEG)
        self.placer = _servo_bank(kin.KATANA_MOTOR_NAMES, kin.KATANA_PARK_DEG, kin.KATANA_MAX_SPEED_DEG_S,
                                  kin.KATANA_MAX_ACCEL_DEG_S2, kin.KATANA_MOTOR_LIMITS_DEG)
        self.placer.add_joint(
            kin.KATANA_GRIPPER_NAME, 0.0, KATANA_GRIPPER_SPEED_DEG_S, KATANA_GRIPPER_ACCEL_DEG_S2,
            *kin.KATANA_GRIPPER_LIMITS_DEG,
        )

        self.client = BulletClient(connection_mode=p.DIRECT)
        self.renderer = "tiny"
        self._egl_plugin: int | None = None
        self._bodies_loaded = False
        self._synced: tuple[float, ...] | None = None
        self.render_pin = None  # a SceneState (sim_devices.render) the renderers draw instead of now
        self.use_renderer(renderer)
        if not self._bodies_loaded:
            self._load_bodies()
        self.clock = SimClock(self, substep_s)
        self.placer_collided = False
        self.contact_events: list[Contact] = []
        self._touching: set[tuple[str, str]] = set()
        self._last_contacts: dict[tuple[str, str], list[Contact]] = {}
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
            from sim_devices.egl import RenderError, load_egl_plugin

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
            # the same description files the drivers load, edited by this robot's differences; the truth
            # readers compute on the very files pybullet loads
            humanoid_doc = self.instance.humanoid_urdf(self.description_files)
            placer_doc = self.instance.placer_urdf(self.description_files)
            self._true_humanoid_urdf = HumanoidUrdf(UrdfModel(humanoid_doc))
            self._true_placer_urdf = PlacerUrdf(UrdfModel(placer_doc))
            self.body_humanoid = load("humanoid", humanoid_doc.text, self.world_T_root)
            self.body_placer = load("katana", placer_doc.text, world_T_base)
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
        self._humanoid_urdf_joints = [hj[n] for n in HUMANOID_URDF_JOINTS]
        pj = self._joint_index[self.body_placer]
        self._placer_urdf_joints = [pj[n] for n in PLACER_URDF_JOINTS]
        self._set_travel_weights()
        # per pair of bodies: the clearance at its last check (m, capped at CLEARANCE_QUERY_M; < 0
        # when touching) and how far its links may have travelled since (m; inf: not checked yet)
        self._clearance_m: dict[tuple[int, int], float] = dict.fromkeys(self._pairs(), 0.0)
        self._travel_m: dict[tuple[int, int], float] = dict.fromkeys(self._pairs(), math.inf)
        self._check_pending = True

    def _lever_arms_m(self, body: int) -> dict[int, float]:
        """For every joint of ``body``: the farthest any collision shape downstream of it can be from
        its origin (m), in any configuration.

        Revolute and fixed joints keep the distance from a link's frame origin to its parent's
        invariant, and a link's shapes stay inside a sphere about its frame origin (reaching the
        farthest corner of their bounding box), so the chain of those distances plus the sphere
        bounds every point of the subtree. A point turning about the joint's axis by d(theta)
        moves at most that far times d(theta). A joint of another kind gets an infinite lever
        arm (its body is then checked at every substep it moves).
        """
        c = self.client
        n = c.getNumJoints(body)
        base_pos = np.asarray(c.getBasePositionAndOrientation(body)[0])
        parent, origin, radius, kind = {}, {}, {}, {}
        for k in range(n):
            info = c.getJointInfo(body, k)
            parent[k], kind[k] = int(info[16]), int(info[2])
            origin[k] = np.asarray(c.getLinkState(body, k, computeForwardKinematics=True)[4])
            if c.getCollisionShapeData(body, k):
                lo, hi = (np.asarray(v) for v in c.getAABB(body, k))
                corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
                radius[k] = float(np.max(np.linalg.norm(corners - origin[k], axis=1)))
        seg = {k: float(np.linalg.norm(origin[k] - (origin[parent[k]] if parent[k] >= 0 else base_pos)))
               for k in range(n)}
        if any(v not in (p.JOINT_REVOLUTE, p.JOINT_FIXED) for v in kind.values()):
            return dict.fromkeys(range(n), math.inf)
        out = dict.fromkeys(range(n), 0.0)
        for k, r in radius.items():
            # walk up from link k: every joint met has k downstream, at most the chain walked so far
            chain, i = 0.0, k
            while i >= 0:
                out[i] = max(out[i], chain + r)
                chain += seg[i]
                i = parent[i]
        return out

    def _set_travel_weights(self) -> None:
        """Each servo's weight in ``ServoBank.step``'s path length: metres per degree that a point of its
        robot can move at most (from the URDF joints it drives and their lever arms)."""
        per_deg = math.pi / 180.0
        lever = self._lever_arms_m(self.body_humanoid)
        hj = self._joint_index[self.body_humanoid]
        weights: dict[str, float] = dict.fromkeys(kin.HUMANOID_JOINT_NAMES, 0.0)
        for urdf_name, sources in HUMANOID_URDF_COUPLING.items():
            for name, factor in sources:
                weights[name] += abs(factor) * lever[hj[urdf_name]] * per_deg
        for name, w in weights.items():
            self.humanoid.set_travel_weight(name, w)
        lever = self._lever_arms_m(self.body_placer)
        pj = self._joint_index[self.body_placer]
        for name in PLACER_URDF_JOINTS:  # the gripper is not part of the pybullet body
            self.placer.set_travel_weight(name, lever[pj[name]] * per_deg)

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
            self._teleported(self.body_humanoid)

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
            self._teleported(self.body_placer)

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
            # the block sits off the nominal seat: aim the nominal block point so the true one lands
            aim = base_p.copy()
            for _ in range(6 if self.block_seat is not None else 0):
                block = kin.katana_block_pose(self.true_katana, motors) @ self.block_seat
                miss = base_p - block[:3, 3]
                if np.linalg.norm(miss) < 1e-9:
                    break
                aim = aim + miss
                motors = kin.katana_ik(self.true_katana, aim, gripper_pitch_deg)
        except kin.UnreachableError as e:
            raise WorkspaceError(str(e)) from None
        self.set_placer_motors_deg(motors)
        return motors

    def regrasp(self, grasp: int | None = None) -> int:
        """The placer puts the block down and grasps it again: it sits anew in the gripper (the
        instance's seating of grasp ``grasp``, default the next one). Returns the grasp index."""
        g = self.instance.grasp + 1 if grasp is None else int(grasp)
        with self.lock:
            self.instance = self.instance.regrasped(g)
            self.block_seat = self.instance.block_seat()
            for body in list(self.body_names):
                self.client.removeBody(body)
            self._load_bodies()
            self._synced = None
        return g

    def _teleported(self, body: int) -> None:
        # a jump has no path to bound: the pairs of this body are checked at the next substep
        for pair in self._travel_m:
            if body in pair:
                self._travel_m[pair] = math.inf
        self._check_pending = True

    def humanoid_joints_deg(self) -> dict[str, float]:
        return {n: self.humanoid.joint_position_deg(n) for n in kin.HUMANOID_JOINT_NAMES}

    def placer_motors_deg(self) -> dict[str, float]:
        return {n: self.placer.joint_position_deg(n) for n in (*kin.KATANA_MOTOR_NAMES, kin.KATANA_GRIPPER_NAME)}

    def is_moving(self) -> bool:
        return self.humanoid.moving or self.placer.moving

    # ground truth ---------------------------------------------------------------------------------

    def true_block_pose_root(self) -> np.ndarray:
        motors = {n: self.placer.joint_position_deg(n) for n in kin.KATANA_MOTOR_NAMES}
        with self.lock:
            self._true_placer_urdf.update(motors)
            return self.root_T_placer_base @ self._true_placer_urdf.pose(PLACER_FRAME_LINKS["block"])

    def true_block_position_root(self) -> np.ndarray:
        return self.true_block_pose_root()[:3, 3].copy()

    def true_eye_pose_root(self, eye: str, joints_deg: Mapping[str, float] | None = None) -> np.ndarray:
        """``root_T_eye`` of the true robot (optical frame: z forward, x image-right, y image-down), now
        or at the given true joint angles."""
        if eye not in ("left", "right"):
            raise WorldError(f"eye must be 'left' or 'right', not {eye!r}")
        with self.lock:
            self._true_humanoid_urdf.update(self.humanoid_joints_deg() if joints_deg is None else joints_deg)
            return self._true_humanoid_urdf.pose(HUMANOID_FRAME_LINKS[f"{eye}_camera"])

    def true_palm_pose_root(self) -> np.ndarray:
        with self.lock:
            self._true_humanoid_urdf.update(self.humanoid_joints_deg())
            return self._true_humanoid_urdf.pose(HUMANOID_FRAME_LINKS["palm"])

    def true_palm_position_root(self) -> np.ndarray:
        return self.true_palm_pose_root()[:3, 3].copy()

    def true_cameras(self) -> dict[str, kin.CameraIntrinsics]:
        return self.instance.true_cameras()

    # pybullet state -------------------------------------------------------------------------------

    def sync(self) -> None:
        """Push the servo positions into pybullet (cheap when nothing moved); while ``render_pin``
        holds a past scene state (a camera drawing the exposure of an earlier frame), that one."""
        pin = self.render_pin
        if pin is None:
            j = self.humanoid_joints_deg()
            m = [self.placer.joint_position_deg(n) for n in kin.KATANA_MOTOR_NAMES]
        else:
            j = pin.humanoid_deg
            m = [pin.motors_deg[n] for n in kin.KATANA_MOTOR_NAMES]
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
            # one batch call per body (one forward-kinematics update instead of one per joint)
            p.resetJointStatesMultiDof(self.body_humanoid, self._humanoid_urdf_joints,
                                       [[math.radians(v)] for v in urdf_values], physicsClientId=cid)
            p.resetJointStatesMultiDof(self.body_placer, self._placer_urdf_joints,
                                       [[math.radians(v)] for v in m], physicsClientId=cid)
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

    def _min_distance(self, a: int, b: int, max_distance_m: float) -> float:
        """The smallest distance between bodies ``a`` and ``b`` (``max_distance_m`` when none is closer),
        with the same exclusions as :meth:`_closest`."""
        with self.lock:
            pts = p.getClosestPoints(a, b, max_distance_m, physicsClientId=self.client._client)
        if not pts:
            return max_distance_m
        skip = self._link_index[a]["katana_pan_link"] if a == self.body_placer and b == self.body_mount else None
        return min((float(pt[8]) for pt in pts if skip is None or pt[3] != skip), default=max_distance_m)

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

    def _substeps(self, dt_s: float, n: int) -> None:
        """``n`` servo substeps of ``dt_s``, with the contact checks they call for.

        Stretches of substeps during which no pair can come within its last clearance (the
        servos' travel bound says so, and no check is pending) are stepped joint by joint without
        the per-substep bookkeeping; the substep at which a check may be due is stepped alone.
        """
        with self.lock:
            remaining = n
            while remaining > 0:
                m = remaining
                while m > 0 and not self._clear_for(m * dt_s):
                    m //= 2
                if m == 0:
                    self._substep(dt_s)
                    remaining -= 1
                    continue
                travel_h = self.humanoid.step_n(dt_s, m)
                travel_p = self.placer.step_n(dt_s, m)
                h, pl = self.body_humanoid, self.body_placer
                for pair in self._travel_m:
                    self._travel_m[pair] += (travel_h if h in pair else 0.0) + (travel_p if pl in pair else 0.0)
                remaining -= m

    def _clear_for(self, duration_s: float) -> bool:
        """No pair can be due for a check during the next ``duration_s`` of stepping."""
        if self._check_pending:
            return False
        bound_h = self.humanoid.travel_bound(duration_s)
        bound_p = self.placer.travel_bound(duration_s)
        if not (bound_h or bound_p):
            return True
        h, pl = self.body_humanoid, self.body_placer
        for pair, t in self._travel_m.items():
            reach = t + (bound_h if h in pair else 0.0) + (bound_p if pl in pair else 0.0)
            if reach > t and reach >= self._clearance_m[pair]:
                return False
        return True

    def _substep(self, dt_s: float) -> None:
        with self.lock:
            travel_h = self.humanoid.step(dt_s)
            travel_p = self.placer.step(dt_s)
            if not (travel_h or travel_p or self._check_pending):
                return
            self._check_pending = False
            due = False
            h, pl = self.body_humanoid, self.body_placer
            for pair, t in self._travel_m.items():
                if travel_h and h in pair:
                    t += travel_h
                if travel_p and pl in pair:
                    t += travel_p
                self._travel_m[pair] = t
                # touching pairs (clearance < 0) are checked again whenever they move at all
                due = due or (t > 0.0 and t >= self._clearance_m[pair])
            if due:
                self._check_contacts()

    def _check_contacts(self) -> None:
        """Measure every pair whose links may have closed its last clearance, then raise new contacts.

        The travel of a robot is bounded by ``ServoBank.step``'s weighted path length: each joint's
        weight is the farthest any collision shape downstream of it can be from its axis (see
        ``_lever_arms_m``), so no point of the robot moves farther than that sum. While the travel
        since a pair's last check stays below the clearance measured then, the pair cannot touch;
        at the first substep where it could, it is measured again. Pairs not measured keep their
        state: clear, or the contacts they had (neither body moved).
        """
        self.sync()
        checked = False
        for pair in self._travel_m:
            t = self._travel_m[pair]
            if not (t > 0.0 and t >= self._clearance_m[pair]):
                continue
            checked = True
            a, b = pair
            d_min = self._min_distance(a, b, CLEARANCE_QUERY_M)
            if d_min < CONTACT_QUERY_BELOW_M:
                found = self._closest(a, b, 0.0)
                d_min = min(d_min, *(ct.distance_m for ct in found)) if found else max(d_min, 0.0)
            else:
                found = []
            names = (self.body_names[a], self.body_names[b])
            self._last_contacts[names] = found
            self._clearance_m[pair] = -1.0 if found else min(d_min, CLEARANCE_QUERY_M)
            self._travel_m[pair] = 0.0
        if checked:
            self._raise_contacts([ct for cs in self._last_contacts.values() for ct in cs])

    def _raise_contacts(self, contacts: list[Contact]) -> None:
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


def _pose_to_pybullet(t: np.ndarray) -> tuple[list[float], list[float]]:
    r, pch, y = kin.matrix_to_rpy(t)
    return [float(v) for v in t[:3, 3]], list(p.getQuaternionFromEuler([r, pch, y]))


def _pybullet_to_pose(pos, orn) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    t[:3, 3] = pos
    return t
