"""``bench peers``: learning against the strongest classical peer, model identification from the same samples.

Sim: learning curves over K training samples at held-out reference points, for several robot
instances (median over instances): the learned best recipe, ``geometric-identified`` (the model fitted
by ``identify``), the hybrid (identified + learned residual, chosen by reference-point-fold CV inside
the training data), ``geometric-nominal``, ``geometric-calibrated`` where this tree has it, and the
oracle (true model). The authors' data: both splits, and 10/25/50/100 % of the training reference
points on the rp split, for learned, paper, identified, hybrid. The reprojection residual left after
identification in sim and on the real robot side by side, with its patterns (against image position,
joint angles and head motion before the sample). The recommended method at each K is the hybrid's
own CV choice (never the test data's).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from calibrationless import train
from calibrationless.dataset import Dataset, load_dataset, make_split
from calibrationless.features import AXES, JOINT_NAMES, ScalingLimits, feature_vector, preset
from calibrationless.geometry import GeometricLocaliser
from calibrationless.identify import IdentifiedLocaliser, IdentifyConfig, calibration_from, identify
from calibrationless.identify.fit import joints_from_features, pixels_from_features, residual_stats
from calibrationless.identify.hybrid import HybridConfig, fit_hybrid
from calibrationless.identify.model import RobotModel, eye_poses_batch, parameter_specs
from calibrationless.identify.patterns import format_patterns, residual_patterns
from drivers import description as kin
from sim_devices.instance import RobotInstance
from tools.sampling import (
    PoseSampler,
    PoseSpec,
    SamplerConfig,
    draw_reference_points,
    quantise_encoders,
    sim_scaling,
)

NAME = "peers"
HELP = "learning vs model identification from the same reference points, a hybrid, learning curves side by side"

log = logging.getLogger(__name__)

SIZES = (25, 50, 100, 250, 1000, 4000)
QUICK_SIZES = (25, 250)
REAL_FRACTIONS = (10, 25, 50, 100)
QUICK_REAL_FRACTIONS = (25, 100)
INSTANCE_SEED0 = 7000
GOAL_HYBRID_MARGIN_MM = 0.3
GOAL_RESIDUAL_FACTOR = 2.0
GOAL_RECOMMENDED_RATIO = 1.1
GOAL_REAL_RP_MM = 20.0
BLOCK_SIZE_M = 0.04
DETECTION_NOISE_PX = 0.5  # projected source: centroid noise of a detection


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", type=str, default=None, help="training sizes K (default 25,50,100,250,1000,4000)")
    parser.add_argument("--instances", type=int, default=None, help="robot instances (default 5; quick 3)")
    parser.add_argument("--test-samples", type=int, default=None, help="test samples per instance (default 500)")
    parser.add_argument("--source", choices=("rendered", "projected"), default=None,
                        help="sim data: rendered by the direct sampler (cached) or the true model's projection of "
                        "the block centre (no renderer); default rendered, quick projected")
    parser.add_argument("--renderer", choices=("tiny", "egl"), default="egl")
    parser.add_argument("--cache", type=Path, default=None, help="rendered dataset cache (default OUT/peers-cache)")
    parser.add_argument("--real", type=Path, default=None, help="the authors' CSV (default: the shared copy)")
    parser.add_argument("--no-real", action="store_true", help="skip the authors' data")
    parser.add_argument("--real-seeds", type=str, default=None, help="split seeds on the authors' data (0,1,2)")
    parser.add_argument("--learned-epochs", type=int, default=None, help="steps of the learned recipe")
    parser.add_argument("--learned-members", type=int, default=None, help="ensemble members of the learned recipe")
    parser.add_argument("--paper-epochs", type=int, default=None, help="epochs of the paper recipe")
    parser.add_argument("--folds", type=int, default=None, help="folds of the hybrid's choice (3; quick 2)")
    parser.add_argument("--residual-epochs", type=int, default=None,
                        help="steps of the hybrid's residual net (default 1500; quick 150)")
    parser.add_argument("--no-plot", action="store_true")


# --------------------------------------------------------------------------------------------------
# sim data


def projected_dataset(instance: RobotInstance, n: int, rps: int, seed: int) -> Dataset:
    """Samples without the renderer: the sampler's reference points, poses and encoders, the block
    centre projected through the instance's TRUE kinematics and cameras, box from the block's size,
    detection noise on the centre. Rows whose box leaves either image are redrawn."""
    rng = np.random.default_rng(seed)
    cfg = SamplerConfig(samples=n, rps=rps, seed=seed)
    lo, hi = cfg.workspace(instance.layout)
    pts = draw_reference_points(rps, lo, hi, rng, instance, "coverage")
    poses = PoseSampler(PoseSpec(), rng)
    geom = instance.true_humanoid_geometry()
    cams = instance.true_cameras()
    per_rp = [n // rps + (1 if i < n % rps else 0) for i in range(rps)]
    rows, targets, rp_ids = [], [], []
    for r, (p, want) in enumerate(zip(pts, per_rp, strict=True)):
        got = 0
        tries = 0
        while got < want and tries < 50 * want:
            tries += 1
            pose = poses.sample(p)
            j = {k: np.array([v]) for k, v in pose.items() if k in kin.HUMANOID_JOINT_NAMES}
            boxes = []
            for eye in ("left", "right"):
                t = eye_poses_batch(geom, j, eye)[0]
                pe = t[:3, :3].T @ (p - t[:3, 3])
                uv = cams[eye].project(pe[None])[0] + rng.normal(0, DETECTION_NOISE_PX, 2)
                size = cams[eye].fx_px * BLOCK_SIZE_M / max(pe[2], 1e-3)
                x0, y0 = uv[0] - size / 2, uv[1] - size / 2
                if not (pe[2] > 0.05 and x0 > 1 and y0 > 1 and x0 + size < 639 and y0 + size < 479):
                    break
                boxes.append((float(uv[0]), float(uv[1]), float(x0), float(y0), float(size), float(size)))
            if len(boxes) < 2:
                continue
            enc = quantise_encoders({k: pose[k] for k in JOINT_NAMES}, rng, 1.0)
            rows.append(feature_vector(boxes[0], boxes[1], enc))
            targets.append(p)
            rp_ids.append(r)
            got += 1
    f = np.asarray(rows)
    m = len(f)
    return Dataset(features=f, targets_m=np.asarray(targets), rp_id=np.asarray(rp_ids), sample_id=np.arange(m),
                   t_s=np.full(m, np.nan), reachable=np.full(m, np.nan),
                   meta={"frame": "root", "scaling": sim_scaling(lo, hi).to_dict(), "source": "projected"})


def sim_datasets(args, i: int, n_train: int, n_test: int, source: str) -> tuple[Dataset, Dataset, RobotInstance]:
    inst = RobotInstance.sample(INSTANCE_SEED0 + i)
    s = (INSTANCE_SEED0 + i) * 10
    if source == "projected":
        return (projected_dataset(inst, n_train, max(1, n_train // 10), s + 1),
                projected_dataset(inst, n_test, max(1, n_test // 5), s + 2), inst)
    from tools.benchmarks.sim import cached_dataset

    cache = args.cache or (Path(args.out) / "peers-cache")
    out = []
    for role, n, spr, k in (("train", n_train, 10, 1), ("test", n_test, 5, 2)):
        cfg = SamplerConfig(samples=n, rps=max(1, n // spr), seed=s + k, renderer=args.renderer, parallel=False)
        out.append(cached_dataset(cache, f"{role}-i{i}", cfg, inst))
    return out[0], out[1], inst


# --------------------------------------------------------------------------------------------------
# methods


def mae_mm(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    err = np.abs(pred - truth) * 1000.0
    return {a: float(np.nanmean(err[:, i])) for i, a in enumerate(AXES)}


def _mean(m: dict[str, float]) -> float:
    return float(np.mean([m[a] for a in AXES]))


def learned_recipe(args, quick: bool) -> train.Recipe:
    rec = train.resolve_recipe("best")
    members = args.learned_members or (2 if quick else rec.ensemble)
    epochs = args.learned_epochs or (400 if quick else rec.epochs)
    if (members, epochs) != (rec.ensemble, rec.epochs):
        rec = dataclasses.replace(rec, name=f"{rec.name}[{members}x{epochs}]", ensemble=members, epochs=epochs)
    return rec


def optional_methods() -> dict[str, Callable]:
    """Geometric baselines this tree may have besides nominal and identified (found by name)."""
    out: dict[str, Callable] = {}
    calibrated = getattr(GeometricLocaliser, "calibrated", None)
    if callable(calibrated):
        out["geometric-calibrated"] = calibrated
    return out


def run_methods(train_ds: Dataset, test_ds: Dataset, frame: str, scaling: ScalingLimits, recipe: train.Recipe,
                hybrid_cfg: HybridConfig, seed: int, extra: dict[str, Callable] | None = None,
                paper_epochs: int | None = None, want_paper: bool = False) -> dict:
    """Every method fitted on ``train_ds`` and scored on ``test_ds``; with the identification."""
    f, t = train_ds.features, train_ds.targets_m
    out: dict = {"mae_mm": {}}

    def learned_fit(ff: np.ndarray, tt: np.ndarray):
        return train.fit(recipe, ff, tt, scaling, seed=seed)[0]

    t0 = time.perf_counter()
    learned = learned_fit(f, t)
    out["mae_mm"]["learned"] = mae_mm(train.predict(learned, test_ds.features)[0], test_ds.targets_m)
    ident = identify(f, t, frame, IdentifyConfig())
    loc = IdentifiedLocaliser(calibration_from(ident))
    out["mae_mm"]["identified"] = mae_mm(loc.predict(test_ds.features), test_ds.targets_m)
    hyb = fit_hybrid(f, t, train_ds.rp_id, frame, scaling, dataclasses.replace(hybrid_cfg, seed=seed),
                     learned_fit=learned_fit, learned_full=learned, ident_full=ident)
    out["mae_mm"]["hybrid"] = mae_mm(hyb.predict(test_ds.features), test_ds.targets_m)
    out["hybrid_choice"] = hyb.choice
    out["hybrid_cv_mae_mm"] = hyb.cv_mae_mm
    if want_paper:
        paper = train.fit("paper", f, t, scaling, seed=seed, epochs=paper_epochs)[0]
        out["mae_mm"]["paper"] = mae_mm(train.predict(paper, test_ds.features)[0], test_ds.targets_m)
    if frame == "root":
        out["mae_mm"]["geometric-nominal"] = mae_mm(GeometricLocaliser.nominal().predict(test_ds.features),
                                                    test_ds.targets_m)
    for name, build in (extra or {}).items():
        try:
            out["mae_mm"][name] = mae_mm(build(train_ds).predict(test_ds.features), test_ds.targets_m)
        except Exception as exc:  # an optional baseline that cannot run here is reported, not fatal
            log.warning("%s: %s", name, exc)
    # reprojection residual of the identified model on the test samples (their targets known)
    model = RobotModel(parameter_specs(target_known=frame == "root"), root_T_target0=ident.root_T_target0)
    x = np.array([ident.values[n] for n in model.names])
    test_res = model.project(x, joints_from_features(test_ds.features), test_ds.targets_m) - pixels_from_features(
        test_ds.features)
    out["identification"] = ident
    out["reprojection_px"] = {"train": ident.residual_stats(), "test": residual_stats(test_res)}
    out["seconds"] = time.perf_counter() - t0
    return out


RECOMMEND = {"identified": "identified", "identified+residual": "hybrid", "mean": "hybrid", "learned": "learned"}


# --------------------------------------------------------------------------------------------------
# residual patterns (what identification cannot explain)


# --------------------------------------------------------------------------------------------------
# the benchmark


def _median_over(runs: list[dict], method: str) -> dict[str, float]:
    vals = [r["mae_mm"][method] for r in runs if method in r["mae_mm"]]
    return {a: float(np.median([v[a] for v in vals])) for a in AXES}


def _real_path(args) -> Path | None:
    import os

    for p in (args.real, os.environ.get("ICUB_KATANA_CSV"), "../shared/datasets/icub-katana-2012/thingtolearn.csv",
              "/work/shared/datasets/icub-katana-2012/thingtolearn.csv"):
        if p and Path(p).is_file():
            return Path(p)
    return None


def _params_table(ident) -> dict:
    return {n: {"value": ident.values[n], "std_error": ident.std_errors[n], "nominal": ident.nominal[n]}
            for n in ident.free}


def run(args: argparse.Namespace) -> dict:
    quick = bool(getattr(args, "quick", False))
    sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else (QUICK_SIZES if quick else SIZES)
    n_inst = args.instances or (3 if quick else 5)
    n_test = args.test_samples or (200 if quick else 500)
    source = args.source or ("projected" if quick else "rendered")
    recipe = learned_recipe(args, quick)
    paper_epochs = args.paper_epochs or (300 if quick else None)
    real_seeds = [int(s) for s in (args.real_seeds or ("0" if quick else "0,1,2")).split(",")]
    fractions = QUICK_REAL_FRACTIONS if quick else REAL_FRACTIONS
    extra = optional_methods()
    hcfg = HybridConfig(folds=args.folds or (2 if quick else 3),
                        residual_epochs=args.residual_epochs or (150 if quick else None))
    t_start = time.perf_counter()
    result: dict = {"quick": quick, "source": source, "recipe": recipe.name, "sizes": list(sizes),
                    "instances": n_inst, "optional_methods": sorted(extra), "sim": {"curve": {}}}

    # sim ------------------------------------------------------------------------------------------
    per_k: dict[int, list[dict]] = {k: [] for k in sizes}
    sim_patterns, sim_idents = [], []
    for i in range(n_inst):
        train_ds, test_ds, inst = sim_datasets(args, i, max(sizes), n_test, source)
        scaling = ScalingLimits.from_dict(train_ds.meta["scaling"])
        cams = inst.true_cameras()
        oracle = GeometricLocaliser(inst.true_humanoid_geometry(), cams["left"], cams["right"], name="oracle")
        oracle_mae = mae_mm(oracle.predict(test_ds.features), test_ds.targets_m)
        for k in sizes:
            sub = train_ds.subset(np.arange(min(k, len(train_ds))))
            r = run_methods(sub, test_ds, "root", scaling, recipe, hcfg, seed=i,
                            extra={n: (lambda ds, b=b, inst=inst: b(inst)) for n, b in extra.items()})
            r["mae_mm"]["oracle"] = oracle_mae
            per_k[k].append(r)
            log.info("instance %d, K=%d: %s (hybrid chose %s)", i, k,
                     {m: round(_mean(v), 2) for m, v in r["mae_mm"].items()}, r["hybrid_choice"])
        big = per_k[max(sizes)][-1]
        ident = big["identification"]
        sim_idents.append(ident)
        sim_patterns.append(residual_patterns(train_ds.subset(np.arange(ident.n_samples)), ident))
    methods = list(dict.fromkeys(m for runs in per_k.values() for r in runs for m in r["mae_mm"]))
    for k, runs in per_k.items():
        entry = {m: {"mae_mm": _median_over(runs, m)} for m in methods}
        recs = [RECOMMEND[r["hybrid_choice"]] for r in runs]
        rec = max(set(recs), key=recs.count)
        entry["recommended"] = rec
        entry["hybrid_choices"] = [r["hybrid_choice"] for r in runs]
        result["sim"]["curve"][str(k)] = entry
    all_res = np.concatenate([d.residual_px for d in sim_idents])
    result["sim"]["residual_px"] = residual_stats(all_res)
    result["sim"]["residual_patterns"] = _merge_patterns(sim_patterns)

    # real -----------------------------------------------------------------------------------------
    path = None if args.no_real else _real_path(args)
    result["real"] = {"available": path is not None}
    real_ident = None
    if path is not None:
        ds = load_dataset(path)
        scaling = preset("authors")
        frame = "katana"
        for split in ("rp", "random"):
            runs = []
            for s in real_seeds:
                sp = make_split(split, ds.rp_id if split == "rp" else len(ds), s)
                r = run_methods(ds.subset(sp.train), ds.subset(sp.test), frame, scaling, recipe, hcfg, seed=s,
                                paper_epochs=paper_epochs, want_paper=True)
                runs.append(r)
                if split == "rp" and real_ident is None:
                    real_ident = r
            result["real"][split] = {m: {"mae_mm": _median_over(runs, m)} for m in runs[0]["mae_mm"]}
            result["real"][split]["hybrid_choices"] = [r["hybrid_choice"] for r in runs]
            result["real"][split]["reprojection_px"] = runs[0]["reprojection_px"]
        # fraction of the training reference points (rp split, first seed)
        sp = make_split("rp", ds.rp_id, real_seeds[0])
        train_rps = np.unique(ds.rp_id[sp.train])
        order = np.random.default_rng(real_seeds[0]).permutation(train_rps)
        result["real"]["rp_fraction"] = {}
        for pct in fractions:
            if pct == 100:
                r = real_ident
            else:
                keep = order[: max(2, int(round(pct / 100 * train_rps.size)))]
                idx = sp.train[np.isin(ds.rp_id[sp.train], keep)]
                r = run_methods(ds.subset(idx), ds.subset(sp.test), frame, scaling, recipe, hcfg,
                                seed=real_seeds[0], paper_epochs=paper_epochs, want_paper=True)
            result["real"]["rp_fraction"][str(pct)] = {m: {"mae_mm": v} for m, v in r["mae_mm"].items()}
            result["real"]["rp_fraction"][str(pct)]["hybrid_choice"] = r["hybrid_choice"]
        ident = real_ident["identification"]
        result["real"]["residual_px"] = ident.residual_stats()
        train_real = ds.subset(sp.train)
        result["real"]["residual_patterns"] = residual_patterns(train_real, ident)
    result["identified"] = {
        "params": {"sim": [_params_table(d) for d in sim_idents],
                   "real": _params_table(real_ident["identification"]) if real_ident else None},
        "reprojection_px": {"sim": per_k[max(sizes)][0]["reprojection_px"],
                            "real": real_ident["reprojection_px"] if real_ident else None},
        "strongest_correlations": {"real": real_ident["identification"].strongest_correlations() if real_ident
                                   else []},
    }
    result["goals"] = _goals(result)
    result["wall_seconds"] = time.perf_counter() - t_start
    _print(result, methods)
    if not args.no_plot:
        result["plot"] = _plot(result, methods, Path(args.out))
    return result


def _merge_patterns(pats: list[dict]) -> dict:
    """The median over instances of every figure of ``residual_patterns``."""
    keys = set().union(*(p["spearman"] for p in pats)) if pats else set()
    out: dict = {"spearman": {k: float(np.nanmedian([p["spearman"].get(k, np.nan) for p in pats]))
                              for k in sorted(keys)}}
    for k in pats[0] if pats else ():
        vals = [p[k] for p in pats if k != "spearman" and np.isfinite(p[k])]
        if k != "spearman":
            out[k] = float(np.median(vals)) if vals else float("nan")
    return out


def _goals(result: dict) -> dict:
    g: dict = {"hybrid_margin_ok": {}, "recommended_ratio": {}}
    for k, e in result["sim"]["curve"].items():
        better = min(_mean(e["learned"]["mae_mm"]), _mean(e["identified"]["mae_mm"]))
        g["hybrid_margin_ok"][f"sim.{k}"] = _mean(e["hybrid"]["mae_mm"]) <= better + GOAL_HYBRID_MARGIN_MM
        best = min(_mean(e[m]["mae_mm"]) for m in e if isinstance(e[m], dict) and "mae_mm" in e[m] and m != "oracle")
        g["recommended_ratio"][k] = _mean(e[e["recommended"]]["mae_mm"]) / best
    real = result.get("real", {})
    for split in ("rp", "random"):
        if split in real:
            e = real[split]
            better = min(_mean(e["learned"]["mae_mm"]), _mean(e["identified"]["mae_mm"]))
            g["hybrid_margin_ok"][f"real.{split}"] = _mean(e["hybrid"]["mae_mm"]) <= better + GOAL_HYBRID_MARGIN_MM
    if "residual_px" in real:
        sim_median = result["sim"]["residual_px"]["median"]
        g["residual_median_ratio_real_over_sim"] = real["residual_px"]["median"] / sim_median
        g["residuals_within_2x"] = 1 / GOAL_RESIDUAL_FACTOR <= g["residual_median_ratio_real_over_sim"] <= (
            GOAL_RESIDUAL_FACTOR)
    if "rp" in real:
        best = min((m for m in real["rp"] if isinstance(real["rp"][m], dict) and "mae_mm" in real["rp"][m]),
                   key=lambda m: max(real["rp"][m]["mae_mm"].values()))
        g["real_rp_best"] = best
        g["real_rp_best_le_20mm"] = max(real["rp"][best]["mae_mm"].values()) <= GOAL_REAL_RP_MM
    return g


def _fmt(m: dict[str, float]) -> str:
    return " ".join(f"{m[a]:7.1f}" for a in AXES)


def _print(result: dict, methods: list[str]) -> None:
    print(f"bench peers: sim {result['source']} data, {result['instances']} robot instances (median), learned = "
          f"{result['recipe']}; MAE mm x y z on held-out reference points")
    print(f"{'K':>5s} {'method':22s} {'x':>7s} {'y':>7s} {'z':>7s}   recommended (hybrid's CV choice per instance)")
    for k, e in result["sim"]["curve"].items():
        for m in methods:
            if m in e:
                mark = f"   <- {e['recommended']} {e['hybrid_choices']}" if m == e["recommended"] else ""
                print(f"{k:>5s} {m:22s} {_fmt(e[m]['mae_mm'])}{mark}")
    real = result["real"]
    if real.get("available"):
        print("authors' data (targets in the Katana frame; MAE mm x y z, median over split seeds):")
        for split in ("rp", "random"):
            for m, v in real[split].items():
                if isinstance(v, dict) and "mae_mm" in v:
                    print(f"  {split:6s} {m:22s} {_fmt(v['mae_mm'])}")
            print(f"  {split:6s} hybrid chose {real[split]['hybrid_choices']}")
        for pct, e in real["rp_fraction"].items():
            for m, v in e.items():
                if isinstance(v, dict):
                    print(f"  rp {pct:>3s}% {m:22s} {_fmt(v['mae_mm'])}")
    else:
        print("authors' data: not found (skipped)")
    s = result["sim"]["residual_px"]
    line = f"reprojection residual after identification: sim median {s['median']:.2f} px, p95 {s['p95']:.2f} px"
    if "residual_px" in real:
        r = real["residual_px"]
        line += f"; real median {r['median']:.2f} px, p95 {r['p95']:.2f} px"
    print(line)
    for name, pats in (("sim", result["sim"]["residual_patterns"]), ("real", real.get("residual_patterns"))):
        if not pats:
            continue
        for line in format_patterns(pats):
            print(f"  {name}: {line}")
    g = result["goals"]
    print("goals: hybrid <= better of learned, identified + 0.3 mm: "
          + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in g["hybrid_margin_ok"].items()))
    print("  recommended / best (<= 1.1): " + ", ".join(f"K={k} {v:.2f}" for k, v in g["recommended_ratio"].items()))
    if "residual_median_ratio_real_over_sim" in g:
        print(f"  real / sim residual median {g['residual_median_ratio_real_over_sim']:.1f} (goal within 2x: "
              f"{'met' if g['residuals_within_2x'] else 'NOT met'})")
    if "real_rp_best" in g:
        print(f"  authors' rp split best method {g['real_rp_best']}: worst axis <= 20 mm "
              f"{'met' if g['real_rp_best_le_20mm'] else 'NOT met'}")
    print(f"wall time {result['wall_seconds']:.0f} s")


def _plot(result: dict, methods: list[str], out: Path) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib not installed: no plot")
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ks = [int(k) for k in result["sim"]["curve"]]
    for m in methods:
        ys = [_mean(result["sim"]["curve"][str(k)][m]["mae_mm"]) for k in ks if m in result["sim"]["curve"][str(k)]]
        if len(ys) == len(ks):
            axes[0].plot(ks, ys, marker="o", label=m)
    axes[0].set(xscale="log", yscale="log", xlabel="training samples K", ylabel="MAE mm (mean of axes)",
                title=f"sim ({result['source']}), median of {result['instances']} instances")
    axes[0].legend(fontsize=8)
    real = result["real"]
    if real.get("available"):
        pcts = [int(p) for p in real["rp_fraction"]]
        for m in ("learned", "paper", "identified", "hybrid"):
            axes[1].plot(pcts, [_mean(real["rp_fraction"][str(p)][m]["mae_mm"]) for p in pcts], marker="o", label=m)
        axes[1].set(xlabel="% of training reference points", ylabel="MAE mm (mean of axes)",
                    title="authors' data, rp split")
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "peers.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"plot: {path}")
    return str(path)


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    rows = []
    for k, e in result["sim"]["curve"].items():
        better = min(_mean(e["learned"]["mae_mm"]), _mean(e["identified"]["mae_mm"]))
        rows.append((f"peers sim K={k} hybrid MAE mm vs better part", _mean(e["hybrid"]["mae_mm"]), better,
                     f"<= {better + GOAL_HYBRID_MARGIN_MM:.2f}"))
    real = result.get("real", {})
    if "residual_px" in real:
        rows.append(("peers residual median px real vs sim", real["residual_px"]["median"],
                     result["sim"]["residual_px"]["median"], f"<= {GOAL_RESIDUAL_FACTOR:g}x"))
    return rows
