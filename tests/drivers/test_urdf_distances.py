"""The collision guard's capsule distances (vectorised numpy) against coal, pinocchio's collision
library: every humanoid-placer capsule pair and every capsule against the table, over random
configurations of the workcell."""

from __future__ import annotations

import coal
import numpy as np

from controller.distances import capsule_box_distance, capsule_capsule_distance
from drivers import description as desc


def _capsule(p0: np.ndarray, p1: np.ndarray, radius: float) -> tuple[coal.Capsule, coal.Transform3s]:
    """A coal capsule (centred on its frame, along z) between two points."""
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(radius, length), coal.Transform3s(rot, 0.5 * (p0 + p1))


def _coal_distance(a, ta, b, tb) -> float:
    result = coal.DistanceResult()
    coal.distance(a, ta, b, tb, coal.DistanceRequest(), result)
    return float(result.min_distance)


def test_guard_distances_match_coal():
    model = desc.CollisionModel.from_layout()
    rng = np.random.default_rng(4)
    table = desc.table_box()
    box = coal.Box(*(2.0 * np.asarray(table.half_extents_m)))
    box_tf = coal.Transform3s(table.root_T_box[:3, :3], table.root_T_box[:3, 3])
    nh = len(model.humanoid_capsules)
    checked = 0
    for _ in range(5):
        h = {n: float(rng.uniform(*desc.HUMANOID_JOINT_LIMITS_DEG[n])) for n in desc.HUMANOID_JOINT_NAMES}
        m = {n: float(rng.uniform(*desc.KATANA_MOTOR_LIMITS_DEG[n])) for n in desc.KATANA_MOTOR_NAMES}
        p0, p1 = (a[0] for a in model.capsules(h, m))
        r = model.radii_m
        shapes = [_capsule(p0[c], p1[c], float(r[c])) for c in range(len(r))]
        for i in range(nh):
            for j in range(nh, len(r)):
                ours = float(capsule_capsule_distance(p0[i], p1[i], r[i], p0[j], p1[j], r[j]))
                if ours > 1e-4:  # coal reports overlaps differently (a penetration depth or 0)
                    np.testing.assert_allclose(ours, _coal_distance(*shapes[i], *shapes[j]), atol=1e-6)
                    checked += 1
        for c in range(len(r)):
            ours = float(capsule_box_distance(p0[c], p1[c], r[c], table.root_T_box, table.half_extents_m))
            if ours > 1e-4:
                np.testing.assert_allclose(ours, _coal_distance(*shapes[c], box, box_tf), atol=1e-6)
                checked += 1
    assert checked > 300
