"""Reference points and labels of the direct sampler: block positions the nominal placer reaches
through the registered base, the motor command that puts the block there, and the label its
encoders give (placer frame and root frame).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from drivers import description as desc
from sim_devices.instance import RobotInstance
from tools.sampling.config import SamplerError


def default_registration(instance: RobotInstance) -> dict:
    """The profile's measured base (the nominal layout's): what a collection uses by default."""
    return {"method": "profile", "source": "profile [placer_base] (nominal layout)",
            "root_T_placer_base": instance.nominal_placer_base().tolist()}


def placer_command(root_T_base: np.ndarray, p_root: np.ndarray) -> dict[str, float]:
    """Motor angles that the NOMINAL placer model gives for a block at ``p_root`` through the
    registered base (raises ``desc.UnreachableError``)."""
    base_T_root = desc.invert_transform(np.asarray(root_T_base, dtype=float))
    p_base = base_T_root[:3, :3] @ np.asarray(p_root, dtype=float) + base_T_root[:3, 3]
    return desc.katana_ik(desc.NOMINAL_KATANA, p_base)


def placer_label(root_T_base: np.ndarray, motors_deg: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The stored target of a placement: (placer frame, root frame) from the motor encoders."""
    p_placer = desc.katana_block_pose(desc.NOMINAL_KATANA, motors_deg)[:3, 3]
    t = np.asarray(root_T_base, dtype=float)
    return p_placer, t[:3, :3] @ p_placer + t[:3, 3]


def reachable(root_T_base: np.ndarray, p_root: np.ndarray) -> bool:
    try:
        placer_command(root_T_base, p_root)
    except desc.UnreachableError:
        return False
    return True


def draw_reference_points(
    k: int,
    lo: np.ndarray,
    hi: np.ndarray,
    rng: np.random.Generator,
    instance: RobotInstance | np.ndarray,
    placement: str = "coverage",
    candidates_per_point: int = 16,
) -> np.ndarray:
    """``k`` reachable block positions (root frame) in the box ``lo..hi``.

    ``coverage``: greedy farthest-point selection among random reachable candidates, so the points
    spread evenly through the workspace; ``random``: uniform draws (the paper's placement). Reach is
    judged with the nominal placer through ``instance`` (a registered ``root_T_placer_base``, or an
    instance: its nominal base).
    """
    root_T_base = instance.nominal_placer_base() if isinstance(instance, RobotInstance) else np.asarray(instance)
    n_cand = k * (candidates_per_point if placement == "coverage" else 1)
    cand: list[np.ndarray] = []
    tries = 0
    while len(cand) < n_cand:
        tries += 1
        if tries > 50 * n_cand + 1000:
            raise SamplerError(f"the placer reaches too little of the workspace {lo.tolist()} .. {hi.tolist()} m")
        p = rng.uniform(lo, hi)
        if reachable(root_T_base, p):
            cand.append(p)
    pts = np.asarray(cand)
    if placement == "random":
        return pts
    chosen = [0]
    d = np.linalg.norm(pts - pts[0], axis=1)
    for _ in range(1, k):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pts - pts[i], axis=1))
    return pts[chosen]
