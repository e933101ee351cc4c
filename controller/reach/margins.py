"""Guard margins for the pairs that meet at a grasp by design, sized from the nominal model at grasps.

``GRASP_PAIRS`` (hand and block, hand and gripper, ...) and ``grasp_pair_margins``: random reachable grasps
solved with the nominal arm and placer, each pair's margin its smallest distance there less a tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from controller.reach.config import ARM, ReachConfig, ReachError
from controller.reach.grasp import GraspGeometry
from controller.reach.ik import solve_ik
from drivers.description import HUMANOID_JOINT_NAMES

#: Pairs that meet at a grasp by design: the hand under the block (whose guard sphere also takes in
#: the finger tips), the marker on the hand beside it, the gripper right behind it, the forearm below it.
GRASP_PAIRS: tuple[tuple[str, str], ...] = (
    ("hand", "block"),
    ("hand", "placer_gripper"),
    ("hand_marker", "block"),
    ("hand_marker", "placer_gripper"),
    ("forearm", "block"),
    ("forearm", "placer_gripper"),
)


def grasp_pair_margins(
    model: Any,
    base_joints_deg: Mapping[str, float],
    *,
    grasp: GraspGeometry | None = None,
    config: ReachConfig | None = None,
    samples: int = 24,
    seed: int = 0,
    tolerance_m: float = 0.02,
    margin_m: float = 0.03,
    workspace: tuple[Sequence[float], Sequence[float]] | None = None,
    tries_per_sample: int = 100,
) -> dict[tuple[str, str], float]:
    """Margins for :data:`GRASP_PAIRS` sized from the nominal model at grasps.

    The guard's capsules are fatter than the bodies (a hand 3 cm thick is a capsule of 7.5 cm, the
    block's sphere takes in the fingers), so at a correct grasp these pairs overlap in the model.
    Random reachable grasps are solved with the nominal arm and placer; each pair's margin is its
    smallest distance there less ``tolerance_m`` (never more than ``margin_m``): the guard then
    lets the hand go as close as a grasp needs, and no closer. Every other pair keeps its margin.
    """
    from controller.safety import CollisionGuard
    from drivers.description import NOMINAL_LAYOUT, UnreachableError, invert_transform, katana_ik

    cfg = config or ReachConfig()
    grasp = grasp or GraspGeometry.for_block()
    guard = CollisionGuard(model, margin_m=margin_m)
    base_T_root = invert_transform(np.asarray(model.placer.root_T_base))
    lo, hi = (np.asarray(v, dtype=float) for v in (workspace or (NOMINAL_LAYOUT.block_workspace_min_m,
                                                                  NOMINAL_LAYOUT.block_workspace_max_m)))
    rng = np.random.default_rng(seed)
    pref = {n: float(cfg.preferred_deg.get(n, 0.0)) for n in ARM}
    best = {pair: math.inf for pair in GRASP_PAIRS}
    found = tries = 0
    while found < samples and tries < tries_per_sample * samples:
        tries += 1
        p = rng.uniform(lo, hi)
        res = solve_ik(p, base_joints_deg, None, grasp, cfg, restarts=[pref])
        if not res.converged:
            continue
        try:
            motors = katana_ik(model.placer.geom, base_T_root[:3, :3] @ p + base_T_root[:3, 3])
        except UnreachableError:
            continue
        found += 1
        h = {n: float(base_joints_deg.get(n, 0.0)) for n in HUMANOID_JOINT_NAMES}
        h.update(res.as_dict())
        d = guard.min_distances(h, motors)
        for pair in GRASP_PAIRS:
            for key, v in d.items():
                if set(key) == set(pair):
                    best[pair] = min(best[pair], v)
    if found == 0:
        raise ReachError("grasp_pair_margins: no reachable grasp found in the workspace")
    return {pair: float(min(margin_m, v - tolerance_m)) for pair, v in best.items() if math.isfinite(v)}
