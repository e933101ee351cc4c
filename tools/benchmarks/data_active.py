"""``bench data``, section ``active``: samples needed for 5 mm held-out error, active vs coverage placement.

Both placements run the collection's own code (the planner's candidates and coverage plan, the pose
sampler, :class:`controller.collect.active.ActivePlacement`) on a fast simulated sample source: the
block's true position projected through the instance's TRUE kinematics and cameras plus detection
noise, encoders quantised, labels from the planned (nominal) placement, as a workcell gives them.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time
from pathlib import Path

import numpy as np

from calibrationless.active import ActiveSettings, ReachDemand
from calibrationless.features import JOINT_NAMES, ScalingLimits
from calibrationless.identify.model import eye_poses_batch
from controller.collect.active import ActivePlacement
from controller.placement import GazeSolver, PoseSampler, PoseSpec, ReferencePoint, ReferencePointPlanner, Workspace
from controller.safety import DEFAULT_SAFE_POSES, CollisionGuard
from drivers import description as desc
from drivers.description import CollisionModel
from sim_devices.instance import RobotInstance
from tools.sampling import quantise_encoders, sim_scaling

log = logging.getLogger(__name__)

SECTION = "active"
GOAL_MM = 5.0
GOAL_RATIO = 0.5  # active needs at most half the samples of coverage
INSTANCE_SEED0 = 8100
DETECTION_NOISE_PX = 0.5  # centroid and box-edge noise of a detection
SOURCE = ("projected: true kinematics + true cameras projection of the block (seated by the true placer chain and "
          "base), 0.5 px detection noise, encoders quantised with 1 tick noise; labels = the planned placement "
          "(nominal Katana through the measured base)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--active-instances", type=int, default=None, help="robot instances (default 3)")
    parser.add_argument("--active-max-samples", type=int, default=None,
                        help="sample budget of each run (default 800; quick 500)")
    parser.add_argument("--active-poses-per-rp", type=int, default=10, help="samples per reference point (10)")
    parser.add_argument("--active-heldout-rps", type=int, default=None, help="held-out reference points (40)")
    parser.add_argument("--active-eval-members", type=int, default=4, help="ensemble members of the scoring model")
    parser.add_argument("--active-eval-steps", type=int, default=None,
                        help="steps of the scoring model (from scratch at every checkpoint; default 1500, quick 800)")
    parser.add_argument("--active-seed-rps", type=int, default=None, help="coverage seed set of the active run")
    parser.add_argument("--active-batch-rps", type=int, default=None, help="reference points chosen per round")


# --------------------------------------------------------------------------------------------------
# the simulated workcell (truth on the far side, nominal on the controller's side)


class ProjectedCell:
    """One robot instance: the collection's planner and pose sampler (nominal, as collect-rp builds
    them) and a sample source that observes the TRUE block through the TRUE humanoid."""

    def __init__(self, instance: RobotInstance, seed: int) -> None:
        self.inst = instance
        self.seed = int(seed)
        lo, hi = (np.asarray(v, dtype=float) for v in (desc.NOMINAL_LAYOUT.block_workspace_min_m,
                                                       desc.NOMINAL_LAYOUT.block_workspace_max_m))
        self.workspace = Workspace(tuple(lo), tuple(hi))  # type: ignore[arg-type]
        self.scaling: ScalingLimits = sim_scaling(lo, hi)
        base = instance.nominal_placer_base()  # the profile's measured base: the layout's
        arm = {n: float(DEFAULT_SAFE_POSES.humanoid_deg[n]) for n in desc.ARM_JOINT_NAMES}
        guard = CollisionGuard(CollisionModel.from_layout(root_T_placer_base=base), margin_m=0.03,
                               pair_margins={("block", "table"): 0.01, ("placer_gripper", "table"): 0.01},
                               fixed_humanoid_deg=arm)
        self.gaze = GazeSolver()
        names = tuple(n for n in desc.HUMANOID_JOINT_NAMES if n not in arm)
        limits = {n: desc.HUMANOID_JOINT_LIMITS_DEG[n] for n in names}
        self.poses = PoseSampler(PoseSpec(), names, limits, self.gaze, arm, seed=seed)
        self.planner = ReferencePointPlanner(base, guard, self.workspace, self.gaze,
                                             neutral_pose_deg={**DEFAULT_SAFE_POSES.humanoid_deg})
        self._geom = instance.true_humanoid_geometry()
        self._cams = instance.true_cameras()
        self._kat = instance.true_katana_geometry()
        self._base = instance.true_placer_base()
        self._seat = instance.block_seat()

    def true_block(self, rp: ReferencePoint) -> np.ndarray:
        return (self._base @ desc.katana_block_pose(self._kat, rp.motors_deg) @ self._seat)[:3, 3]

    def observe(self, rp: ReferencePoint, n: int, key: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` samples at ``rp`` (features (n', 21), labels (n', 3)); poses the collection's own."""
        rng = np.random.default_rng([self.seed, 0xB5, key])
        p_true = self.true_block(rp)
        corners = p_true + desc.BLOCK_HALF_M * np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1)
                                                        for c in (-1, 1)], dtype=float)
        pts = np.vstack([p_true, corners])
        feats = []
        for attempt in range(3 * n):
            if len(feats) == n:
                break
            pose = self.poses.propose(rp.position_root_m, key, attempt)
            if pose is None:
                continue
            full = {**self.poses.fixed, **pose}
            j = {k: np.array([v]) for k, v in full.items() if k in desc.HUMANOID_JOINT_NAMES}
            boxes: list[float] = []
            for eye in ("left", "right"):
                t = eye_poses_batch(self._geom, j, eye)[0]
                pe = (pts - t[:3, 3]) @ t[:3, :3]
                if np.any(pe[:, 2] < 0.05):
                    break
                uv = self._cams[eye].project(pe) + rng.normal(0.0, DETECTION_NOISE_PX, (len(pts), 2))
                x0, y0 = uv[1:].min(axis=0)
                x1, y1 = uv[1:].max(axis=0)
                if x0 < 1 or y0 < 1 or x1 > 638 or y1 > 478:
                    break
                boxes += [uv[0, 0], uv[0, 1], x0, y0, x1 - x0, y1 - y0]
            if len(boxes) < 12:
                continue
            enc = quantise_encoders({k: full[k] for k in JOINT_NAMES}, rng, 1.0)
            feats.append([*boxes, *(enc[k] for k in JOINT_NAMES)])
        f = np.asarray(feats, dtype=float).reshape(-1, 12 + len(JOINT_NAMES))
        return f, np.tile(np.asarray(rp.position_root_m), (len(f), 1))

    def heldout(self, rps: int, per_rp: int, demand: ReachDemand) -> tuple[np.ndarray, np.ndarray]:
        """Held-out samples at reference points drawn from the reach demand (its own random stream,
        never a candidate or a plan of either placement)."""
        pool, _ = self.planner.plan(6 * rps, "random", seed=self.seed + 99991)
        rng = np.random.default_rng([self.seed, 0x4E1D])
        w = demand.weight(np.array([rp.position_root_m for rp in pool]))
        keep = [rp for rp, wi in zip(pool, w, strict=True) if rng.random() < wi][:rps]
        parts = [self.observe(rp, per_rp, 2_000_000 + i) for i, rp in enumerate(keep)]
        return np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])


# --------------------------------------------------------------------------------------------------
# the two placements


def _collect(cell: ProjectedCell, rps: list[ReferencePoint], per_rp: int, first: int,
             f: list, t: list) -> None:
    for i, rp in enumerate(rps):
        ff, tt = cell.observe(rp, per_rp, first + i)
        f.append(ff)
        t.append(tt)


def _score(f: np.ndarray, t: np.ndarray, held: tuple[np.ndarray, np.ndarray], scaling: ScalingLimits,
           members: int, steps: int, seed: int) -> dict[str, float]:
    """Held-out errors (mm) of a scoring model trained from scratch on the samples: ``median_mm``, the
    worst axis's median absolute error (the figure), and ``median_3d_mm``, the median error norm."""
    from calibrationless.runtime import Localiser
    from calibrationless.train.fitting import fit
    from calibrationless.train.recipes import resolve_recipe

    rec = dataclasses.replace(resolve_recipe("best"), ensemble=members, epochs=steps)
    (m,) = fit(rec, f, t, scaling, seed=seed, epochs=steps)
    err = (Localiser.from_model(m).predict(held[0]) - held[1]) * 1000.0
    return {"median_mm": float(np.max(np.median(np.abs(err), axis=0))),
            "median_3d_mm": float(np.median(np.linalg.norm(err, axis=1)))}


def run_coverage(cell: ProjectedCell, checkpoints_rps: list[int], per_rp: int, held, ev: dict) -> list[dict]:
    """For each budget, the coverage plan a lab would make for it (planned for that many RPs)."""
    out = []
    for k in checkpoints_rps:
        rps, _ = cell.planner.plan(k, "coverage", seed=cell.seed)
        f: list = []
        t: list = []
        # samples keyed by position in the Halton order: a larger plan re-observes the same RPs alike
        for rp in rps:
            key = int(abs(hash(tuple(round(v, 6) for v in rp.position_root_m))) % 1_000_000)
            ff, tt = cell.observe(rp, per_rp, key)
            f.append(ff)
            t.append(tt)
        fa, ta = np.vstack(f), np.vstack(t)
        out.append({"rps": k, "samples": len(ta), **_score(fa, ta, held, cell.scaling, **ev)})
    return out


def run_active(cell: ProjectedCell, settings: ActiveSettings, checkpoints_rps: list[int], per_rp: int, held,
               ev: dict) -> tuple[list[dict], dict]:
    """The active placement: the coverage seed set, then batches chosen by ``ActivePlacement``."""
    t0 = time.process_time()
    act = ActivePlacement(settings, cell.planner, cell.poses, cell.scaling, seed=cell.seed)
    pool_cpu = time.process_time() - t0
    seed_plan, _ = cell.planner.plan(settings.seed_rps, "coverage", seed=cell.seed)
    f: list = []
    t: list = []
    plan = list(seed_plan)
    _collect(cell, seed_plan, per_rp, 0, f, t)
    out = []
    choose_cpu = 0.0
    chosen = 0
    for k in checkpoints_rps:
        while len(plan) < k:
            c0 = time.process_time()
            new = act.next_reference_points(np.vstack(f), np.vstack(t), len(plan),
                                            min(settings.batch_rps, k - len(plan)), taken=plan)
            choose_cpu += time.process_time() - c0
            chosen += len(new)
            if not new:
                break
            _collect(cell, new, per_rp, len(plan), f, t)
            plan += new
        fa, ta = np.vstack(f), np.vstack(t)
        out.append({"rps": len(plan), "samples": len(ta), **_score(fa, ta, held, cell.scaling, **ev)})
    cost = {"pool_cpu_s": pool_cpu, "choice_cpu_s": choose_cpu, "chosen_rps": chosen,
            "cpu_ms_per_rp": 1000.0 * choose_cpu / max(chosen, 1),
            "rounds": act.chooser.model.rounds}
    return out, cost


def samples_to(curve: list[dict], goal_mm: float) -> float | None:
    """Samples at which the curve first reaches ``goal_mm`` (linear between checkpoints); None if never."""
    prev = None
    for c in curve:
        if c["median_mm"] <= goal_mm:
            if prev is None:
                return float(c["samples"])
            # linear between the last checkpoint above the goal and this one
            a, b = prev, c
            frac = (a["median_mm"] - goal_mm) / (a["median_mm"] - b["median_mm"])
            return float(a["samples"] + frac * (b["samples"] - a["samples"]))
        prev = c
    return None


def _median_or_none(vals: list[float | None]) -> float | None:
    """The median over instances; None when any instance never reached the goal (its count is unknown)."""
    if not vals or any(v is None for v in vals):
        return None
    return float(np.median(vals))


def run(args: argparse.Namespace) -> dict:
    quick = bool(getattr(args, "quick", False))
    n_inst = args.active_instances or 3
    budget = args.active_max_samples or (500 if quick else 800)
    per_rp = int(args.active_poses_per_rp)
    held_rps = args.active_heldout_rps or (25 if quick else 40)
    ev = {"members": int(args.active_eval_members), "steps": int(args.active_eval_steps or (800 if quick else 1500))}
    kw = {}
    if args.active_seed_rps:
        kw["seed_rps"] = int(args.active_seed_rps)
    if args.active_batch_rps:
        kw["batch_rps"] = int(args.active_batch_rps)
    settings = ActiveSettings(**kw)
    settings.validate()
    max_rps = max(settings.seed_rps + 1, budget // per_rp)
    checkpoints = sorted({k for k in np.unique(np.geomspace(settings.seed_rps, max_rps, 6 if quick else 8)
                                                 .round().astype(int)) if k >= settings.seed_rps})
    t_start = time.perf_counter()
    scoring = {**ev, "recipe": "best (members, steps as given), from scratch at each checkpoint",
               "error": "median absolute error per axis on held-out samples, worst axis"}
    result: dict = {"quick": quick, "source": SOURCE, "instances": n_inst, "poses_per_rp": per_rp,
                    "settings": settings.to_dict(), "scoring": scoring,
                    "heldout": f"{held_rps} reference points drawn from the reach demand, {per_rp // 2} samples each",
                    "checkpoints_rps": [int(k) for k in checkpoints], "per_instance": []}
    act_to, cov_to = [], []
    costs = []
    for i in range(n_inst):
        inst = RobotInstance.sample(INSTANCE_SEED0 + i)
        cell = ProjectedCell(inst, seed=(INSTANCE_SEED0 + i) * 10)
        demand = ReachDemand.over_box(cell.workspace.min_m, cell.workspace.max_m, settings.demand_floor)
        held = cell.heldout(held_rps, max(1, per_rp // 2), demand)
        evi = {**ev, "seed": i}
        cov = run_coverage(cell, [int(k) for k in checkpoints], per_rp, held, evi)
        act, cost = run_active(cell, settings, [int(k) for k in checkpoints], per_rp, held, evi)
        a, c = samples_to(act, GOAL_MM), samples_to(cov, GOAL_MM)
        act_to.append(a)
        cov_to.append(c)
        costs.append(cost)
        result["per_instance"].append({"instance_seed": INSTANCE_SEED0 + i, "active": act, "coverage": cov,
                                       "samples_to_mm_5": {"active": a, "coverage": c}, "choice_cost": cost})
        log.info("instance %d: active %s, coverage %s samples to %g mm", i, a, c, GOAL_MM)
    result["active"] = {"samples_to_mm": {"5": _median_or_none(act_to)},
                        "choice_cpu_ms_per_rp": float(np.median([c["cpu_ms_per_rp"] for c in costs])),
                        "pool_cpu_s": float(np.median([c["pool_cpu_s"] for c in costs]))}
    result["coverage"] = {"samples_to_mm": {"5": _median_or_none(cov_to)}}
    a5, c5 = result["active"]["samples_to_mm"]["5"], result["coverage"]["samples_to_mm"]["5"]
    result["ratio"] = None if (a5 is None or c5 is None) else a5 / c5
    result["goal_met"] = result["ratio"] is not None and result["ratio"] <= GOAL_RATIO
    result["wall_seconds"] = time.perf_counter() - t_start
    _print(result)
    if not getattr(args, "no_plot", False):
        result["plot"] = plot(result, Path(getattr(args, "out", ".")))
    return result


def _fmt(v: float | None) -> str:
    return "not reached" if v is None else f"{v:.0f}"


def _print(r: dict) -> None:
    print(f"bench data / active: {r['instances']} instances, sim source {r['source']}")
    print(f"  scoring: {r['scoring']['error']} (mm), {r['heldout']}")
    for p in r["per_instance"]:
        print(f"  instance {p['instance_seed']}: samples  " + " ".join(f"{c['samples']:5d}" for c in p["coverage"]))
        print("    coverage median mm  " + " ".join(f"{c['median_mm']:5.1f}" for c in p["coverage"]))
        print("    active   median mm  " + " ".join(f"{c['median_mm']:5.1f}" for c in p["active"]))
        s = p["samples_to_mm_5"]
        print(f"    samples to 5 mm: active {_fmt(s['active'])}, coverage {_fmt(s['coverage'])}; choice "
              f"{p['choice_cost']['cpu_ms_per_rp']:.0f} ms CPU per RP (pool {p['choice_cost']['pool_cpu_s']:.1f} s)")
    a5, c5 = r["active"]["samples_to_mm"]["5"], r["coverage"]["samples_to_mm"]["5"]
    ratio = "n/a" if r["ratio"] is None else f"{r['ratio']:.2f}"
    print(f"  active.samples_to_mm.\"5\" = {_fmt(a5)}, coverage.samples_to_mm.\"5\" = {_fmt(c5)} (median over "
          f"instances); ratio {ratio} (goal <= {GOAL_RATIO}: {'met' if r['goal_met'] else 'NOT met'})")
    print(f"  active choice: {r['active']['choice_cpu_ms_per_rp']:.0f} ms CPU per chosen RP (median; machine "
          f"shared, timings noisy); wall {r['wall_seconds']:.0f} s")


def plot(r: dict, out: Path) -> str | None:
    """Held-out error against samples, active and coverage side by side, one line per instance."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib not installed: no plot")
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, name in zip(axes, ("coverage", "active"), strict=True):
        for p in r["per_instance"]:
            c = p[name]
            ax.plot([x["samples"] for x in c], [x["median_mm"] for x in c], marker="o",
                    label=f"instance {p['instance_seed']}")
        ax.axhline(GOAL_MM, ls="--", color="grey", lw=1)
        ax.set(yscale="log", xlabel="samples collected", title=f"{name} placement")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("median held-out error (mm)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "data_active.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"plot: {path}")
    return str(path)


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    a5, c5 = result["active"]["samples_to_mm"]["5"], result["coverage"]["samples_to_mm"]["5"]
    goal = f"<= {GOAL_RATIO * c5:.0f}" if c5 is not None else f"<= {GOAL_RATIO}x coverage"
    return [("data active samples to 5 mm (vs coverage)", a5, c5, goal)]
