"""Scoring against the simulator's truth: label errors, registration, contacts and the true arm's reach.

The only place in ``tools`` that reads the simulated world's truth (``ground_truth``, the instance's true
geometry); what it computes goes into summaries and reports and is never fed back to a label, a model or a controller.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from controller.collect import Sample
from controller.reach import ARM, ArmModel, ReachConfig, ReachError, solve_ik
from drivers import description as kin


def sim_truth(wc: Any) -> Any | None:
    """The simulated world's truth of a workcell, ``None`` on hardware."""
    return wc.host.ground_truth if getattr(wc, "host", None) is not None else None


def true_instance(wc: Any) -> Any | None:
    """The simulated robot instance (its true geometry), ``None`` on hardware."""
    gt = sim_truth(wc)
    return None if gt is None else gt.instance


# --------------------------------------------------------------------------------------------------
# collected labels and the registration


class TruthScore:
    """Scores stored samples against the simulated world's truth (sim only, never fed back).

    With the registration's ``root_T_placer_base`` it also scores the label the same placement
    would have had fault-free (the placer's exact motor angles through the same nominal model), so
    what the faults add to the label error is measured on the same placements.
    """

    def __init__(self, ground_truth: Any, root_T_placer_base: np.ndarray | None = None) -> None:
        self.gt = ground_truth
        self.reg = None if root_T_placer_base is None else np.asarray(root_T_placer_base, dtype=float)
        self.errors_m: list[float] = []
        self.clean_errors_m: list[float] = []

    def __call__(self, sample: Sample) -> None:
        truth = np.asarray(self.gt.block_position_root(), dtype=float)
        self.errors_m.append(float(np.linalg.norm(truth - sample.target_root_m)))
        if self.reg is not None:
            self.clean_errors_m.append(float(np.linalg.norm(truth - self.exact_label())))

    def exact_label(self) -> np.ndarray:
        """The label of the placer's exact motor angles (no fault, no reading error) through the
        registration and the nominal model; the true block position without a registration."""
        if self.reg is None:
            return np.asarray(self.gt.block_position_root(), dtype=float)
        from drivers import description as kin

        return (self.reg @ kin.katana_block_pose(kin.NOMINAL_KATANA, self.gt.placer_motors_deg()))[:3, 3]

    def summary(self) -> dict:
        e = np.asarray(self.errors_m)
        c = np.asarray(self.clean_errors_m)
        return {
            "label_error_mm": _stats_mm(e),
            "label_error_fault_free_mm": _stats_mm(c) if c.size else None,
            "faults_added_p95_mm": float(1e3 * (np.percentile(e, 95) - np.percentile(c, 95)))
            if c.size and e.size else None,
            "scored": int(e.size),
            "max_target_error_mm": float(e.max() * 1e3) if e.size else None,
            "mean_target_error_mm": float(e.mean() * 1e3) if e.size else None,
            "median_mm": float(np.median(e) * 1e3) if e.size else None,
            "p95_mm": float(np.percentile(e, 95) * 1e3) if e.size else None,
            "over_2mm": int(np.sum(e > 0.002)),
        }


def _stats_mm(e_m: np.ndarray) -> dict:
    # median, p95 and max of errors in metres, in millimetres (None where there are none)
    if not e_m.size:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(1e3 * np.median(e_m)), "p95": float(1e3 * np.percentile(e_m, 95)),
            "max": float(1e3 * e_m.max())}


def true_contact_events(wc: Any) -> list:
    """The contacts the simulated world recorded between the robots (sim only)."""
    return list(wc.host.ground_truth.contact_events)


def true_contacts(host: Any) -> int:
    """How many contacts the simulated world recorded between the robots (sim only)."""
    return len(host.ground_truth.contact_events)


def registration_score(ground_truth: Any, root_T_placer_base: np.ndarray) -> dict:
    """Sim only, for the summary: the registration against the world's true base."""
    from controller.registration import registration_error

    mm, deg = registration_error(root_T_placer_base, np.asarray(ground_truth.placer_base_root(), dtype=float))
    return {"error_mm": mm, "error_deg": deg}


def calibration_truth_report(host: Any, cal: Any) -> dict:
    """Simulation only: a ``StereoCalibration`` against the instance's true cameras (for the report)."""
    from drivers.description import invert_transform

    gt = host.ground_truth
    true = gt.cameras()
    out: dict[str, Any] = {}
    for eye in ("left", "right"):
        c, t = cal.cameras[eye], true[eye]
        out[eye] = {k: round(getattr(c, k) - getattr(t, k), 4) for k in ("fx_px", "fy_px", "cx_px", "cy_px", "k1",
                                                                       "k2")}
    # the true stereo extrinsics at the calibration pose (the head has not moved since)
    from drivers.description import eye_pose

    joints = cal.joints_deg
    geom = gt.instance.true_humanoid_geometry()
    truth = invert_transform(eye_pose(geom, joints, "left")) @ eye_pose(geom, joints, "right")
    d = invert_transform(truth) @ cal.left_T_right
    out["stereo"] = {"translation_error_mm": round(float(np.linalg.norm(d[:3, 3])) * 1e3, 4),
                     "rotation_error_deg": round(float(np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2,
                                                                                      -1, 1)))), 5)}
    return out


# --------------------------------------------------------------------------------------------------
# the true arm's reach, and placements drawn against it


class TrueReach:
    """Whether the TRUE arm of a robot instance can put its grasp point at a block position.

    A point is reachable when inverse kinematics on the instance's true geometry converges (the
    grasp orientation within the reach tolerance, inside the joint limits less the margin), and,
    with the block placed there by the placer and the arm at that solution in a world of its own,
    nothing of the arm touches the placer (the palm touching the block is the goal), the hand stays
    2 cm above the table and away from the robot's own body.
    """

    def __init__(self, instance: Any, base_joints_deg: dict[str, float], config: ReachConfig | None = None) -> None:
        from sim_devices.world import World

        self.instance = instance
        self.base = {n: float(base_joints_deg.get(n, 0.0)) for n in kin.HUMANOID_JOINT_NAMES}
        self.config = config or ReachConfig()
        self.model = ArmModel(instance.true_humanoid_geometry())
        self.world = World(instance=instance, stop_placer_on_collision=False)
        self.pref = {n: float(self.config.preferred_deg.get(n, 0.0)) for n in ARM}

    def close(self) -> None:
        self.world.close()

    def __call__(self, p_root: Sequence[float], torso_deg: dict[str, float] | None = None) -> bool:
        from sim_devices.world import WorkspaceError

        base = dict(self.base)
        if torso_deg:
            base.update(torso_deg)
        res = solve_ik(p_root, base, self.model, config=self.config, restarts=[self.pref])
        if not res.converged:
            return False
        try:
            self.world.place_block_root(np.asarray(p_root, dtype=float), check_workspace=False)
        except WorkspaceError:
            return False
        pose = dict(base)
        pose.update(res.as_dict())
        self.world.set_humanoid_pose_deg(pose)
        for c in self.world.true_contacts(margin_m=0.003):
            palm_on_block = c.link_a == "l_hand" and c.link_b == "red_block"
            if c.body_a == "humanoid" and c.body_b == "placer" and not palm_on_block:
                return False
        d = self.world.true_min_distances(max_distance_m=0.1)
        return d["humanoid-table"] >= 0.02 and d["arm-body"] >= 0.005


def random_placements(
    n: int,
    rng: np.random.Generator,
    true_reach: TrueReach,
    root_T_placer_base: np.ndarray,
    reachable: bool | None = True,
    max_tries: int = 4000,
    placer_ok: Callable[[np.ndarray], bool] | None = None,
) -> list[tuple[np.ndarray, bool]]:
    """``n`` block positions in the layout's workspace that the placer can reach (nominal IK; and
    ``placer_ok``, e.g. a :class:`PlacerClearance`), with the true arm's verdict; ``reachable``
    True/False keeps only those, None keeps both."""
    lo = np.asarray(kin.NOMINAL_LAYOUT.block_workspace_min_m)
    hi = np.asarray(kin.NOMINAL_LAYOUT.block_workspace_max_m)
    base_T_root = kin.invert_transform(root_T_placer_base)
    out: list[tuple[np.ndarray, bool]] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > max_tries:
            raise ReachError(f"found only {len(out)} of {n} placements in {max_tries} tries")
        p = rng.uniform(lo, hi)
        try:
            kin.katana_ik(kin.NOMINAL_KATANA, base_T_root[:3, :3] @ p + base_T_root[:3, 3])
        except kin.UnreachableError:
            continue
        if placer_ok is not None and not placer_ok(p):
            continue
        ok = true_reach(p)
        if reachable is None or ok == reachable:
            out.append((p, ok))
    return out


def moving_destination(p: np.ndarray, rng: np.random.Generator, true_reach: TrueReach, offset_m: float = 0.04,
                       placer_ok: Callable[[np.ndarray], bool] | None = None) -> np.ndarray:
    """A reachable point ``offset_m`` away from ``p`` (for the block to be carried to)."""
    for _ in range(200):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        q = p + offset_m * d
        if kin.NOMINAL_LAYOUT.in_block_workspace(q) and (placer_ok is None or placer_ok(q)) and true_reach(q):
            return q
    return p.copy()
