"""Collision geometry of the workcell: capsules fixed to the frames of both robots' kinematics (the
humanoid's torso, head, arm and hand; the Katana's column, links, gripper and block) and the table
and the placer's foot plate as boxes; :class:`CollisionModel` turns joint angles into capsule ends.

Everything is vectorised over configurations: a collision check of a whole trajectory computes the
frames of every sample in a handful of array operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drivers.description.errors import KinematicsError
from drivers.description.humanoid import (
    NOMINAL_HAND_MARKER,
    NOMINAL_HUMANOID,
    HumanoidGeometry,
    HumanoidKinematics,
)
from drivers.description.katana import NOMINAL_KATANA, KatanaGeometry, PlacerKinematics
from drivers.description.layout import NOMINAL_LAYOUT, WorkcellLayout
from drivers.description.names import HUMANOID_JOINT_NAMES, KATANA_MOTOR_NAMES

# The robot models whose nominal geometry this package holds (names as device profiles give them).
SUPPORTED_HUMANOID_MODELS: tuple[str, ...] = ("icub-v2",)
SUPPORTED_PLACER_MODELS: tuple[str, ...] = ("katana-450-6m90a",)

@dataclass(frozen=True)
class CapsuleSpec:
    """A capsule between two points, each fixed in a frame of its robot's frame stack.

    ``frame_a``/``frame_b`` index the frame stack of ``robot`` ("humanoid" or "placer");
    ``point_a_m``/``point_b_m`` are in those frames. A sphere is a capsule with equal end points.
    ``group`` names the body part for pair rules ("arm", "hand", "head", "torso", "placer_link",
    "placer_base", "gripper", "block").
    """

    name: str
    robot: str
    group: str
    frame_a: int
    point_a_m: tuple[float, float, float]
    frame_b: int
    point_b_m: tuple[float, float, float]
    radius_m: float


@dataclass(frozen=True)
class BoxSpec:
    """A box fixed in the root frame: ``root_T_box`` is its centre pose, ``half_extents_m`` its half sizes."""

    name: str
    root_T_box: np.ndarray
    half_extents_m: tuple[float, float, float]
    group: str = "table"


_O = (0.0, 0.0, 0.0)


def table_box(layout: WorkcellLayout = NOMINAL_LAYOUT, name: str = "table") -> BoxSpec:
    """The table slab of a layout as a box in the root frame."""
    (x0, x1), (y0, y1) = layout.table_x_range_m, layout.table_y_range_m
    t = layout.table_thickness_m
    pose = np.eye(4)
    pose[:3, 3] = (0.5 * (x0 + x1), 0.5 * (y0 + y1), layout.table_top_z_m - 0.5 * t)
    return BoxSpec(name, pose, (0.5 * abs(x1 - x0), 0.5 * abs(y1 - y0), 0.5 * t))


def _attach(frames_zero: np.ndarray, frame: int, point_root) -> tuple[float, float, float]:
    """A root-frame point of the zero pose, expressed in one of the frames of that pose."""
    local = np.linalg.solve(frames_zero[frame], np.append(np.asarray(point_root, dtype=float), 1.0))
    return (float(local[0]), float(local[1]), float(local[2]))


def _capsule(name, robot, group, frames_zero, frame_a, pa_root, frame_b, pb_root, radius_m) -> CapsuleSpec:
    return CapsuleSpec(name, robot, group, frame_a, _attach(frames_zero, frame_a, pa_root), frame_b,
                       _attach(frames_zero, frame_b, pb_root), radius_m)


# Extra radius over the outline of each body, so that the capsules enclose it with some tolerance.
BODY_PADDING_M = 0.004

# The humanoid's outline (m): an iCub-like upper body, the sizes a model of the robot gives.
HUMANOID_OUTLINE = {
    "pelvis_half_m": (0.045, 0.075, 0.035),  # box on the root frame, centre at root z = -0.02
    "pole_radius_m": 0.03,  # the support column below the pelvis, 3 cm behind the root
    "waist_radius_m": 0.045,
    "chest_half_m": (0.05, 0.07, 0.08),  # box on the chest, its top 3 cm above the shoulder base
    "neck_radius_m": 0.02,
    "head_half_m": (0.055, 0.065, 0.065),  # box behind the eyes, centre 2 cm above them
    "eye_radius_m": 0.012,
    "shoulder_radius_m": 0.032,
    "upper_arm_radius_m": 0.028,
    "elbow_radius_m": 0.027,
    "forearm_radius_m": 0.024,
    "hand_half_m": (0.0375, 0.015, 0.03),  # box from the wrist to past the palm frame
}


def humanoid_capsules(
    geom: HumanoidGeometry = NOMINAL_HUMANOID, padding_m: float = BODY_PADDING_M
) -> list[CapsuleSpec]:
    """Capsules enclosing an iCub-like upper body, attached to :class:`HumanoidKinematics` frames.

    Each part of :data:`HUMANOID_OUTLINE` is laid out in the root frame at the zero pose and fixed to
    the frame of the link that carries it: pelvis and support column (root), waist (after torso
    pitch), chest (two capsules, after torso yaw), neck (from the chest to after the neck roll),
    head with the eyes (after the neck yaw), shoulder, upper arm with the elbow, forearm, hand and
    the marker cube on the hand (:class:`HandMarker`, in the hand's group).
    A box is enclosed by a capsule along one of its axes whose radius is the half diagonal of the
    other two.
    """
    o = HUMANOID_OUTLINE
    hk = HumanoidKinematics
    f = HumanoidKinematics(geom.with_joint_offsets({})).frames(np.zeros(len(HUMANOID_JOINT_NAMES)))[0]
    arm = f[hk.ARM_FRAMES]
    pad = padding_m
    out = []

    def cap(name, group, fa, pa, fb, pb, r):
        out.append(_capsule(name, "humanoid", group, f, fa, pa, fb, pb, r + pad))

    px, py, pz = o["pelvis_half_m"]
    cap("pelvis", "torso", 0, (0.0, -py, -0.02), 0, (0.0, py, -0.02), math.hypot(px, pz))
    cap("pole", "torso", 0, (0.03, 0.0, -0.08), 0, (0.03, 0.0, -0.56), o["pole_radius_m"])
    cap("waist", "torso", 1, (0.0, 0.0, 0.0), 1, (0.0, 0.0, 0.04), o["waist_radius_m"])
    cx, cy, cz = o["chest_half_m"]
    top = arm[hk.FRAME_SHOULDER_BASE][2, 3] + 0.03
    for side, y in (("l", -0.5 * cy), ("r", 0.5 * cy)):
        # two vertical capsules, each enclosing one half (in y) of the chest box
        cap(f"chest_{side}", "torso", hk.FRAME_NECK_BASE, (0.0, y, top - 2 * cz), hk.FRAME_NECK_BASE,
            (0.0, y, top), math.hypot(cx, 0.5 * cy))
    neck_base = f[hk.FRAME_NECK_BASE][:3, 3]
    cap("neck", "head", hk.FRAME_NECK_BASE, neck_base - (0, 0, 0.03), hk.HEAD_FRAMES.start + 5,
        neck_base + (0, 0, 0.03), o["neck_radius_m"] + 0.005)
    hx, hy, hz = o["head_half_m"]
    eye_x = f[hk.FRAME_HEAD][0, 3]
    head_c = f[hk.FRAME_HEAD][:3, 3]
    centre = np.array([eye_x + o["eye_radius_m"] + 0.004 + hx, head_c[1], head_c[2] + 0.02])
    # along y; the radius also takes in the eyes in front of the box
    eye_reach = math.hypot(centre[0] - eye_x + o["eye_radius_m"], centre[2] - head_c[2])
    cap("head", "head", hk.FRAME_HEAD, centre - (0, hy, 0), hk.FRAME_HEAD, centre + (0, hy, 0),
        max(math.hypot(hx, hz), eye_reach))
    shoulder, elbow, wrist = arm[4][:3, 3], arm[6][:3, 3], arm[8][:3, 3]
    cap("shoulder", "arm", 4, shoulder, 4, shoulder, o["shoulder_radius_m"])
    # the elbow ball sits on the upper arm's end point (fixed in both the upper arm and elbow frames)
    cap("upper_arm", "arm", 6, shoulder, 6, elbow, max(o["upper_arm_radius_m"], o["elbow_radius_m"]))
    cap("forearm", "arm", 8, elbow, 8, wrist, o["forearm_radius_m"])
    palm = arm[hk.FRAME_PALM]
    ax = palm[:3, 3] - wrist
    ax /= np.linalg.norm(ax)
    mid = 0.5 * (wrist + palm[:3, 3])
    bx, by, bz = o["hand_half_m"]
    cap("hand", "hand", hk.FRAME_PALM, mid - bx * ax, hk.FRAME_PALM, mid + bx * ax, math.hypot(by, bz))
    # the marker cube on the palm (HandMarker), along its x axis
    mk = palm @ NOMINAL_HAND_MARKER.matrix()
    half = 0.5 * NOMINAL_HAND_MARKER.size_m
    cap("hand_marker", "hand", hk.FRAME_PALM, mk[:3, 3] - half * mk[:3, 0], hk.FRAME_PALM, mk[:3, 3] + half * mk[:3, 0],
        math.hypot(half, half))
    return out


# The Katana's outline (m).
KATANA_OUTLINE = {
    "column_radius_m": 0.05,  # the static column, from 5 cm above the plate to under the turret
    "turret_radius_m": 0.048,  # the pan link, the top 7 cm of the base height
    "plate_half_m": (0.08, 0.08, 0.025),  # the foot plate on the table
    "link2_radius_m": 0.033,
    "link3_radius_m": 0.03,
    "link4_radius_m": 0.027,
    "gripper_body_half_m": (0.015, 0.028, 0.006),  # across the gripper's end, before the block
    "finger_reach_m": 0.0394,  # from the block centre to the farthest finger corner
}


def placer_capsules(
    geom: KatanaGeometry = NOMINAL_KATANA, padding_m: float = BODY_PADDING_M
) -> list[CapsuleSpec]:
    """Capsules enclosing the Katana 450 (column, links 2-4, gripper) and the block with the fingers.

    Attached to :class:`PlacerKinematics` frames (the URDF link frames). The block's sphere also
    takes in the finger tips around it, so that a pair rule for the block covers what the hand can
    touch there; the gripper capsule ends just before the block.
    """
    o = KATANA_OUTLINE
    f = PlacerKinematics(geom).frames(np.zeros(len(KATANA_MOTOR_NAMES)))[0]
    p = [fr[:3, 3] for fr in f]
    bh = geom.base_height_m
    pad = padding_m
    tool = f[PlacerKinematics.FRAME_TOOL]
    z = tool[:3, 2]
    block_c = p[PlacerKinematics.FRAME_BLOCK]
    gx, gy, gz = o["gripper_body_half_m"]
    body_end = block_c - z * (0.5 * geom.block_size_m + 0.012)
    block_r = max(0.5 * math.sqrt(3.0) * geom.block_size_m, o["finger_reach_m"])
    out = [
        _capsule("placer_base", "placer", "placer_base", f, 0, (0.0, 0.0, 0.05), 0, (0.0, 0.0, bh),
                 max(o["column_radius_m"], o["turret_radius_m"]) + pad),
        _capsule("placer_link2", "placer", "placer_link", f, 2, p[2], 2, p[3], o["link2_radius_m"] + pad),
        _capsule("placer_link3", "placer", "placer_link", f, 3, p[3], 3, p[4], o["link3_radius_m"] + pad),
        _capsule("placer_link4", "placer", "placer_link", f, 4, p[4], 4, p[5], o["link4_radius_m"] + pad),
        _capsule("placer_gripper", "placer", "gripper", f, 5, p[5], 5, body_end - z * gz,
                 max(math.hypot(gx, gy), 0.024) + pad),
        _capsule("block", "placer", "block", f, 5, block_c, 5, block_c, block_r + pad),
    ]
    return out


def placer_plate_box(root_T_base: np.ndarray, name: str = "placer_plate") -> BoxSpec:
    """The Katana's foot plate (static, on the table) as a box in the root frame."""
    hx, hy, hz = KATANA_OUTLINE["plate_half_m"]
    pose = np.asarray(root_T_base, dtype=float) @ np.array(
        [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, hz], [0, 0, 0, 1.0]]
    )
    return BoxSpec(name, pose, (hx + BODY_PADDING_M, hy + BODY_PADDING_M, hz + BODY_PADDING_M), group="placer_base")


@dataclass
class CollisionModel:
    """The geometric model of both robots and the table: kinematics plus capsules and boxes."""

    humanoid: HumanoidKinematics
    placer: PlacerKinematics
    humanoid_capsules: list[CapsuleSpec]
    placer_capsules: list[CapsuleSpec]
    boxes: list[BoxSpec] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = [c.name for c in self.capsules_specs] + [b.name for b in self.boxes]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise KinematicsError(f"collision model: duplicate body names {sorted(dup)}")
        for c in self.humanoid_capsules:
            if c.robot != "humanoid" or not (0 <= c.frame_a < HumanoidKinematics.N_FRAMES) or not (
                0 <= c.frame_b < HumanoidKinematics.N_FRAMES
            ):
                raise KinematicsError(f"capsule {c.name}: not a humanoid capsule on humanoid frames")
        for c in self.placer_capsules:
            if c.robot != "placer" or not (0 <= c.frame_a < PlacerKinematics.N_FRAMES) or not (
                0 <= c.frame_b < PlacerKinematics.N_FRAMES
            ):
                raise KinematicsError(f"capsule {c.name}: not a placer capsule on placer frames")
        for c in self.capsules_specs:
            if not (math.isfinite(c.radius_m) and c.radius_m >= 0):
                raise KinematicsError(f"capsule {c.name}: radius_m {c.radius_m} must be >= 0")
        for b in self.boxes:
            if np.asarray(b.root_T_box).shape != (4, 4) or min(b.half_extents_m) <= 0:
                raise KinematicsError(f"box {b.name}: needs a (4,4) pose and positive half extents")
        self._compile()

    @classmethod
    def nominal(
        cls,
        root_T_placer_base: np.ndarray,
        table: BoxSpec | None = None,
        humanoid_geom: HumanoidGeometry = NOMINAL_HUMANOID,
        placer_geom: KatanaGeometry = NOMINAL_KATANA,
    ) -> CollisionModel:
        """The model from nominal kinematics, a placer base transform and an optional table box."""
        return cls(
            HumanoidKinematics(humanoid_geom),
            PlacerKinematics(placer_geom, root_T_placer_base),
            humanoid_capsules(humanoid_geom),
            placer_capsules(placer_geom),
            ([] if table is None else [table]) + [placer_plate_box(root_T_placer_base)],
        )

    @classmethod
    def from_layout(
        cls,
        layout: WorkcellLayout = NOMINAL_LAYOUT,
        humanoid_geom: HumanoidGeometry = NOMINAL_HUMANOID,
        placer_geom: KatanaGeometry = NOMINAL_KATANA,
        root_T_placer_base: np.ndarray | None = None,
    ) -> CollisionModel:
        """The nominal model of a workcell layout (its table and placer base; the base may be overridden
        by a measured ``root_T_placer_base``, as a device profile gives it)."""
        base = layout.root_T_katana_base() if root_T_placer_base is None else root_T_placer_base
        return cls.nominal(base, table_box(layout), humanoid_geom, placer_geom)

    @classmethod
    def for_profile(cls, profile, layout: WorkcellLayout = NOMINAL_LAYOUT) -> CollisionModel:
        """The nominal model for a device profile or a ``Workcell`` (anything with ``model``,
        ``placer_model`` and ``root_T_placer_base``): its measured placer base, the layout's table.

        Only the models this module describes are accepted; another robot needs its own geometry.
        """
        model = getattr(profile, "model", None)
        placer_model = getattr(profile, "placer_model", None)
        if model not in SUPPORTED_HUMANOID_MODELS:
            raise KinematicsError(f"collision model: humanoid model {model!r} is not one of "
                                  f"{', '.join(SUPPORTED_HUMANOID_MODELS)}")
        if placer_model not in SUPPORTED_PLACER_MODELS:
            raise KinematicsError(f"collision model: placer model {placer_model!r} is not one of "
                                  f"{', '.join(SUPPORTED_PLACER_MODELS)}")
        return cls.from_layout(layout, root_T_placer_base=np.asarray(profile.root_T_placer_base, dtype=float))

    @property
    def capsules_specs(self) -> list[CapsuleSpec]:
        return [*self.humanoid_capsules, *self.placer_capsules]

    @property
    def capsule_names(self) -> list[str]:
        return [c.name for c in self.capsules_specs]

    def _compile(self) -> None:
        specs = self.capsules_specs
        nh = HumanoidKinematics.N_FRAMES
        # One frame stack per configuration: humanoid frames, then placer frames.
        self._fa = np.array([c.frame_a + (nh if c.robot == "placer" else 0) for c in specs])
        self._fb = np.array([c.frame_b + (nh if c.robot == "placer" else 0) for c in specs])
        self._pa = np.array([[*c.point_a_m, 1.0] for c in specs])
        self._pb = np.array([[*c.point_b_m, 1.0] for c in specs])
        self.radii_m = np.array([c.radius_m for c in specs])
        self.groups = [c.group for c in specs]
        self.robots = [c.robot for c in specs]

    def frames(self, humanoid_deg, placer_deg) -> np.ndarray:
        """(N, 26, 4, 4): the humanoid's 18 frames then the placer's 8, per configuration."""
        fh = self.humanoid.frames(humanoid_deg)
        fp = self.placer.frames(placer_deg)
        if fh.shape[0] != fp.shape[0]:
            if fh.shape[0] == 1:
                fh = np.broadcast_to(fh, (fp.shape[0],) + fh.shape[1:])
            elif fp.shape[0] == 1:
                fp = np.broadcast_to(fp, (fh.shape[0],) + fp.shape[1:])
            else:
                raise KinematicsError(f"{fh.shape[0]} humanoid configurations for {fp.shape[0]} placer ones")
        return np.concatenate([fh, fp], axis=1)

    def capsules(self, humanoid_deg, placer_deg) -> tuple[np.ndarray, np.ndarray]:
        """Capsule end points in the root frame: (p0, p1), each (N, C, 3), in ``capsule_names`` order."""
        p0, p1 = self.capsules_soa(humanoid_deg, placer_deg)
        return np.moveaxis(p0, 0, -1), np.moveaxis(p1, 0, -1)

    def capsules_soa(self, humanoid_deg, placer_deg) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`capsules`, coordinates first: (p0, p1), each (3, N, C)."""
        f = self.frames(humanoid_deg, placer_deg)
        p0 = np.einsum("ncij,cj->inc", f[:, self._fa, :3, :], self._pa)
        p1 = np.einsum("ncij,cj->inc", f[:, self._fb, :3, :], self._pb)
        return p0, p1
