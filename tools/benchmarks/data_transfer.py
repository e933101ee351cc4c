"""``bench data`` section ``transfer``: a localiser pretrained on many simulated robots, adapted to a new
robot with K samples, against identification, scratch at K and scratch on 2,000 samples, and the
recommendation at each K (held-out reference points; how in ``docs/transfer.md``)."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time
from collections import Counter

import numpy as np

from calibrationless import train
from calibrationless.features import AXES, ScalingLimits
from calibrationless.pretrain import PRETRAIN_RECIPE, AdaptConfig, pretrain, recommend
from calibrationless.pretrain.adapt import CANDIDATES, mae_mm, mean_mm
from sim_devices.instance import RobotInstance
from tools.benchmarks.peers import INSTANCE_SEED0
from tools.pretrain_localiser import PRETRAIN_SEED0, simulated_pretraining_data, simulated_robot

log = logging.getLogger(__name__)

SIZES = (25, 50, 100, 250)
SCRATCH_SAMPLES = 2000
SAMPLES_PER_RP = 5
GOAL_K = 50
QUICK_CANDIDATES = ("pretrained", "last-layer-1", "inputs-0.1", "finetune-1e-3")
GOAL_RATIO = 1.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--transfer-instances", type=int, default=None,
                        help="pretraining robots (default 20; quick 6)")
    parser.add_argument("--transfer-samples", type=int, default=None,
                        help="samples per pretraining robot (default 500; quick 250)")
    parser.add_argument("--transfer-test-robots", type=int, default=None, help="test robots (default 5; quick 3)")
    parser.add_argument("--transfer-test-samples", type=int, default=None,
                        help="held-out samples per test robot (default 500; quick 200)")
    parser.add_argument("--transfer-epochs", type=int, default=None,
                        help="pretraining and from-scratch steps (default 3000; quick 800)")
    parser.add_argument("--transfer-sizes", type=str, default=None, help="K values (default 25,50,100,250)")


@dataclasses.dataclass(frozen=True)
class Settings:
    instances: int
    samples: int
    test_robots: int
    test_samples: int
    recipe: train.Recipe
    adapt: AdaptConfig
    sizes: tuple[int, ...]


def settings(args: argparse.Namespace) -> Settings:
    quick = bool(getattr(args, "quick", False))
    epochs = args.transfer_epochs or (800 if quick else 3000)
    recipe = dataclasses.replace(PRETRAIN_RECIPE, epochs=epochs)
    cands = CANDIDATES
    if quick:
        recipe = dataclasses.replace(recipe, name="pretrain-stereo[quick]", hidden=(32, 32), ensemble=2)
        cands = tuple(dataclasses.replace(c, epochs=150) if c.kind == "finetune" else c for c in CANDIDATES
                      if c.name in QUICK_CANDIDATES)
    sizes = tuple(int(s) for s in args.transfer_sizes.split(",")) if args.transfer_sizes else SIZES
    return Settings(instances=args.transfer_instances or (6 if quick else 20),
                    samples=args.transfer_samples or (250 if quick else 500),
                    test_robots=args.transfer_test_robots or (3 if quick else 5),
                    test_samples=args.transfer_test_samples or (200 if quick else 500),
                    recipe=recipe, adapt=AdaptConfig(candidates=cands, folds=3), sizes=sizes)


def _score(pred: np.ndarray, labels: np.ndarray, truth: np.ndarray) -> dict:
    return {"mae_mm": mae_mm(pred, labels), "truth_mae_mm": mae_mm(pred, truth)}


def _median(runs: list[dict], key: str = "mae_mm") -> dict[str, float]:
    return {a: float(np.median([r[key][a] for r in runs])) for a in AXES}


def run_robot(s: Settings, pre, i: int, scaling: ScalingLimits) -> dict:
    """Every method at every K on test robot ``i`` (instance seed ``INSTANCE_SEED0 + i``)."""
    inst = RobotInstance.sample(INSTANCE_SEED0 + i)
    seed = (INSTANCE_SEED0 + i) * 10
    pool, _ = simulated_robot(inst, SCRATCH_SAMPLES, SCRATCH_SAMPLES // SAMPLES_PER_RP, seed + 5)
    test, test_truth = simulated_robot(inst, s.test_samples, max(2, s.test_samples // SAMPLES_PER_RP), seed + 6)
    out: dict = {"instance_seed": inst.seed, "severity": inst.severity, "per_k": {}}
    out["pretrained"] = _score(train.predict(pre, test.features)[0], test.targets_m, test_truth)
    scratch = train.fit(s.recipe, pool.features, pool.targets_m, scaling, seed=i)[0]
    out["scratch_2000"] = {**_score(train.predict(scratch, test.features)[0], test.targets_m, test_truth),
                           "n_train": len(pool)}
    for k in s.sizes:
        sub = pool.subset(np.flatnonzero(pool.rp_id < max(2, k // SAMPLES_PER_RP)))
        t0 = time.perf_counter()
        rec = recommend(pre, sub.features, sub.targets_m, sub.rp_id, "root", dataclasses.replace(s.adapt, seed=i))
        e: dict = {"n_train": len(sub), "reference_points": sub.n_reference_points, "choice": rec.adaptation.choice,
                   "recommended": rec.choice, "cv_mae_mm": rec.cv_mae_mm}
        e["adapted"] = _score(train.predict(rec.adaptation.model, test.features)[0], test.targets_m, test_truth)
        if rec.identified is not None:
            e["identified"] = _score(rec.identified.predict(test.features), test.targets_m, test_truth)
        else:
            e["identified"] = {"mae_mm": {a: float("nan") for a in AXES},
                               "truth_mae_mm": {a: float("nan") for a in AXES}}
        e["recommended_score"] = e[rec.choice]
        sc = train.fit(s.recipe, sub.features, sub.targets_m, scaling, seed=i)[0]
        e["scratch"] = _score(train.predict(sc, test.features)[0], test.targets_m, test_truth)
        e["seconds"] = time.perf_counter() - t0
        out["per_k"][str(k)] = e
        log.info("test robot %d K=%d: adapted %.2f (%s), identified %.2f, scratch %.2f, recommended %s", i, k,
                 mean_mm(e["adapted"]["mae_mm"]), e["choice"], mean_mm(e["identified"]["mae_mm"]),
                 mean_mm(e["scratch"]["mae_mm"]), rec.choice)
    return out


def run(args: argparse.Namespace) -> dict:
    s = settings(args)
    t_start = time.perf_counter()
    test_seeds = [INSTANCE_SEED0 + i for i in range(s.test_robots)]
    t0 = time.perf_counter()
    data = simulated_pretraining_data(s.instances, s.samples, max(1, s.samples // SAMPLES_PER_RP),
                                      PRETRAIN_SEED0, exclude=test_seeds)
    if {d.meta["instance_seed"] for d in data} & set(test_seeds):
        raise RuntimeError("transfer: a test robot is among the pretraining robots")
    scaling = ScalingLimits.from_dict(data[0].meta["scaling"])
    gen_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    pre = pretrain(data, scaling, s.recipe, seed=0)
    pre_s = time.perf_counter() - t0
    robots = [run_robot(s, pre, i, scaling) for i in range(s.test_robots)]
    res: dict = {
        "quick": bool(getattr(args, "quick", False)),
        "pretraining": {"instances": s.instances, "samples_per_instance": s.samples, "recipe": s.recipe.name,
                        "epochs": s.recipe.epochs, "instance_seeds": [d.meta["instance_seed"] for d in data],
                        "generate_seconds": gen_s, "train_seconds": pre_s},
        "test_instance_seeds": test_seeds, "samples_per_rp": SAMPLES_PER_RP,
        "candidates": [c.name for c in s.adapt.candidates],
        "mae_mm": {}, "truth_mae_mm": {}, "scratch": {"mae_mm": {}}, "identification": {"mae_mm": {},
                                                                                        "truth_mae_mm": {}},
        "recommended": {}, "adapt_choices": {},
        "pretrained_only": {"mae_mm": _median([r["pretrained"] for r in robots])},
        "scratch_2000": {"mae_mm": _median([r["scratch_2000"] for r in robots]),
                         "truth_mae_mm": _median([r["scratch_2000"] for r in robots], "truth_mae_mm")},
        "robots": robots,
    }
    for k in map(str, s.sizes):
        per = [r["per_k"][k] for r in robots]
        res["mae_mm"][k] = _median([p["adapted"] for p in per])
        res["truth_mae_mm"][k] = _median([p["adapted"] for p in per], "truth_mae_mm")
        res["identification"]["mae_mm"][k] = _median([p["identified"] for p in per])
        res["identification"]["truth_mae_mm"][k] = _median([p["identified"] for p in per], "truth_mae_mm")
        res["scratch"]["mae_mm"][k] = _median([p["scratch"] for p in per])
        choices = [p["recommended"] for p in per]
        better = ["adapted" if mean_mm(p["adapted"]["mae_mm"]) < mean_mm(p["identified"]["mae_mm"]) else "identified"
                  for p in per]
        res["recommended"][k] = {"choice": Counter(choices).most_common(1)[0][0], "per_robot": choices,
                                 "better_on_test_per_robot": better,
                                 "mae_mm": _median([p["recommended_score"] for p in per])}
        res["adapt_choices"][k] = [p["choice"] for p in per]
    res["goal"] = _goal(res)
    res["wall_seconds"] = time.perf_counter() - t_start
    _print(res)
    return res


def _goal(res: dict) -> dict:
    k = str(GOAL_K)
    if k not in res["mae_mm"]:
        return {}
    ratio = mean_mm(res["mae_mm"][k]) / mean_mm(res["scratch_2000"]["mae_mm"])
    worst = max(res["mae_mm"][k][a] / res["scratch_2000"]["mae_mm"][a] for a in AXES)
    return {"k": GOAL_K, "ratio_mean_of_axes": ratio, "ratio_worst_axis": worst, "met": worst <= GOAL_RATIO}


def _fmt(m: dict[str, float]) -> str:
    return " ".join(f"{m[a]:7.2f}" for a in AXES)


def _print(res: dict) -> None:
    p = res["pretraining"]
    print(f"bench data transfer: pretrained {p['recipe']} on {p['instances']} simulated robots x "
          f"{p['samples_per_instance']} samples ({p['generate_seconds']:.0f} s data, {p['train_seconds']:.0f} s "
          f"training); median over {len(res['test_instance_seeds'])} test robots, MAE mm x y z on held-out "
          f"reference points (labels)")
    print(f"{'K':>5s} {'method':14s} {'x':>7s} {'y':>7s} {'z':>7s}")
    print(f"{'-':>5s} {'pretrained':14s} {_fmt(res['pretrained_only']['mae_mm'])}")
    for k in res["mae_mm"]:
        r = res["recommended"][k]
        print(f"{k:>5s} {'adapted':14s} {_fmt(res['mae_mm'][k])}   adaptation chosen: {res['adapt_choices'][k]}")
        print(f"{k:>5s} {'identified':14s} {_fmt(res['identification']['mae_mm'][k])}")
        print(f"{k:>5s} {'scratch':14s} {_fmt(res['scratch']['mae_mm'][k])}")
        print(f"{k:>5s} {'recommended':14s} {_fmt(r['mae_mm'])}   recommends {r['choice']} {r['per_robot']} "
              f"(better on test: {r['better_on_test_per_robot']})")
    print(f"{SCRATCH_SAMPLES:>5d} {'scratch':14s} {_fmt(res['scratch_2000']['mae_mm'])}")
    g = res["goal"]
    if g:
        print(f"goal: adapted at K={g['k']} within {GOAL_RATIO}x of the {SCRATCH_SAMPLES}-sample model: worst axis "
              f"{g['ratio_worst_axis']:.2f}x, mean {g['ratio_mean_of_axes']:.2f}x: {'met' if g['met'] else 'NOT met'}")
    print(f"transfer wall time {res['wall_seconds']:.0f} s")


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    rows: list[tuple[str, object, object, str]] = []
    g = result.get("goal") or {}
    if g:
        k = str(g["k"])
        for a in AXES:
            rows.append((f"transfer K={k} adapted MAE {a} mm vs {SCRATCH_SAMPLES}-sample scratch",
                         result["mae_mm"][k][a], result["scratch_2000"]["mae_mm"][a], f"<= {GOAL_RATIO}x"))
    for k in result.get("mae_mm", {}):
        best = min(mean_mm(result["mae_mm"][k]), mean_mm(result["identification"]["mae_mm"][k]))
        rows.append((f"transfer K={k} recommended ({result['recommended'][k]['choice']}) vs better of adapted, "
                     "identified MAE mm", mean_mm(result["recommended"][k]["mae_mm"]), best, "<= 1.1x"))
    return rows

