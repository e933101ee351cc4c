"""Generate the workcell URDFs from the kinematic description, so models and maths cannot drift apart.

More in ``docs/modules.md`` (section ``sim_devices.models.build``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers import description as desc
from drivers.description import HumanoidGeometry, KatanaGeometry, WorkcellLayout
from drivers.description.urdf import format_number as _f

MODELS_DIR = Path(__file__).resolve().parent

RED_BLOCK_RGBA = (0.85, 0.05, 0.05, 1.0)
# The hand marker: a saturated green that the red-block detector never takes for the block.
HAND_MARKER_RGBA = (0.08, 0.65, 0.12, 1.0)
HUMANOID_WHITE = (0.88, 0.88, 0.85, 1.0)
HUMANOID_DARK = (0.22, 0.22, 0.25, 1.0)
EYE_WHITE = (0.95, 0.95, 0.95, 1.0)
KATANA_GREY = (0.36, 0.41, 0.50, 1.0)
KATANA_DARK = (0.18, 0.20, 0.24, 1.0)
TABLE_RGBA = (0.62, 0.66, 0.62, 1.0)

# Shape sizes of the humanoid (m), also the basis of a collision model.
HUMANOID_SHAPES = {
    "upper_arm_radius": 0.028,
    "forearm_radius": 0.024,
    "hand_size": (0.075, 0.03, 0.06),
    "chest_size": (0.10, 0.14, 0.16),
    "head_size": (0.11, 0.13, 0.13),
    "eye_radius": 0.012,
}


def _xyz_rpy(t: np.ndarray) -> str:
    r, p, y = desc.matrix_to_rpy(t)
    x, yy, z = t[:3, 3]
    return f'xyz="{_f(x)} {_f(yy)} {_f(z)}" rpy="{_f(r)} {_f(p)} {_f(y)}"'


@dataclass
class _Shape:
    kind: str  # box | capsule | sphere
    pose_root: np.ndarray  # shape frame in root (zero pose); capsules along their z
    size: tuple[float, ...]  # box (sx, sy, sz); capsule (radius, length); sphere (radius,)
    rgba: tuple[float, float, float, float]
    collide: bool = True


def _capsule(p0, p1, radius: float, rgba, collide: bool = True) -> _Shape:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    # any frame whose z is the capsule axis
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, y, z])
    t[:3, 3] = (p0 + p1) / 2
    return _Shape("capsule", t, (radius, length), rgba, collide)


def _box(center, size, rgba, rot: np.ndarray | None = None, collide: bool = True) -> _Shape:
    t = np.eye(4) if rot is None else np.array(rot, dtype=float)
    t[:3, 3] = center
    return _Shape("box", t, tuple(size), rgba, collide)


def _sphere(center, radius: float, rgba, collide: bool = True) -> _Shape:
    return _Shape("sphere", desc.translation(*center), (radius,), rgba, collide)


@dataclass
class _Joint:
    name: str
    parent: str
    child: str
    origin: np.ndarray
    kind: str = "revolute"  # revolute | fixed
    lower_rad: float = -math.pi
    upper_rad: float = math.pi


@dataclass
class _Tree:
    name: str
    base: str
    joints: list[_Joint] = field(default_factory=list)
    shapes: dict[str, list[_Shape]] = field(default_factory=dict)

    def add(self, joint: _Joint) -> None:
        self.joints.append(joint)

    def link_poses(self, base_pose: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Frames of every link at zero joint values."""
        poses = {self.base: np.eye(4) if base_pose is None else base_pose}
        for j in self.joints:
            poses[j.child] = poses[j.parent] @ j.origin
        return poses

    def links(self) -> list[str]:
        return [self.base] + [j.child for j in self.joints]

    def to_urdf(self) -> str:
        poses = self.link_poses()
        out = [f'<?xml version="1.0"?>\n<robot name="{self.name}">']
        for link in self.links():
            out.append(f'  <link name="{link}">')
            out.append(
                '    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/>'
                '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>'
            )
            inv = desc.invert_transform(poses[link])
            for k, shape in enumerate(self.shapes.get(link, [])):
                local = inv @ shape.pose_root
                geom = _geometry_xml(shape)
                rgba = " ".join(_f(c) for c in shape.rgba)
                out.append(
                    f"    <visual><origin {_xyz_rpy(local)}/><geometry>{geom}</geometry>"
                    f'<material name="{link}_{k}"><color rgba="{rgba}"/></material></visual>'
                )
                if shape.collide:
                    out.append(f"    <collision><origin {_xyz_rpy(local)}/><geometry>{geom}</geometry></collision>")
            out.append("  </link>")
        for j in self.joints:
            out.append(f'  <joint name="{j.name}" type="{j.kind}">')
            out.append(f'    <parent link="{j.parent}"/><child link="{j.child}"/>')
            out.append(f"    <origin {_xyz_rpy(j.origin)}/>")
            if j.kind == "revolute":
                out.append('    <axis xyz="0 0 1"/>')
                out.append(
                    f'    <limit lower="{_f(j.lower_rad)}" upper="{_f(j.upper_rad)}" effort="10" velocity="10"/>'
                )
            out.append("  </joint>")
        out.append("</robot>\n")
        return "\n".join(out)


def _geometry_xml(shape: _Shape) -> str:
    if shape.kind == "box":
        return f'<box size="{" ".join(_f(s) for s in shape.size)}"/>'
    if shape.kind == "capsule":
        return f'<capsule radius="{_f(shape.size[0])}" length="{_f(shape.size[1])}"/>'
    return f'<sphere radius="{_f(shape.size[0])}"/>'


# --------------------------------------------------------------------------------------------------
# humanoid

# URDF joint names of the humanoid in pybullet; the eye pans/tilts are driven from version/vergence.
HUMANOID_URDF_JOINTS: tuple[str, ...] = (
    *desc.TORSO_JOINT_NAMES,
    *desc.NECK_JOINT_NAMES,
    "left_eye_tilt",
    "left_eye_pan",
    "right_eye_tilt",
    "right_eye_pan",
    *desc.ARM_JOINT_NAMES,
)
HUMANOID_FRAME_LINKS = {"left_camera": "left_camera", "right_camera": "right_camera", "palm": "l_palm"}


def _limits_rad(name: str) -> tuple[float, float]:
    if name in desc.HUMANOID_JOINT_LIMITS_DEG:
        lo, hi = desc.HUMANOID_JOINT_LIMITS_DEG[name]
        return math.radians(lo), math.radians(hi)
    return -math.pi, math.pi


def humanoid_tree(geom: HumanoidGeometry = desc.NOMINAL_HUMANOID) -> _Tree:
    """The humanoid as a joint tree whose joint values are encoder angles (rad)."""
    o = geom.offset_deg
    tree = _Tree("icub_like_upper_body", "root")

    def rz_off(link: desc.DHLink, extra_deg: float) -> np.ndarray:
        return desc.rot_z(link.offset_rad + math.radians(extra_deg))

    # torso: H0, pitch, roll, yaw (eye-chain variant of the yaw row)
    t0, t1 = geom.torso_links
    ty = geom.eye_torso_yaw_link
    tree.add(_Joint("torso_pitch", "root", "torso_pitch_link", geom.h0_matrix() @ rz_off(t0, o("torso_pitch")),
                    lower_rad=_limits_rad("torso_pitch")[0], upper_rad=_limits_rad("torso_pitch")[1]))
    tree.add(_Joint("torso_roll", "torso_pitch_link", "torso_roll_link",
                    desc.dh_fixed_part(t0) @ rz_off(t1, o("torso_roll")), *_lims("torso_roll")))
    tree.add(_Joint("torso_yaw", "torso_roll_link", "chest",
                    desc.dh_fixed_part(t1) @ rz_off(ty, o("torso_yaw")), *_lims("torso_yaw")))
    # neck
    n0, n1, n2 = geom.neck_links
    tree.add(_Joint("neck_pitch", "chest", "neck_pitch_link",
                    desc.dh_fixed_part(ty) @ rz_off(n0, o("neck_pitch")), *_lims("neck_pitch")))
    tree.add(_Joint("neck_roll", "neck_pitch_link", "neck_roll_link",
                    desc.dh_fixed_part(n0) @ rz_off(n1, o("neck_roll")), *_lims("neck_roll")))
    tree.add(_Joint("neck_yaw", "neck_roll_link", "head",
                    desc.dh_fixed_part(n1) @ rz_off(n2, o("neck_yaw")), *_lims("neck_yaw")))
    # eyes: tilt then pan, one branch per eye
    for eye, links, sign in (("left", geom.left_eye_links, 0.5), ("right", geom.right_eye_links, -0.5)):
        tilt, pan = links
        tree.add(_Joint(f"{eye}_eye_tilt", "head", f"{eye}_eye_tilt_link",
                        desc.dh_fixed_part(n2) @ rz_off(tilt, o("eyes_tilt") + o(f"{eye}_eye_tilt")),
                        *_lims("eyes_tilt")))
        pan_extra = o("eyes_version") + sign * o("eyes_vergence") + o(f"{eye}_eye_pan")
        tree.add(_Joint(f"{eye}_eye_pan", f"{eye}_eye_tilt_link", f"{eye}_eye",
                        desc.dh_fixed_part(tilt) @ rz_off(pan, pan_extra), "revolute", -1.2, 1.2))
        tree.add(_Joint(f"{eye}_camera_joint", f"{eye}_eye", f"{eye}_camera", desc.dh_fixed_part(pan), "fixed"))
    # left arm: from the torso yaw link, with the arm variant of the yaw row
    ay = geom.arm_torso_yaw_link
    parent = "chest"
    pending = desc.rot_z(ay.offset_rad - ty.offset_rad) @ desc.dh_fixed_part(ay)
    arm_links = ["l_shoulder_pitch_link", "l_shoulder_roll_link", "l_upper_arm", "l_forearm_link",
                 "l_forearm", "l_wrist_pitch_link", "l_hand"]
    for name, link, child in zip(desc.ARM_JOINT_NAMES, geom.left_arm_links, arm_links, strict=True):
        tree.add(_Joint(name, parent, child, pending @ rz_off(link, o(name)), *_lims(name)))
        pending = desc.dh_fixed_part(link)
        parent = child
    tree.add(_Joint("l_palm_joint", parent, "l_palm", pending, "fixed"))
    _humanoid_shapes(tree, geom)
    return tree


def _lims(name: str) -> tuple[str, float, float]:
    """The tail of a revolute ``_Joint``: kind and limits (rad)."""
    lo, hi = _limits_rad(name)
    return ("revolute", lo, hi)


def _humanoid_shapes(tree: _Tree, geom: HumanoidGeometry) -> None:
    zero = {}
    # shapes are placed at the zero ENCODER pose of this geometry, in root coordinates
    eye_l = desc.link_frames_eye(geom, zero, "left")
    eye_r = desc.link_frames_eye(geom, zero, "right")
    arm = desc.link_frames_arm(geom, zero)
    s = HUMANOID_SHAPES
    w, d = HUMANOID_WHITE, HUMANOID_DARK
    neck_base = eye_l[3][:3, 3]
    head_c = eye_l[6][:3, 3]
    shoulder_base = arm[3][:3, 3]
    tree.shapes["root"] = [
        _box((0.0, 0.0, -0.02), (0.09, 0.15, 0.07), d),
        _capsule((0.03, 0.0, -0.08), (0.03, 0.0, -0.56), 0.03, d),  # support pole to the floor
    ]
    tree.shapes["torso_pitch_link"] = [_capsule((0.0, 0.0, 0.0), (0.0, 0.0, 0.04), 0.045, d)]
    chest_top = shoulder_base[2] + 0.03
    cs = s["chest_size"]
    tree.shapes["chest"] = [
        _box((0.0, 0.0, chest_top - cs[2] / 2), cs, w),
        _capsule(neck_base + (0, 0, -0.03), neck_base, 0.02, d),
    ]
    tree.shapes["neck_roll_link"] = [_capsule(neck_base, neck_base + (0, 0, 0.03), 0.02, d)]
    hs = s["head_size"]
    # the head sits behind the eyes so that no camera looks into it
    eye_x = eye_l[8][0, 3]
    tree.shapes["head"] = [_box((eye_x + 0.012 + 0.004 + hs[0] / 2, head_c[1], head_c[2] + 0.02), hs, w)]
    tree.shapes["left_eye"] = [_sphere(eye_l[8][:3, 3], s["eye_radius"], EYE_WHITE, collide=False)]
    tree.shapes["right_eye"] = [_sphere(eye_r[8][:3, 3], s["eye_radius"], EYE_WHITE, collide=False)]
    # arm: shoulder ball, upper arm (shoulder centre -> elbow axis), forearm (elbow -> wrist), hand
    shoulder = arm[4][:3, 3]
    elbow = arm[6][:3, 3]
    wrist = arm[8][:3, 3]
    palm = arm[10]
    tree.shapes["l_shoulder_pitch_link"] = [_sphere(shoulder, 0.032, d)]
    tree.shapes["l_upper_arm"] = [_capsule(shoulder, elbow, s["upper_arm_radius"], w)]
    tree.shapes["l_forearm_link"] = [_sphere(elbow, 0.027, d)]
    tree.shapes["l_forearm"] = [_capsule(elbow, wrist, s["forearm_radius"], w)]
    # hand: a box from the wrist to just past the palm frame, oriented with the palm frame
    hsz = s["hand_size"]
    centre = (wrist + palm[:3, 3]) / 2
    tree.shapes["l_hand"] = [_box(centre, hsz, w, rot=_hand_rotation(wrist, palm)), _hand_marker(palm)]


def _hand_marker(root_T_palm: np.ndarray, marker: desc.HandMarker = desc.NOMINAL_HAND_MARKER) -> _Shape:
    """The coloured cube on the palm (``drivers.description.HandMarker``), fixed in the palm frame of
    this geometry: the nominal hand description, carried by the true links."""
    pose = root_T_palm @ marker.matrix()
    return _box(pose[:3, 3], (marker.size_m,) * 3, HAND_MARKER_RGBA, rot=pose.copy())


def _hand_rotation(wrist: np.ndarray, palm: np.ndarray) -> np.ndarray:
    x = palm[:3, 3] - wrist
    x /= np.linalg.norm(x)
    z = palm[:3, 2] - np.dot(palm[:3, 2], x) * x
    z /= np.linalg.norm(z)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    return t


def humanoid_urdf(geom: HumanoidGeometry = desc.NOMINAL_HUMANOID) -> str:
    return humanoid_tree(geom).to_urdf()


# --------------------------------------------------------------------------------------------------
# Katana

KATANA_URDF_JOINTS: tuple[str, ...] = desc.KATANA_MOTOR_NAMES
KATANA_FRAME_LINKS = {"tool": "katana_tool", "block": "red_block"}


def katana_tree(geom: KatanaGeometry = desc.NOMINAL_KATANA, block_seat: np.ndarray | None = None) -> _Tree:
    """The Katana's link tree; ``block_seat`` (4,4) is where the block sits relative to where the
    nominal model holds it (``nominal_block_T_true_block``; default: exactly there)."""
    seat = None if block_seat is None else np.asarray(block_seat, dtype=float)
    tree = _Tree("katana_like_arm", "katana_base")
    origins = desc.katana_joint_origins(geom)
    names = ["katana_pan_link", "katana_upper_arm", "katana_forearm", "katana_wrist_link", "katana_gripper"]
    parent = "katana_base"
    for k, (motor, child) in enumerate(zip(desc.KATANA_MOTOR_NAMES, names, strict=True)):
        off = math.radians(float(geom.joint_offsets_deg.get(motor, 0.0)))
        lo, hi = (math.radians(v) for v in desc.KATANA_MOTOR_LIMITS_DEG[motor])
        tree.add(_Joint(motor, parent, child, origins[k] @ desc.rot_z(off), "revolute", lo, hi))
        parent = child
    tree.add(_Joint("katana_tool_joint", "katana_gripper", "katana_tool", origins[5], "fixed"))
    block_origin = origins[6] if seat is None else origins[6] @ seat
    tree.add(_Joint("red_block_joint", "katana_tool", "red_block", block_origin, "fixed"))
    frames = desc.katana_link_frames(geom, [0.0] * 5)
    block = frames[7] if seat is None else frames[7] @ seat
    bh = geom.base_height_m
    p = [f[:3, 3] for f in frames]
    tree.shapes["katana_pan_link"] = [_capsule((0, 0, bh - 0.07), (0, 0, bh), 0.048, KATANA_GREY)]
    tree.shapes["katana_upper_arm"] = [_capsule(p[2], p[3], 0.033, KATANA_GREY)]
    tree.shapes["katana_forearm"] = [_capsule(p[3], p[4], 0.03, KATANA_GREY)]
    tree.shapes["katana_wrist_link"] = [_capsule(p[4], p[5], 0.027, KATANA_GREY)]
    tool = frames[6]
    z = tool[:3, 2]
    half = geom.block_size_m / 2
    block_c = frames[7][:3, 3]  # the fingers hold the nominal seat
    body_end = block_c - z * (half + 0.012)
    fingers = []
    # the fingers grip only the back third of the block, so that it stays visible from the front
    for side in (-1.0, 1.0):
        c = block_c - z * (half + 0.002) + tool[:3, 1] * side * (half + 0.003)
        fingers.append(_box(c, (0.014, 0.006, 0.03), KATANA_DARK, rot=tool.copy()))
    tree.shapes["katana_gripper"] = [
        _capsule(p[5] + z * 0.03, body_end, 0.024, KATANA_DARK),
        _box(body_end, (0.03, 0.056, 0.012), KATANA_DARK, rot=tool.copy()),
        *fingers,
    ]
    tree.shapes["red_block"] = [_box(block[:3, 3], (geom.block_size_m,) * 3, RED_BLOCK_RGBA, rot=block.copy())]
    return tree


def katana_urdf(geom: KatanaGeometry = desc.NOMINAL_KATANA, block_seat: np.ndarray | None = None) -> str:
    return katana_tree(geom, block_seat).to_urdf()


def katana_mount_urdf(geom: KatanaGeometry = desc.NOMINAL_KATANA) -> str:
    """The Katana's static base column, a body of its own so that the moving arm can be checked
    against the table as a whole (the column stands on the table)."""
    tree = _Tree("katana_mount", "katana_mount")
    bh = geom.base_height_m
    tree.shapes["katana_mount"] = [
        _capsule((0, 0, 0.05), (0, 0, bh - 0.125), 0.05, KATANA_DARK),
        _box((0, 0, 0.025), (0.16, 0.16, 0.05), KATANA_DARK),
    ]
    return tree.to_urdf()


# --------------------------------------------------------------------------------------------------
# table (authored in the root frame). There is no floor body: the background is the renderer's
# clear colour, which saves the per-pixel cost of shading a floor on the CPU renderer.


def table_urdf(layout: WorkcellLayout = desc.NOMINAL_LAYOUT) -> str:
    tree = _Tree("table", "table")
    (x0, x1), (y0, y1) = layout.table_x_range_m, layout.table_y_range_m
    top, th = layout.table_top_z_m, layout.table_thickness_m
    floor_z = -layout.root_height_m
    shapes = [_box(((x0 + x1) / 2, (y0 + y1) / 2, top - th / 2), (x1 - x0, y1 - y0, th), TABLE_RGBA)]
    leg_h = top - th - floor_z
    for x in (x0 + 0.04, x1 - 0.04):
        for y in (y0 + 0.04, y1 - 0.04):
            shapes.append(_box((x, y, floor_z + leg_h / 2), (0.04, 0.04, leg_h), TABLE_RGBA))
    tree.shapes["table"] = shapes
    return tree.to_urdf()


def write_nominal(folder: Path = MODELS_DIR) -> list[Path]:
    files = {
        "humanoid.urdf": humanoid_urdf(),
        "katana.urdf": katana_urdf(),
        "katana_mount.urdf": katana_mount_urdf(),
        "table.urdf": table_urdf(),
    }
    out = []
    for name, text in files.items():
        path = folder / name
        path.write_text(text, encoding="utf-8")
        out.append(path)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Write the nominal workcell URDFs.")
    parser.add_argument("--out", type=Path, default=MODELS_DIR)
    args = parser.parse_args(argv)
    for path in write_nominal(args.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
