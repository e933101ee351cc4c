"""``bench sim``: the learned localiser against classical triangulation on a simulated robot.

One robot instance, drawn from ``--seed`` (a learned localiser belongs to one robot: it is trained
and tested on that instance). Two datasets are rendered with the direct sampler: a training set
(``train`` samples at ``train / 10`` reference points) and a test set at other reference points
(drawn from another seed, so never seen in training). The training set is written reference
point by reference point in farthest-point order, so its first ``n`` rows are what a collection
of ``n`` samples at ``n / 10`` well spread reference points would give: the learning curve trains
on those prefixes.

On the test set: the oracle (triangulation with the instance's true kinematics and cameras, the
floor the sensors allow with this detector), the nominal triangulation (the robot calibrated from
CAD), and the paper's recipe and the best recipe at every training size. Also the time to render a
stereo pair with each renderer that loads. Datasets are cached under ``OUT/sim-cache`` (reused when
the seed, instance and sampler settings match) because rendering thousands of pairs takes minutes.

Goals: best recipe at most 5 mm MAE on every axis with at most 4,000 samples, at most 2.5 times the
oracle's error, at least 4 times better than the nominal triangulation; a pair in at most 150 ms
(TinyRenderer) and 60 ms (EGL).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np

from calibrationless import train
from calibrationless.dataset import Dataset, DatasetError, load_folder
from calibrationless.features import AXES, ScalingLimits
from calibrationless.geometry import GeometricLocaliser
from calibrationless.runtime import Localiser
from calibrationless.vision import RedBlockDetector
from drivers import kinematics as kin
from sim_devices.instance import RobotInstance
from sim_devices.render import RenderError, StereoRenderer, measure_render_pair_ms
from sim_devices.sampler import SamplerConfig, run_sampler
from sim_devices.world import World

NAME = "sim"
HELP = "simulated robot: learned localiser vs oracle and nominal triangulation, learning curves, render speed"

log = logging.getLogger(__name__)

TRAIN_SIZES = (250, 500, 1000, 2000, 4000)
QUICK_TRAIN_SIZES = (250, 500, 1000)
GOAL_MAE_MM = 5.0
GOAL_ORACLE_RATIO = 2.5
GOAL_NOMINAL_FACTOR = 4.0
GOAL_RENDER_MS = {"tiny": 150.0, "egl": 60.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=2026, help="robot instance (and data) seed (default 2026)")
    parser.add_argument("--renderer", choices=("auto", "tiny", "egl"), default="auto",
                        help="renderer for the datasets (default auto: EGL where it loads)")
    parser.add_argument("--sizes", type=str, default=None,
                        help="training sizes, comma separated (default 250,500,1000,2000,4000; quick 250,500,1000)")
    parser.add_argument("--test-samples", type=int, default=None, help="test samples (default 1000; quick 300)")
    parser.add_argument("--samples-per-rp", type=int, default=10, help="samples per reference point (default 10)")
    parser.add_argument("--paper-runs", type=int, default=None, help="runs of the paper recipe (default 3; quick 1)")
    parser.add_argument("--best-runs", type=int, default=1, help="runs of the best recipe (default 1)")
    parser.add_argument("--recipes", type=str, default="",
                        help="more recipes to evaluate, comma separated: a name of train.RECIPES, or "
                        "NAME:TRANSFORM for a recipe with another input transform (prototyping)")
    parser.add_argument("--render-pairs", type=int, default=None, help="pairs per render timing (default 10; quick 3)")
    parser.add_argument("--cache", type=Path, default=None, help="dataset cache folder (default OUT/sim-cache)")


# --------------------------------------------------------------------------------------------------
# datasets


def _cache_key(config: SamplerConfig, instance: RobotInstance) -> str:
    # every sampler setting is in the key, parallel rendering too (EGL in a worker process can differ
    # from the main process in the last bits of a few edge pixels)
    blob = json.dumps({"sampler": config.to_dict(), "instance": instance.to_dict()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def cached_dataset(cache: Path, role: str, config: SamplerConfig, instance: RobotInstance) -> Dataset:
    """The dataset for ``config`` on ``instance``: loaded from the cache when complete, else rendered."""
    folder = cache / f"{role}-{_cache_key(config, instance)}"
    if (folder / "meta.json").is_file():
        try:
            ds = load_folder(folder)
            if ds.meta.get("samples") == config.samples and len(ds) == config.samples:
                log.info("%s set: reusing %s (%d samples)", role, folder, len(ds))
                return ds
        except DatasetError as exc:
            log.info("%s set: cached copy unusable (%s)", role, exc)
        log.info("%s set: cached copy incomplete, rendering it again", role)
    if folder.exists():
        shutil.rmtree(folder)
    log.info("%s set: rendering %d samples at %d reference points into %s", role, config.samples, config.rps, folder)
    run_sampler(config, instance, folder, progress=True)
    return load_folder(folder)


def _resolve_renderer(requested: str, timings: dict[str, dict]) -> str:
    if requested != "auto":
        return requested
    return "egl" if "egl" in timings else "tiny"


def measure_renderers(pairs: int, seed: int) -> dict[str, dict]:
    """Per renderer that loads, the faster of sequential and parallel (right eye in a worker) rendering."""
    out: dict[str, dict] = {}
    for renderer in ("tiny", "egl"):
        runs = []
        for parallel in (False, True):
            try:
                runs.append(measure_render_pair_ms(renderer, n=pairs, seed=seed, parallel=parallel))
            except (RenderError, OSError) as exc:
                log.info("renderer %s (parallel=%s) unavailable: %s", renderer, parallel, exc)
                break
        if runs:
            best = min(runs, key=lambda r: r["median_ms"])
            out[renderer] = {"best": best, "runs": runs}
    return out


def measure_detect_ms(renderer: str, seed: int, repeats: int = 50) -> dict[str, float]:
    """Time of the red-block detector on one rendered 640x480 image of each eye (median of repeats)."""
    with World(RobotInstance.sample(seed)) as world, StereoRenderer(world, renderer=renderer, seed=seed) as r:
        world.place_block_root((-0.36, -0.08, 0.04))
        world.set_humanoid_pose_deg({"neck_pitch": -25.0, "eyes_tilt": -18.0, "eyes_vergence": 12.0})
        pair = r.render_pair()
    det = RedBlockDetector()
    times = []
    for _ in range(repeats):
        for eye in ("left", "right"):
            t0 = time.perf_counter()
            d = det.detect(pair[eye])
            times.append((time.perf_counter() - t0) * 1000.0)
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)), "status": d.status.value}


# --------------------------------------------------------------------------------------------------
# evaluation


def mae_mm(pred_m: np.ndarray, truth_m: np.ndarray) -> dict[str, float]:
    err = np.abs(pred_m - truth_m) * 1000.0
    return {a: float(np.nanmean(err[:, i])) for i, a in enumerate(AXES)}


def _recipe(spec: str) -> train.Recipe:
    if ":" in spec:
        name, transform = spec.split(":", 1)
        base = train.resolve_recipe(name)
        return dataclasses.replace(base, name=f"{base.name}:{transform}", input_transform=transform)
    return train.resolve_recipe(spec)


def learning_curve(
    recipe: train.Recipe, train_ds: Dataset, test_ds: Dataset, sizes: tuple[int, ...], scaling: ScalingLimits,
    runs: int, seed: int,
) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for n in sizes:
        t0 = time.perf_counter()
        models = train.fit(recipe, train_ds.features[:n], train_ds.targets_m[:n], scaling, seed=seed, runs=runs)
        train_s = time.perf_counter() - t0
        per_run = [mae_mm(Localiser.from_model(m).predict(test_ds.features), test_ds.targets_m) for m in models]
        mean = {a: float(np.mean([r[a] for r in per_run])) for a in AXES}
        out[str(n)] = {
            "mae_mm": mean,
            "mae_mm_min": {a: float(np.min([r[a] for r in per_run])) for a in AXES},
            "mae_mm_max": {a: float(np.max([r[a] for r in per_run])) for a in AXES},
            "runs": runs,
            "reference_points": int(np.unique(train_ds.rp_id[:n]).size),
            "train_s": train_s,
        }
        log.info("%s, %d samples: MAE %s mm (%.0f s)", recipe.name, n,
                 {a: round(v, 2) for a, v in mean.items()}, train_s)
    return out


def _fmt(m: dict[str, float]) -> str:
    return " ".join(f"{m[a]:7.2f}" for a in AXES)


def _goals(result: dict) -> dict:
    oracle, nominal = result["oracle"]["mae_mm"], result["nominal"]["mae_mm"]
    sizes = sorted(int(n) for n in result["best"] if int(n) <= 4000)
    best_n = min(sizes, key=lambda n: max(result["best"][str(n)]["mae_mm"].values()))
    best = result["best"][str(best_n)]["mae_mm"]
    goals = {
        "best_n_train": best_n,
        "best_max_axis_mm": max(best.values()),
        "mae_le_5mm": all(best[a] <= GOAL_MAE_MM for a in AXES),
        "oracle_ratio": {a: best[a] / oracle[a] for a in AXES},
        "nominal_factor": {a: nominal[a] / best[a] for a in AXES},
    }
    goals["le_2p5x_oracle"] = all(v <= GOAL_ORACLE_RATIO for v in goals["oracle_ratio"].values())
    goals["ge_4x_better_than_nominal"] = all(v >= GOAL_NOMINAL_FACTOR for v in goals["nominal_factor"].values())
    if "geometric_calibrated" in result:
        calibrated = result["geometric_calibrated"]["mae_mm"]
        goals["calibrated_ratio"] = {a: best[a] / calibrated[a] for a in AXES}
        goals["le_half_calibrated"] = all(v <= 0.5 for v in goals["calibrated_ratio"].values())
    goals["render_ms_ok"] = {
        r: result["render_pair_ms"][r] <= GOAL_RENDER_MS[r] for r in result["render_pair_ms"] if r in GOAL_RENDER_MS
    }
    return goals


def run(args: argparse.Namespace) -> dict:
    quick = bool(getattr(args, "quick", False))
    default_sizes = QUICK_TRAIN_SIZES if quick else TRAIN_SIZES
    sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else default_sizes
    n_test = args.test_samples or (300 if quick else 1000)
    paper_runs = args.paper_runs or (1 if quick else 3)
    pairs = args.render_pairs or (3 if quick else 10)
    spr = max(1, int(args.samples_per_rp))
    cache = args.cache or (Path(args.out) / "sim-cache")
    seed = int(args.seed)
    t_start = time.perf_counter()

    timings = measure_renderers(pairs, seed)
    renderer = _resolve_renderer(args.renderer, timings)
    instance = RobotInstance.sample(seed)
    n_train = max(sizes)
    train_cfg = SamplerConfig(samples=n_train, rps=max(1, n_train // spr), seed=seed * 100 + 1, renderer=renderer,
                              parallel=True)
    test_cfg = SamplerConfig(samples=n_test, rps=max(1, n_test // spr), seed=seed * 100 + 2, renderer=renderer,
                             parallel=True)
    t0 = time.perf_counter()
    train_ds = cached_dataset(cache, "train", train_cfg, instance)
    test_ds = cached_dataset(cache, "test", test_cfg, instance)
    data_s = time.perf_counter() - t0
    scaling = ScalingLimits.from_dict(train_ds.meta["scaling"])
    train_rps = np.asarray(train_ds.meta["reference_points_root_m"])
    test_rps = np.asarray(test_ds.meta["reference_points_root_m"])
    gap_m = float(np.min(np.linalg.norm(test_rps[:, None] - train_rps[None], axis=2), axis=1).min())

    cams = instance.true_cameras()
    oracle = GeometricLocaliser(instance.true_humanoid_geometry(), cams["left"], cams["right"], name="oracle")
    nominal = GeometricLocaliser(kin.NOMINAL_HUMANOID, kin.NOMINAL_CAMERA, kin.NOMINAL_CAMERA, name="nominal")
    result: dict = {
        "seed": seed,
        "instance_seed": instance.seed,
        "renderer": renderer,
        "n_test": len(test_ds),
        "test_reference_points": int(test_ds.n_reference_points),
        "train_reference_points": int(train_ds.n_reference_points),
        "min_test_to_train_rp_distance_m": gap_m,
        "rejections": {"train": train_ds.meta.get("rejections"), "test": test_ds.meta.get("rejections")},
        "oracle": {"mae_mm": mae_mm(oracle.predict(test_ds.features), test_ds.targets_m)},
        "nominal": {"mae_mm": mae_mm(nominal.predict(test_ds.features), test_ds.targets_m)},
        "geometric_calibrated": _calibrated_baseline(instance.seed, renderer, test_ds),
        "render_pair_ms": {r: t["best"]["median_ms"] for r, t in timings.items()},
        "render_pair_cpu_ms": {r: t["best"]["cpu_ms"] for r, t in timings.items()},
        "render_detail": timings,
        "detect_ms": measure_detect_ms(renderer, seed),
        "dataset_seconds": data_s,
    }
    recipes = {"paper": (train.resolve_recipe("paper"), paper_runs), "best": (train.resolve_recipe("best"),
                                                                             int(args.best_runs))}
    for spec in filter(None, (s.strip() for s in args.recipes.split(","))):
        recipes[spec] = (_recipe(spec), 1)
    result["recipes"] = {key: rec.name for key, (rec, _) in recipes.items()}
    for key, (rec, runs) in recipes.items():
        result[key] = learning_curve(rec, train_ds, test_ds, sizes, scaling, runs, seed)
    result["goals"] = _goals(result)
    result["wall_seconds"] = time.perf_counter() - t_start
    _print_table(result, sizes, list(recipes))
    return result


def _calibrated_baseline(instance_seed: int, renderer: str, test_ds) -> dict:
    """The lab's baseline: calibrate-cameras' own procedure on the instance's simulated workcell
    (checkerboard views through the camera drivers), then triangulation on the nominal kinematics."""
    from calibrationless.geometry import CalibratedGeometricLocaliser
    from tools.calibrate_cameras import calibrate_sim_instance

    cal = calibrate_sim_instance(instance_seed, renderer=renderer)
    loc = CalibratedGeometricLocaliser(cal)
    return {"mae_mm": mae_mm(loc.predict(test_ds.features), test_ds.targets_m), "views": cal.views,
            "rms_px": cal.rms_px}


def _print_table(result: dict, sizes: tuple[int, ...], keys: list[str]) -> None:
    print(f"bench sim: instance seed {result['seed']}, renderer {result['renderer']}, "
          f"{result['n_test']} test samples at {result['test_reference_points']} unseen reference points "
          f"(nearest training RP >= {1000 * result['min_test_to_train_rp_distance_m']:.1f} mm)")
    print(f"{'localiser':28s} {'n_train':>7s} {'x mm':>7s} {'y mm':>7s} {'z mm':>7s}")
    print(f"{'oracle triangulation':28s} {'-':>7s} {_fmt(result['oracle']['mae_mm'])}")
    print(f"{'nominal triangulation':28s} {'-':>7s} {_fmt(result['nominal']['mae_mm'])}")
    if "geometric_calibrated" in result:
        print(f"{'calibrated triangulation':28s} {'-':>7s} {_fmt(result['geometric_calibrated']['mae_mm'])}")
    for key in keys:
        label = key if key == result["recipes"][key] else f"{key} ({result['recipes'][key]})"
        for n in sizes:
            print(f"{label:28s} {n:7d} {_fmt(result[key][str(n)]['mae_mm'])}")
    for r, ms in result["render_pair_ms"].items():
        b = result["render_detail"][r]["best"]
        print(f"render pair {r:5s}: {ms:6.1f} ms median (parallel={b['parallel']}, cpu {b['cpu_ms']:.1f} ms), "
              f"goal <= {GOAL_RENDER_MS[r]:g} ms")
    print(f"detector: {result['detect_ms']['median_ms']:.2f} ms per 640x480 image (median)")
    g = result["goals"]
    ratio = " ".join(f"{a} {v:.2f}" for a, v in g["oracle_ratio"].items())
    factor = " ".join(f"{a} {v:.1f}" for a, v in g["nominal_factor"].items())
    print(f"best recipe at {g['best_n_train']} samples: worst axis {g['best_max_axis_mm']:.2f} mm "
          f"(goal <= {GOAL_MAE_MM:g}: {'met' if g['mae_le_5mm'] else 'NOT met'})")
    print(f"  / oracle: {ratio} (goal <= {GOAL_ORACLE_RATIO:g}: {'met' if g['le_2p5x_oracle'] else 'NOT met'})")
    print(f"  nominal / best: {factor} (goal >= {GOAL_NOMINAL_FACTOR:g}: "
          f"{'met' if g['ge_4x_better_than_nominal'] else 'NOT met'})")
    if "calibrated_ratio" in g:
        cr = " ".join(f"{a} {v:.2f}" for a, v in g["calibrated_ratio"].items())
        print(f"  best / calibrated: {cr} (goal <= 0.5: {'met' if g['le_half_calibrated'] else 'NOT met'})")


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    g = result["goals"]
    n = str(g["best_n_train"])
    best = result["best"][n]["mae_mm"]
    rows = [(f"sim best MAE {a} mm (n={n}) vs oracle", best[a], result["oracle"]["mae_mm"][a],
             f"<= {GOAL_MAE_MM:g} mm, <= {GOAL_ORACLE_RATIO:g}x oracle") for a in AXES]
    rows += [(f"sim nominal triangulation MAE {a} mm vs best", result["nominal"]["mae_mm"][a], best[a],
              f">= {GOAL_NOMINAL_FACTOR:g}x best") for a in AXES]
    rows += [(f"sim render pair {r} ms", ms, None, f"<= {GOAL_RENDER_MS[r]:g} ms")
             for r, ms in result["render_pair_ms"].items()]
    rows.append(("sim red-block detection ms per image", result["detect_ms"]["median_ms"], None, "a few ms"))
    return rows
