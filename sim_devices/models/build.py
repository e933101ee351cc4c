"""Generate the workcell's furniture URDFs (the table, the placer's mount) from the layout.

The robots themselves are described by the URDF files in ``drivers/description/robots/`` (the simulator
loads those, edited per robot instance); more in ``docs/modules.md`` (section ``sim_devices.models.build``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers import description as desc
from drivers.description import KatanaGeometry, WorkcellLayout
from drivers.description.urdf import format_number as _f

MODELS_DIR = Path(__file__).resolve().parent

# The colours of the block and of the hand marker in the robots' description files: a saturated green
# that the red-block detector never takes for the block.
RED_BLOCK_RGBA = (0.85, 0.05, 0.05, 1.0)
HAND_MARKER_RGBA = (0.08, 0.65, 0.12, 1.0)
KATANA_DARK = (0.18, 0.20, 0.24, 1.0)
TABLE_RGBA = (0.62, 0.66, 0.62, 1.0)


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
# the Katana's mount (the column it stands on)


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
    parser = argparse.ArgumentParser(description="Write the workcell furniture URDFs (table, placer mount).")
    parser.add_argument("--out", type=Path, default=MODELS_DIR)
    args = parser.parse_args(argv)
    for path in write_nominal(args.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
