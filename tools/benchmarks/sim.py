"""``bench sim``: the learned localiser against triangulation, over many simulated robots, on honest labels.

More in ``docs/modules.md`` (section ``tools.benchmarks.sim``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibrationless import train
from calibrationless.dataset import Dataset, DatasetError, load_folder
from calibrationless.features import AXES, ScalingLimits
from calibrationless.geometry import GeometricLocaliser
from calibrationless.runtime import Localiser
from calibrationless.vision import RedBlockDetector
from controller.registration import (
    MarkerObservation,
    Registration,
    RegistrationError,
    fit_hand_marker,
    plan_marker_poses,
    registration_error,
)
from drivers import description as kin
from sim_devices.instance import RobotInstance
from sim_devices.render import RenderError, StereoRenderer, measure_render_pair_ms
from sim_devices.world import World
from tools.cli_options import add_instance_seed_argument
from tools.sampling import (
    PLACER_MOTOR_COLUMNS,
    TRUTH_FILE,
    SamplerConfig,
    default_registration,
    observe_hand_marker,
    run_sampler,
)

NAME = "sim"
HELP = "simulated robots: learned localiser vs triangulation over many instances, label error, sessions"

log = logging.getLogger(__name__)

DEFAULT_INSTANCES = tuple(range(10))
QUICK_INSTANCES = (0, 1, 2)
TRAIN_SIZES = (2000,)
QUICK_TRAIN_SIZES = (500,)
GOAL_MAE_MM = 5.0
GOAL_CALIBRATED_SHARE = 0.5
GOAL_SESSION_RATIO = 1.5
GOAL_RENDER_MS = {"tiny": 150.0, "egl": 60.0}
# label error sources that the ablation takes exact one at a time (then all together)
LABEL_SOURCES: tuple[str, ...] = ("registration", "placer_chain", "block_seating")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--instances", type=str, default=None,
                        help="robot instance seeds, comma separated (default 0..9; quick 0,1,2)")
    add_instance_seed_argument(parser, None, "one robot instance (same as --instances N)", old=("--seed",))
    parser.add_argument("--sessions", action=argparse.BooleanOptionalAction, default=True,
                        help="also test the session-1 model in session 2 (default on)")
    parser.add_argument("--registration", choices=("profile", "hand-marker"), default="profile",
                        help="how the learned localiser's labels reach the root frame (default profile); the other "
                        "method is reported beside it")
    parser.add_argument("--ablation", choices=("auto", "always", "never"), default="auto",
                        help="the error-source table: when a goal is missed (auto), always, or never")
    parser.add_argument("--renderer", choices=("auto", "tiny", "egl"), default="auto",
                        help="renderer for the datasets (default auto: EGL where it loads)")
    parser.add_argument("--sizes", type=str, default=None,
                        help="training sizes, comma separated; the largest is the learned figure (default 2000; "
                        "quick 500)")
    parser.add_argument("--test-samples", type=int, default=None, help="test samples per set (default 500; quick 100)")
    parser.add_argument("--samples-per-rp", type=int, default=10, help="samples per reference point (default 10)")
    parser.add_argument("--recipe", type=str, default="best", help="recipe of the learned localiser (default best)")
    parser.add_argument("--render-pairs", type=int, default=None, help="pairs per render timing (default 10; quick 3)")
    parser.add_argument("--cache", type=Path, default=None, help="dataset cache folder (default OUT/sim-cache)")


# --------------------------------------------------------------------------------------------------
# datasets


def _cache_key(config: SamplerConfig, instance: RobotInstance, registration: dict) -> str:
    # every sampler setting is in the key, parallel rendering too (EGL in a worker process can differ
    # from the main process in the last bits of a few edge pixels)
    blob = json.dumps({"sampler": config.to_dict(), "instance": instance.to_dict(), "registration": registration},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def cached_dataset(cache: Path, role: str, config: SamplerConfig, instance: RobotInstance,
                   registration: dict | None = None) -> Dataset:
    """The dataset for ``config`` on ``instance``: loaded from the cache when complete, else rendered."""
    reg = default_registration(instance) if registration is None else registration
    folder = cache / f"{role}-{_cache_key(config, instance, reg)}"
    if (folder / "meta.json").is_file() and (folder / TRUTH_FILE).is_file():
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
    run_sampler(config, instance, folder, progress=True, registration=reg)
    return load_folder(folder)


def truth_of(ds: Dataset) -> np.ndarray:
    """The true block centres (N,3) of a sampler dataset (scoring only)."""
    t = np.loadtxt(Path(ds.source) / TRUTH_FILE, delimiter=",", skiprows=1, ndmin=2)
    if t.shape != ds.targets_m.shape:
        raise DatasetError(f"{ds.source}/{TRUTH_FILE}: {t.shape[0]} rows for {len(ds)} samples")
    return t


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
# labels and their error sources


def mae_mm(pred_m: np.ndarray, truth_m: np.ndarray) -> dict[str, float]:
    err = np.abs(pred_m - truth_m) * 1000.0
    return {a: float(np.nanmean(err[:, i])) for i, a in enumerate(AXES)}


def error_stats_mm(pred_m: np.ndarray, truth_m: np.ndarray) -> dict[str, float]:
    e = 1e3 * np.linalg.norm(np.asarray(pred_m) - np.asarray(truth_m), axis=1)
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(e.max())}


def labels_with_sources_exact(ds: Dataset, instance: RobotInstance, exact: tuple[str, ...]) -> np.ndarray:
    """Scoring only: the root-frame labels of ``ds``'s placements with the named label error sources
    taken exact (``registration``: the true base; ``placer_chain``: the true links and encoder zeros;
    ``block_seating``: the block's true seat). All three exact give the truth."""
    reg = np.asarray(ds.registration["root_T_placer_base"], dtype=float) if ds.registration else \
        instance.nominal_placer_base()
    base = instance.true_placer_base() if "registration" in exact else reg
    chain = instance.true_katana_geometry() if "placer_chain" in exact else kin.NOMINAL_KATANA
    seat = instance.block_seat() if "block_seating" in exact else np.eye(4)
    motors = np.column_stack([ds.diagnostics[c] for c in PLACER_MOTOR_COLUMNS])
    out = np.empty((len(ds), 3))
    for i, m in enumerate(motors):
        pose = base @ kin.katana_block_pose(chain, dict(zip(kin.KATANA_MOTOR_NAMES, m, strict=True))) @ seat
        out[i] = pose[:3, 3]
    return out


# --------------------------------------------------------------------------------------------------
# localisers


@dataclass
class InstanceContext:
    """What a localiser factory may use: the instance (the oracle's truth) and the training set."""

    instance: RobotInstance
    test_instance: RobotInstance
    train_ds: Dataset
    renderer: str = "auto"


def _nominal(ctx: InstanceContext) -> GeometricLocaliser:
    return GeometricLocaliser.nominal()


def _calibrated(ctx: InstanceContext) -> GeometricLocaliser:
    """The lab's baseline: calibrate-cameras' own procedure on the instance's simulated workcell
    (checkerboard views through the camera drivers), then triangulation on the nominal kinematics."""
    from calibrationless.geometry import CalibratedGeometricLocaliser
    from tools.calibrate_cameras import calibrate_sim_instance

    cal = calibrate_sim_instance(ctx.instance.seed, renderer=ctx.renderer)
    log.info("instance %d: camera calibration from %d views, rms %s px", ctx.instance.seed, cal.views,
             ", ".join(f"{k} {v:.2f}" for k, v in cal.rms_px.items()))
    return CalibratedGeometricLocaliser(cal)


def _oracle(ctx: InstanceContext) -> GeometricLocaliser:
    inst = ctx.test_instance
    cams = inst.true_cameras()
    return GeometricLocaliser(inst.true_humanoid_geometry(), cams["left"], cams["right"], name="geometric_oracle")


# name -> factory(ctx): a localiser with ``predict(features) -> (N,3)``, or (None, why not)
LOCALISERS: dict[str, Callable[[InstanceContext], object]] = {
    "geometric_nominal": _nominal,
    "geometric_calibrated": _calibrated,
    "geometric_oracle": _oracle,
}


def hand_marker_registration(instance: RobotInstance, placer_localiser, renderer: str, seed: int) -> Registration:
    """The hand-marker procedure on ``instance``: nominal poses, rendered views, the rigid fit."""
    poses = plan_marker_poses()
    views, missed = observe_hand_marker(instance, poses, seed=seed, renderer=renderer)
    reg = fit_hand_marker(placer_localiser, [MarkerObservation(v.features, v.joints_deg) for v in views])
    reg.details["poses_missed"] = missed
    return reg


# per instance seed: what ``ablate`` needs if the ablation is asked for after the summary
_LATER: dict[int, tuple] = {}


class _InPlacerFrame:
    """A root-frame localiser seen in the placer's frame through a fixed registration."""

    def __init__(self, loc: Localiser, root_T_placer_base: np.ndarray) -> None:
        self.loc = loc
        self.base_T_root = kin.invert_transform(np.asarray(root_T_placer_base, dtype=float))

    def predict(self, features: np.ndarray) -> np.ndarray:
        p = self.loc.predict(features)
        return p @ self.base_T_root[:3, :3].T + self.base_T_root[:3, 3]


# --------------------------------------------------------------------------------------------------
# one instance


def evaluate_instance(seed: int, args: argparse.Namespace, sizes: tuple[int, ...], n_test: int, renderer: str,
                      cache: Path, ablation: bool) -> dict:
    spr = max(1, int(args.samples_per_rp))
    inst = RobotInstance.sample(seed)
    reg_profile = default_registration(inst)
    n_train = max(sizes)

    def cfg(n: int, k: int) -> SamplerConfig:
        return SamplerConfig(samples=n, rps=max(1, n // spr), seed=seed * 100 + k, renderer=renderer, parallel=True)

    t0 = time.perf_counter()
    train_ds = cached_dataset(cache, f"i{seed}-train", cfg(n_train, 1), inst, reg_profile)
    test_inst = inst.regrasped(inst.grasp + 1)
    test_ds = cached_dataset(cache, f"i{seed}-test", cfg(n_test, 2), test_inst, reg_profile)
    s2_inst = inst.in_session(inst.session + 1).regrasped(inst.grasp + 2)
    s2_ds = cached_dataset(cache, f"i{seed}-session2", cfg(n_test, 3), s2_inst, reg_profile) if args.sessions \
        else None
    data_s = time.perf_counter() - t0
    truth_train, truth_test = truth_of(train_ds), truth_of(test_ds)
    truth_s2 = truth_of(s2_ds) if s2_ds is not None else None
    scaling = ScalingLimits.from_dict(train_ds.meta["scaling"])
    recipe = train.resolve_recipe(args.recipe)

    def trained(targets: np.ndarray, n: int) -> Localiser:
        (model,) = train.fit(recipe, train_ds.features[:n], targets[:n], scaling, seed=seed)
        return Localiser.from_model(model)

    res: dict = {
        "seed": seed,
        "severity": inst.severity,
        "n_train": n_train,
        "n_test": len(test_ds),
        "train_reference_points": int(train_ds.n_reference_points),
        "test_reference_points": int(test_ds.n_reference_points),
        "rejections": {"train": train_ds.meta.get("rejections"), "test": test_ds.meta.get("rejections")},
        "label_error_mm": error_stats_mm(train_ds.targets_m, truth_train),
        "dataset_seconds": data_s,
    }
    profile_reg = Registration("profile", np.asarray(reg_profile["root_T_placer_base"]), {})
    mm, deg = registration_error(profile_reg.root_T_placer_base, inst.true_placer_base())
    res["registration"] = {"profile": {"error_mm": mm, "error_deg": deg}}

    # the learned localiser on the profile-registered labels, at every size
    curve = {}
    loc = None
    for n in sizes:
        t1 = time.perf_counter()
        loc = trained(train_ds.targets_m, n)
        curve[str(n)] = {"mae_mm": mae_mm(loc.predict(test_ds.features), truth_test),
                         "train_s": time.perf_counter() - t1}
    assert loc is not None
    res["learning_curve"] = curve
    pred_test = loc.predict(test_ds.features)
    pred_s2 = loc.predict(s2_ds.features) if s2_ds is not None else None

    # the hand-marker registration: the same model seen in the placer's frame (a fixed change of
    # coordinates), the marker placed by it, the nominal arm, a rigid fit
    try:
        hm = hand_marker_registration(inst, _InPlacerFrame(loc, profile_reg.root_T_placer_base), renderer, seed)
        mm, deg = registration_error(hm.root_T_placer_base, inst.true_placer_base())
        res["registration"]["hand-marker"] = {"error_mm": mm, "error_deg": deg, "poses": hm.details["poses"],
                                              "residual_rms_mm": hm.details["residual_rms_mm"]}

        def via_marker(features: np.ndarray) -> np.ndarray:
            return hm.to_root(_InPlacerFrame(loc, profile_reg.root_T_placer_base).predict(features))
    except RegistrationError as exc:
        log.warning("instance %d: hand-marker registration failed: %s", seed, exc)
        res["registration"]["hand-marker"] = {"error": str(exc)}
        via_marker = None

    loc_preds = {"learned_profile": (pred_test, pred_s2)}
    if via_marker is not None:
        loc_preds["learned_hand_marker"] = (via_marker(test_ds.features),
                                            via_marker(s2_ds.features) if s2_ds is not None else None)
    key = "learned_profile" if args.registration == "profile" else "learned_hand_marker"
    if key not in loc_preds:
        key = "learned_profile"
    localisers: dict[str, dict] = {}
    for name, (pt, ps2) in loc_preds.items():
        localisers[name] = {"mae_mm": mae_mm(pt, truth_test)}
        if ps2 is not None:
            localisers[name]["session2_mae_mm"] = mae_mm(ps2, truth_s2)
    localisers["learned"] = {**localisers[key], "registration": key.removeprefix("learned_").replace("_", "-")}
    ctx = InstanceContext(inst, test_inst, train_ds, renderer)
    for name, factory in LOCALISERS.items():
        made = factory(ctx)
        if isinstance(made, tuple):
            localisers[name] = {"mae_mm": None, "note": made[1]}
            continue
        localisers[name] = {"mae_mm": mae_mm(made.predict(test_ds.features), truth_test)}
    res["localisers"] = localisers
    _LATER[seed] = (inst, train_ds, test_ds, s2_ds, trained, n_train)
    if ablation:
        res["ablation"] = ablate(res, inst, train_ds, test_ds, s2_ds, trained, n_train)
    log.info("instance %d: learned %s, label error %s", seed,
             {a: round(v, 2) for a, v in localisers["learned"]["mae_mm"].items()},
             {k: round(v, 2) for k, v in res["label_error_mm"].items()})
    return res


def ablate(res: dict, inst: RobotInstance, train_ds: Dataset, test_ds: Dataset, s2_ds: Dataset | None,
           trained: Callable[[np.ndarray, int], Localiser], n_train: int) -> dict:
    """The learned localiser trained again with each label error source exact, then all of them."""
    truth_train, truth_test = truth_of(train_ds), truth_of(test_ds)
    rows = {"all label errors on": {**res["localisers"]["learned_profile"], "label_error_mm": res["label_error_mm"]}}
    for off in (*((s,) for s in LABEL_SOURCES), LABEL_SOURCES):
        labels = labels_with_sources_exact(train_ds, inst, off)
        m = trained(labels, n_train)
        row = {"mae_mm": mae_mm(m.predict(test_ds.features), truth_test),
               "label_error_mm": error_stats_mm(labels, truth_train)}
        if s2_ds is not None:
            row["session2_mae_mm"] = mae_mm(m.predict(s2_ds.features), truth_of(s2_ds))
        rows["all label errors off" if len(off) > 1 else f"{off[0]} exact"] = row
    return rows


# --------------------------------------------------------------------------------------------------
# summary


def _median_axes(values: list[dict[str, float]]) -> dict[str, float]:
    return {a: float(np.median([v[a] for v in values])) for a in AXES}


def _worst_axes(values: list[dict[str, float]]) -> dict[str, float]:
    return {a: float(np.max([v[a] for v in values])) for a in AXES}


def summarise(per: list[dict]) -> dict:
    names = list(per[0]["localisers"])
    summary: dict = {}
    for name in names:
        vals = [r["localisers"][name]["mae_mm"] for r in per if r["localisers"][name].get("mae_mm") is not None]
        if not vals:
            summary[name] = {"mae_mm": None, "note": per[0]["localisers"][name].get("note", "")}
            continue
        summary[name] = {"mae_mm": _median_axes(vals), "worst_mae_mm": _worst_axes(vals)}
        s2 = [r["localisers"][name]["session2_mae_mm"] for r in per if "session2_mae_mm" in r["localisers"][name]]
        if s2 and name == "learned":
            summary["learned_session2"] = {"mae_mm": _median_axes(s2), "worst_mae_mm": _worst_axes(s2)}
    errs = [r["label_error_mm"] for r in per]
    label = {"median": float(np.median([e["median"] for e in errs])), "p95": float(np.median([e["p95"] for e in errs])),
             "max": float(np.max([e["max"] for e in errs]))}
    reg = {}
    for method in ("profile", "hand-marker"):
        ok = [r["registration"][method] for r in per if "error_mm" in r["registration"].get(method, {})]
        if ok:
            reg[method] = {"error_mm": float(np.median([o["error_mm"] for o in ok])),
                           "error_deg": float(np.median([o["error_deg"] for o in ok])),
                           "worst_error_mm": float(np.max([o["error_mm"] for o in ok])), "instances": len(ok)}
    return {"summary": summary, "label_error_mm": label, "registration": reg}


def goals(summary: dict) -> dict:
    learned = summary["learned"]["mae_mm"]
    out: dict = {"learned_le_5mm": all(learned[a] <= GOAL_MAE_MM for a in AXES)}
    cal = summary.get("geometric_calibrated", {}).get("mae_mm")
    out["le_half_calibrated"] = None if cal is None else all(
        learned[a] <= GOAL_CALIBRATED_SHARE * cal[a] for a in AXES)
    s2 = summary.get("learned_session2", {}).get("mae_mm")
    out["session2_ratio"] = None if s2 is None else {a: s2[a] / learned[a] for a in AXES}
    out["session2_le_1p5x"] = None if s2 is None else all(v <= GOAL_SESSION_RATIO
                                                           for v in out["session2_ratio"].values())
    out["met"] = all(v is not False for k, v in out.items() if k in ("learned_le_5mm", "le_half_calibrated",
                                                                      "session2_le_1p5x"))
    return out


def run(args: argparse.Namespace) -> dict:
    quick = bool(getattr(args, "quick", False))
    if args.instances:
        seeds = tuple(int(s) for s in str(args.instances).split(",") if s.strip())
    elif args.instance_seed is not None:
        seeds = (int(args.instance_seed),)
    else:
        seeds = QUICK_INSTANCES if quick else DEFAULT_INSTANCES
    if not seeds:
        raise SystemExit("bench sim: --instances needs at least one seed")
    sizes = tuple(sorted(int(s) for s in args.sizes.split(","))) if args.sizes else (
        QUICK_TRAIN_SIZES if quick else TRAIN_SIZES)
    n_test = args.test_samples or (100 if quick else 500)
    pairs = args.render_pairs or (3 if quick else 10)
    cache = args.cache or (Path(args.out) / "sim-cache")
    t_start = time.perf_counter()

    timings = measure_renderers(pairs, seeds[0])
    renderer = _resolve_renderer(args.renderer, timings)
    ablation_mode = getattr(args, "ablation", "auto")
    per = [evaluate_instance(s, args, sizes, n_test, renderer, cache, ablation_mode == "always") for s in seeds]
    result: dict = {"instances": list(seeds), "renderer": renderer, "n_train": max(sizes), "n_test": n_test,
                    "sizes": list(sizes), "registration_for_learned": args.registration, "per_instance": per}
    result.update(summarise(per))
    result["goals"] = goals(result["summary"])
    if ablation_mode == "auto" and not result["goals"]["met"]:
        log.info("a goal is missed: training again with each label error source exact")
        for r, s in zip(per, seeds, strict=True):
            r["ablation"] = ablate(r, *_LATER[s])
    _LATER.clear()
    if any("ablation" in r for r in per):
        rows = list(per[0]["ablation"])
        result["ablation"] = {
            row: {"mae_mm": _median_axes([r["ablation"][row]["mae_mm"] for r in per]),
                  "label_error_p95_mm": float(np.median([r["ablation"][row].get("label_error_mm", r["label_error_mm"])
                                                         ["p95"] for r in per])),
                  **({"session2_mae_mm": _median_axes([r["ablation"][row]["session2_mae_mm"] for r in per])}
                     if all("session2_mae_mm" in r["ablation"][row] for r in per) else {})}
            for row in rows}
    result["render_pair_ms"] = {r: t["best"]["median_ms"] for r, t in timings.items()}
    result["render_pair_cpu_ms"] = {r: t["best"]["cpu_ms"] for r, t in timings.items()}
    result["render_detail"] = timings
    result["detect_ms"] = measure_detect_ms(renderer, seeds[0])
    result["wall_seconds"] = time.perf_counter() - t_start
    _print(result)
    return json.loads(json.dumps(result, default=float))


def _fmt(m: dict[str, float] | None) -> str:
    return " ".join(f"{m[a]:7.2f}" for a in AXES) if m else f"{'-':>7s} {'-':>7s} {'-':>7s}"


def _print(result: dict) -> None:
    per = result["per_instance"]
    print(f"bench sim: {len(per)} instances {result['instances']}, renderer {result['renderer']}, "
          f"{result['n_train']} training samples, {result['n_test']} test samples per set at unseen reference "
          f"points, scored against the true block centre")
    names = [n for n in per[0]["localisers"] if n != "learned"]
    print(f"{'instance':>8s} {'sev':>4s} {'label med/p95 mm':>17s}  " + "  ".join(f"{n:>23s}" for n in
                                                                                ["learned", *names[:3]]))
    for r in per:
        le = r["label_error_mm"]
        cells = [_fmt(r["localisers"][n].get("mae_mm")) for n in ["learned", *names[:3]]]
        print(f"{r['seed']:8d} {r['severity']:4.2f} {le['median']:8.2f}/{le['p95']:<8.2f}  " + "  ".join(cells))
    print(f"{'localiser (MAE mm, x y z)':34s} {'median over instances':>23s}   {'worst instance':>23s}")
    s = result["summary"]
    for name, v in s.items():
        if v.get("mae_mm") is None:
            print(f"{name:34s} {'not measured':>23s}   ({v.get('note', '')})")
        else:
            print(f"{name:34s} {_fmt(v['mae_mm'])}   {_fmt(v['worst_mae_mm'])}")
    le = result["label_error_mm"]
    print(f"label error vs truth (training labels): median {le['median']:.2f} mm, p95 {le['p95']:.2f} mm "
          f"(medians over instances), max {le['max']:.2f} mm")
    for method, v in result["registration"].items():
        print(f"registration {method:12s}: {v['error_mm']:.2f} mm, {v['error_deg']:.2f} deg (median over "
              f"{v['instances']} instances; worst {v['worst_error_mm']:.2f} mm)")
    g = result["goals"]

    def verdict(v) -> str:
        return "not measured" if v is None else ("met" if v else "NOT met")

    print(f"goal learned <= {GOAL_MAE_MM:g} mm per axis (median over instances): {verdict(g['learned_le_5mm'])}")
    print(f"goal learned <= {GOAL_CALIBRATED_SHARE:g}x geometric_calibrated: {verdict(g['le_half_calibrated'])}")
    ratio = " ".join(f"{a} {v:.2f}" for a, v in (g["session2_ratio"] or {}).items())
    print(f"goal session 2 <= {GOAL_SESSION_RATIO:g}x session 1: {verdict(g['session2_le_1p5x'])} ({ratio})")
    if "ablation" in result:
        print("error sources (learned, median over instances; each row takes that label source exact):")
        print(f"{'labels':28s} {'p95 label mm':>12s}  {'MAE x y z mm (session 1)':>23s}  {'session 2':>23s}")
        for row, v in result["ablation"].items():
            print(f"{row:28s} {v['label_error_p95_mm']:12.2f}  {_fmt(v['mae_mm'])}  {_fmt(v.get('session2_mae_mm'))}")
    for r, ms in result["render_pair_ms"].items():
        b = result["render_detail"][r]["best"]
        print(f"render pair {r:5s}: {ms:6.1f} ms median (parallel={b['parallel']}, cpu {b['cpu_ms']:.1f} ms), "
              f"goal <= {GOAL_RENDER_MS[r]:g} ms")
    print(f"detector: {result['detect_ms']['median_ms']:.2f} ms per 640x480 image (median)")


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    s = result["summary"]
    learned = s["learned"]["mae_mm"]
    cal = s.get("geometric_calibrated", {}).get("mae_mm")
    rows: list[tuple[str, object, object, str]] = [
        (f"sim learned MAE {a} mm (median of {len(result['instances'])} robots) vs calibrated", learned[a],
         cal[a] if cal else None, f"<= {GOAL_MAE_MM:g} mm, <= {GOAL_CALIBRATED_SHARE:g}x calibrated") for a in AXES]
    s2 = s.get("learned_session2", {}).get("mae_mm")
    if s2:
        rows += [(f"sim learned session-2 MAE {a} mm vs session 1", s2[a], learned[a],
                  f"<= {GOAL_SESSION_RATIO:g}x session 1") for a in AXES]
    nominal = s.get("geometric_nominal", {}).get("mae_mm")
    if nominal:
        rows += [(f"sim nominal triangulation MAE {a} mm vs learned", nominal[a], learned[a], "reported")
                 for a in AXES]
    rows.append(("sim label error vs truth p95 mm", result["label_error_mm"]["p95"], None, "reported"))
    rows += [(f"sim render pair {r} ms", ms, None, f"<= {GOAL_RENDER_MS[r]:g} ms")
             for r, ms in result["render_pair_ms"].items()]
    rows.append(("sim red-block detection ms per image", result["detect_ms"]["median_ms"], None, "a few ms"))
    return rows
