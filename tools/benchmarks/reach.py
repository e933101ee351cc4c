"""``bench reach``: reaching for the block with the learned localiser, the triangulation and the oracle.

More in ``docs/modules.md`` (section ``tools.benchmarks.reach``).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from tools.cli_options import add_instance_seed_argument

NAME = "reach"
HELP = "reach success (10 mm), final error, contacts, tick time; learned vs triangulation vs oracle"

log = logging.getLogger("bench.reach")

KINDS = ("learned", "geometric-nominal", "geometric-oracle")
LOOK_MODES = ("sigma", "off")
#: the learned localiser's trials without looking again are reported under this name
LOOK_OFF_KIND = "learned-look-off"
#: also available with --localisers (calibrated once per instance by calibrate-cameras' procedure, cached)
EXTRA_KINDS = ("geometric-calibrated",)

#: The part of the block workspace where reaches end (root frame, m): the reachable placements
#: (x -0.45..-0.33 for the left arm) and the hand's marker, 5-6 cm nearer the body than the block.
NEAR_BOX_M = ((-0.46, -0.30, -0.03), (-0.26, 0.10, 0.22))
GOALS = {
    "success_rate_10mm": ">= 0.95 (learned, reachable trials)",
    "tick_ms": "<= 2",
    "true_contacts": "0",
    "teleports": "0",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=None, help="reachable placements per localiser (default 50; "
                        "--quick 4)")
    add_instance_seed_argument(parser, 0, "robot instance, and the placements drawn on it (default 0)",
                               old=("--seed",))
    parser.add_argument("--samples", type=int, default=None, help="training samples (default 2000; --quick 500, "
                        "trained for fewer epochs)")
    parser.add_argument("--near-samples", type=int, default=None, help="extra training samples where reaches end "
                        "(default 1500; --quick 0)")
    parser.add_argument("--moving-trials", type=int, default=None, help="reaches for a moving block, learned "
                        "localiser (default 10; --quick 1)")
    parser.add_argument("--unreachable-trials", type=int, default=None, help="placements out of the true arm's "
                        "reach, learned localiser (default 5; --quick 1)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--vision-period", type=float, default=0.15, help="s between stereo pairs near the block")
    parser.add_argument("--hand-correction", action=argparse.BooleanOptionalAction, default=True,
                        help="correct the arm model's error with the marker on the hand (default on)")
    parser.add_argument("--localisers", default=",".join(KINDS),
                        help="comma-separated subset of " + ", ".join(KINDS + EXTRA_KINDS))
    parser.add_argument("--grasp-tolerance-mm", type=float, default=None,
                        help="the 95 %% radius a target may have for the reach to commit (default: the reach "
                             "configuration's, 10 mm)")
    parser.add_argument("--look-again", default=",".join(LOOK_MODES),
                        help="comma-separated modes the learned localiser's reaches run in, each on the same "
                             "placements: sigma (look again from another head pose while the calibrated 95 %% radius "
                             "exceeds the grasp tolerance), off (commit on a steady estimate); default sigma,off")


# --------------------------------------------------------------------------------------------------
# the learned localiser and the reachability classifiers (cached)


def _dataset(cache: Path, seed: int, samples: int, near: bool = False) -> Path:
    from sim_devices.instance import RobotInstance
    from tools.sampling import SamplerConfig, run_sampler

    folder = cache / f"dataset-i{seed}-n{samples}{'-near' if near else ''}"
    if (folder / "samples.csv").is_file() and (folder / "meta.json").is_file():
        meta = json.loads((folder / "meta.json").read_text())
        if meta.get("samples") == samples:
            return folder
    if folder.exists():
        import shutil

        shutil.rmtree(folder)
    log.info("rendering %d training samples on robot instance %d (cached in %s)", samples, seed, folder)
    box = {"workspace_min_m": NEAR_BOX_M[0], "workspace_max_m": NEAR_BOX_M[1]} if near else {}
    cfg = SamplerConfig(samples=samples, rps=max(1, samples // 10), seed=seed + (2 if near else 1), renderer="auto",
                        **box)
    run_sampler(cfg, RobotInstance.sample(seed), folder, progress=False)
    return folder


def _model(
    cache: Path, data: Path, seed: int, epochs: int | None = None, near: Path | None = None, folds: int = 5
) -> tuple[Path, dict]:
    """The best recipe on ``data`` (and the ``near`` samples, if any), its scaling from ``data``; its sigma
    calibrated by ``folds``-fold cross-validation over the training reference points (as train-localiser does)."""
    from calibrationless.dataset import load_dataset
    from calibrationless.dataset.identity import robot_identity
    from calibrationless.dataset.scaling import choose_scaling
    from calibrationless.modelfile import save_localiser
    from calibrationless.train import BEST, fit
    from calibrationless.uncertainty import TrainingFolds, calibrate_cv

    extra = "" if near is None else f"+{near.name.rsplit('-', 1)[0].rsplit('-', 1)[-1]}near"
    path = cache / f"{data.name}{extra}-{BEST}{'' if epochs is None else f'-e{epochs}'}-cal{folds}.model.json"
    info_path = path.with_suffix(".info.json")
    if path.is_file() and info_path.is_file():
        return path, json.loads(info_path.read_text())
    ds = load_dataset(data, "folder")
    scaling = choose_scaling(ds, None)
    x, y, rp = ds.features, ds.targets_m, np.asarray(ds.rp_id)
    n_near = 0
    if near is not None:
        dn = load_dataset(near, "folder")
        x, y = np.concatenate([x, dn.features]), np.concatenate([y, dn.targets_m])
        rp = np.concatenate([rp, np.asarray(dn.rp_id) + int(rp.max()) + 1])  # the near RPs are others
        n_near = len(dn)
    t0 = time.perf_counter()
    (model,) = fit("best", x, y, scaling, seed=seed, epochs=epochs)
    train_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cal = calibrate_cv(model, "best", TrainingFolds(x, y, rp, scaling, seed, folds), epochs=epochs)
    cal_s = time.perf_counter() - t0
    model.meta = {**model.meta, "scaling_name": scaling.name, "frame": ds.meta.get("frame", ""),
                  "robot": robot_identity(ds)}
    save_localiser(path, model)
    info = {"recipe": BEST, "n_train": len(ds) + n_near, "n_near": n_near, "train_s": train_s,
            "calibration_s": cal_s, "calibration_folds": folds, "calibration": cal.fitted_on,
            "dataset": str(data), "near_dataset": None if near is None else str(near),
            "epochs": model.recipe.get("epochs")}
    info_path.write_text(json.dumps(info, indent=2))
    return path, info


def recall_threshold(prob: np.ndarray, labels: np.ndarray, recall: float = 0.995) -> float:
    """The classifier's threshold that keeps ``recall`` of the reachable training samples: a missed
    reachable object is a reach not made, while an unreachable one let through is still refused
    by the controller's own check of the nominal arm."""
    pos = np.sort(prob[labels >= 0.5])
    if pos.size == 0:
        return 0.5
    t = float(pos[int(np.floor((1.0 - recall) * pos.size))])
    return float(np.clip(t, 0.02, 0.5))


def _reachability(cache: Path, data: Path, seed: int, epochs: int) -> tuple[Path, dict]:
    """The paper's classifier on two labellings: "closer than 60 cm" and the true arm's reach."""
    from calibrationless.dataset import load_dataset, make_split
    from calibrationless.dataset.scaling import choose_scaling
    from calibrationless.reachability import (
        DistanceLabeller,
        Reachability,
        classification_metrics,
        combine,
        save_reachability,
        train_reachability,
    )
    from controller.reach_session import REACH_TORSO_DEG
    from drivers import description as kin
    from sim_devices.instance import RobotInstance
    from tools.scoring import TrueReach

    path = cache / f"{data.name}-reach-true.json"
    info_path = cache / f"{data.name}-reach-metrics.json"
    if path.is_file() and info_path.is_file():
        return path, json.loads(info_path.read_text())
    ds = load_dataset(data, "folder")
    scaling = choose_scaling(ds, None)
    base = dict(kin.HUMANOID_HOME_DEG)
    base.update(REACH_TORSO_DEG)
    oracle = TrueReach(RobotInstance.sample(seed), base)
    t0 = time.perf_counter()
    try:
        rps = {}
        for rp in np.unique(ds.rp_id):
            p = ds.targets_m[np.flatnonzero(ds.rp_id == rp)[0]]
            rps[int(rp)] = bool(oracle(p))
    finally:
        oracle.close()
    label_s = time.perf_counter() - t0
    true = np.array([1.0 if rps[int(r)] else 0.0 for r in ds.rp_id])
    paper_lab = DistanceLabeller((0.0, 0.0, 0.0), 0.60)
    paper = paper_lab.labels_for_targets(ds.targets_m)
    split = make_split("rp", ds.rp_id, seed)
    tr, te = np.asarray(split.train), np.asarray(split.test)
    out: dict = {"n_train": int(tr.size), "n_test": int(te.size), "true_positive_rate": float(true.mean()),
                 "paper_positive_rate": float(paper.mean()), "label_s": label_s, "epochs": epochs,
                 "true_labels": "the true arm reaches the block (grasp pose, no contact) with the torso at the reach "
                                "posture",
                 "paper_labels": "closer than 0.60 m to the root"}
    models = {}
    t0 = time.perf_counter()
    for name, y, desc in (("true", true, {"kind": "true_arm_ik", "torso_deg": REACH_TORSO_DEG}),
                          ("paper", paper, paper_lab.describe())):
        ms = train_reachability(ds.features[tr], y[tr], scaling, runs=2, seed=seed, epochs=epochs, labeller=desc)
        m = combine(ms)
        m.threshold = recall_threshold(Reachability(m).predict_proba(ds.features[tr]), y[tr])
        models[name] = m
        prob = Reachability(m).predict_proba(ds.features[te])
        out[f"{name}_classifier"] = {
            "threshold": m.threshold,
            "vs_own_labels": classification_metrics(prob, y[te], m.threshold),
            "vs_true_reach": classification_metrics(prob, true[te], m.threshold),
            "vs_true_reach_at_0.5": classification_metrics(prob, true[te], 0.5),
        }
    out["train_s"] = time.perf_counter() - t0
    # the paper's rule itself (no network) against the true reach
    out["paper_rule_vs_true_reach"] = classification_metrics(paper[te], true[te])
    save_reachability(path, models["true"])
    info_path.write_text(json.dumps(out, indent=2))
    return path, out


# --------------------------------------------------------------------------------------------------
# trials (in worker processes)


def _work(job: dict) -> dict:
    """One worker: a simulated workcell, the given placements with the given localisers."""
    from calibrationless.localisers import load_learned, make_localiser
    from calibrationless.reachability import Reachability
    from controller.reach import ReachConfig, ReachError
    from sim_devices.instance import RobotInstance
    from tools.logsetup import init_logging
    from tools.reach_demo import ReachSession, resolve_profile

    init_logging()
    logging.getLogger("controller.reach").setLevel(logging.WARNING)
    seed = job["seed"]
    instance = RobotInstance.sample(seed)
    model = load_learned(Path(job["model"]), instance)
    reach = Reachability.load(job["reachability"])
    cfg = replace(ReachConfig(), look_timeout_s=3.0)
    if job.get("grasp_tolerance_m") is not None:
        cfg = replace(cfg, grasp_tolerance_m=float(job["grasp_tolerance_m"])).validate()
    session = ReachSession(resolve_profile("sim"), seed, config=cfg, vision_period_s=job["vision_period_s"],
                           hand_correction=job["hand_correction"])
    records = []
    skipped: list[dict] = []
    ticks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    t0 = time.perf_counter()
    try:
        calibration = None
        if job.get("calibration"):
            from calibrationless.camera_calibration import StereoCalibration

            calibration = StereoCalibration.load(Path(job["calibration"]))
        locs = {k: make_localiser(k, model, calibration, oracle_instance=session.world.instance)
                for k in set(t["kind"] for t in job["trials"])}
        skip_placement = None
        for t in job["trials"]:
            p = np.asarray(t["p"])
            dest = None if t.get("dest") is None else np.asarray(t["dest"])
            if not t.get("place", True) and skip_placement == (t["group"], t["index"]):
                skipped.append({**t, "why": "placement refused"})
                continue
            try:
                rec = session.trial(t["index"], p, t["kind"], locs[t["kind"]], reach, moving_to=dest,
                                    place=t.get("place", True), reset="retreat", look_again=t.get("look_again"))
                if t["kind"] == "learned" and t.get("look_again") == "off":
                    rec.localiser = LOOK_OFF_KIND
            except ReachError as exc:  # the placer could not bring the block there safely
                log.warning("trial %s %d %s skipped: %s", t["group"], t["index"], t["kind"], exc)
                skipped.append({**t, "why": str(exc)})
                skip_placement = (t["group"], t["index"])
                if not session.to_ready():
                    log.warning("after the skipped trial the arm did not get back to the ready pose")
                continue
            rec.message += "" if t["reachable"] else " [out of the true arm's reach]"
            records.append((t.get("group", "main"), rec))
            ticks.append(session.last_ticks)
    finally:
        session.close()
    vt = np.concatenate([v for _, v, _ in ticks]) if ticks else np.zeros(0)
    ct = np.concatenate([c for c, _, _ in ticks]) if ticks else np.zeros(0)
    gt = np.concatenate([g for _, _, g in ticks]) if ticks else np.zeros(0)
    return {"records": records, "vision_ticks": vt, "ticks": ct, "guard": gt, "wall_s": time.perf_counter() - t0,
            "timing": session.timing, "skipped": skipped, "teleports": session.teleports}


def _plan_trials(seed: int, n: int, n_moving: int, n_unreach: int, kinds: list[str],
                 modes: tuple[str, ...] = LOOK_MODES) -> list[dict]:
    """The placements (same for every localiser, and for every look-again mode of the learned one) and who runs
    what; the geometric localisers have no calibrated sigma and always commit on a steady estimate."""
    from controller.placer_clearance import PlacerClearance
    from controller.reach_session import REACH_TORSO_DEG
    from controller.safety import DEFAULT_SAFE_POSES
    from drivers import description as kin
    from sim_devices.instance import RobotInstance
    from tools.scoring import TrueReach, moving_destination, random_placements

    instance = RobotInstance.sample(seed)
    base = dict(kin.HUMANOID_HOME_DEG)
    base.update(REACH_TORSO_DEG)
    oracle = TrueReach(instance, base)
    ready = {**base, **{n: v for n, v in DEFAULT_SAFE_POSES.humanoid_deg.items() if n.startswith("l_")}}
    clear = PlacerClearance(instance.nominal_placer_base(), ready)
    rng = np.random.default_rng(seed + 1000)
    root_T_base = instance.nominal_placer_base()
    try:
        reach = random_placements(n, rng, oracle, root_T_base, reachable=True, placer_ok=clear)
        moving = random_placements(n_moving, rng, oracle, root_T_base, reachable=True, placer_ok=clear)
        dests = [moving_destination(p, rng, oracle, placer_ok=clear) for p, _ in moving]
        unreach = random_placements(n_unreach, rng, oracle, root_T_base, reachable=False, placer_ok=clear)
    finally:
        oracle.close()
    trials = []
    runs = [(k, m) for k in kinds for m in (modes if k == "learned" else ("off",))]
    for i, (p, ok) in enumerate(reach):
        for j, (k, m) in enumerate(runs):
            trials.append({"index": i, "p": p.tolist(), "kind": k, "reachable": ok, "place": j == 0, "group": "main",
                           "look_again": m})
    for i, ((p, ok), d) in enumerate(zip(moving, dests, strict=True)):
        trials.append({"index": i, "p": p.tolist(), "dest": d.tolist(), "kind": "learned", "reachable": ok,
                       "group": "moving", "look_again": modes[0]})
    for i, (p, ok) in enumerate(unreach):
        trials.append({"index": i, "p": p.tolist(), "kind": "learned", "reachable": ok, "group": "unreachable",
                       "look_again": modes[0]})
    return trials


def _split(trials: list[dict], jobs: int) -> list[list[dict]]:
    """Chunks for the workers; trials of one placement stay together (it is placed once)."""
    groups: list[list[dict]] = []
    for t in trials:
        if t.get("place", True) or not groups:
            groups.append([t])
        else:
            groups[-1].append(t)
    chunks: list[list[dict]] = [[] for _ in range(max(1, jobs))]
    for i, g in enumerate(groups):
        chunks[i % len(chunks)].extend(g)
    return [c for c in chunks if c]


# --------------------------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> dict:
    from tools.report import summarise, table_rows

    quick = bool(getattr(args, "quick", False))
    n = args.trials if args.trials is not None else (4 if quick else 50)
    samples = args.samples if args.samples is not None else (500 if quick else 2000)
    n_near = args.near_samples if args.near_samples is not None else (0 if quick else 1500)
    n_moving = args.moving_trials if args.moving_trials is not None else (1 if quick else 10)
    n_unreach = args.unreachable_trials if args.unreachable_trials is not None else (1 if quick else 5)
    kinds = [k.strip() for k in args.localisers.split(",") if k.strip()]
    bad = [k for k in kinds if k not in KINDS + EXTRA_KINDS]
    if bad or not kinds:
        raise SystemExit(f"bench reach: --localisers: unknown {bad or kinds} (choose from "
                         f"{', '.join(KINDS + EXTRA_KINDS)})")
    modes = tuple(dict.fromkeys(m.strip() for m in args.look_again.split(",") if m.strip()))
    if not modes or any(m not in LOOK_MODES for m in modes):
        raise SystemExit(f"bench reach: --look-again: expected a comma-separated subset of {', '.join(LOOK_MODES)} "
                         f"(got {args.look_again!r})")
    if "learned" not in kinds:
        n_moving = n_unreach = 0
    t_start = time.perf_counter()
    cache = Path(args.out) / "reach_cache"
    cache.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = _dataset(cache, args.instance_seed, samples)
    near = _dataset(cache, args.instance_seed, n_near, near=True) if n_near > 0 else None
    model_path, model_info = _model(cache, data, args.instance_seed, epochs=300 if quick else None, near=near,
                                    folds=3 if quick else 5)
    reach_path, reach_info = _reachability(cache, data, args.instance_seed, epochs=300 if quick else 600)
    prep_s = time.perf_counter() - t0
    calibration = None
    if "geometric-calibrated" in kinds:
        from tools.calibrate_cameras import calibrate_sim_instance

        path = cache / f"calibration-i{args.instance_seed}.json"
        if not path.is_file():
            calibrate_sim_instance(args.instance_seed).save(path)
        calibration = str(path)
    trials = _plan_trials(args.instance_seed, n, n_moving, n_unreach, kinds, modes)
    chunks = _split(trials, args.jobs)
    jobs = [{"seed": args.instance_seed, "model": str(model_path), "reachability": str(reach_path), "trials": c,
             "vision_period_s": args.vision_period, "hand_correction": args.hand_correction,
             "calibration": calibration,
             "grasp_tolerance_m": None if args.grasp_tolerance_mm is None else args.grasp_tolerance_mm / 1000.0}
            for c in chunks]
    t0 = time.perf_counter()
    if len(jobs) == 1:
        results = [_work(jobs[0])]
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=len(jobs), mp_context=mp.get_context("spawn")) as pool:
            results = list(pool.map(_work, jobs))
    trials_s = time.perf_counter() - t0
    grouped: dict[str, list] = {"main": [], "moving": [], "unreachable": []}
    for r in results:
        for group, rec in r["records"]:
            grouped[group].append(rec)
    for g in grouped.values():
        g.sort(key=lambda r: (r.localiser, r.index))
    main = summarise(grouped["main"])
    vt = np.concatenate([r["vision_ticks"] for r in results])
    ct = np.concatenate([r["ticks"] for r in results])
    gt = np.concatenate([r["guard"] for r in results])
    result: dict = {k.replace("-", "_"): main.get(k.replace("-", "_"), {}) for k in kinds}
    if "learned" in kinds and "off" in modes:
        result[LOOK_OFF_KIND.replace("-", "_")] = main.get(LOOK_OFF_KIND.replace("-", "_"), {})
    if "learned" in kinds:
        tol_m = None if args.grasp_tolerance_mm is None else args.grasp_tolerance_mm / 1000.0
        result["look_again"] = look_again_figures(grouped["main"], modes, tol_m)
    result["tick_ms"] = float(np.median(vt)) if vt.size else float("nan")
    result["tick_ms_p95"] = float(np.percentile(vt, 95)) if vt.size else float("nan")
    result["tick_ms_all_ticks_median"] = float(np.median(ct)) if ct.size else float("nan")
    result["guard_ms_median"] = float(np.median(gt)) if gt.size else float("nan")
    result["true_contacts"] = int(sum(s.get("true_contacts", 0) for s in main.values()))
    if grouped["moving"]:
        mv = summarise(grouped["moving"]).get("learned", {})
        result["moving"] = {k: mv[k] for k in ("trials", "success_rate_10mm", "median_final_mm", "p95_final_mm",
                                               "true_contacts", "tracking_trials", "tracking_last_s_mm_median",
                                               "tracking_last_s_mm_p95", "outcomes") if k in mv}
        result["true_contacts"] += int(mv.get("true_contacts", 0))
    if grouped["unreachable"]:
        ur = grouped["unreachable"]
        result["unreachable"] = {
            "trials": len(ur),
            "not_attempted": int(sum(r.reach_s is None for r in ur)),
            "outcomes": {o: sum(r.outcome == o for r in ur) for o in dict.fromkeys(r.outcome for r in ur)},
            "true_contacts": int(sum(r.true_contacts for r in ur)),
        }
        result["true_contacts"] += result["unreachable"]["true_contacts"]
    result["teleports"] = int(sum(r["teleports"] for r in results))
    result["retreat_contacts"] = int(sum(rec.retreat_contacts for r in results for _, rec in r["records"]))
    result["skipped"] = [sk for r in results for sk in r["skipped"]]
    result["reachability"] = reach_info
    result["model"] = {**model_info, "file": str(model_path)}
    result["seed"] = args.instance_seed
    result["hand_correction"] = args.hand_correction
    result["wall_s"] = {"prepare": prep_s, "trials": trials_s, "total": time.perf_counter() - t_start}
    result["per_trial"] = {g: [r.brief() for r in recs] for g, recs in grouped.items() if recs}

    print(f"bench reach: robot instance {args.instance_seed}, {n} reachable placements, {model_info['recipe']} "
          f"localiser on {model_info['n_train']} samples ({model_info.get('n_near', 0)} of them where reaches end), "
          f"hand correction {'on' if args.hand_correction else 'off'}")
    for line in table_rows(main):
        print(line)
    if "look_again" in result:
        for line in look_again_lines(result["look_again"]):
            print(line)
    print(f"tick (localise + controller + trajectory step, control-thread CPU time): median "
          f"{result['tick_ms']:.3f} ms, p95 "
          f"{result['tick_ms_p95']:.3f} ms; guard check {result['guard_ms_median']:.3f} ms")
    if "moving" in result:
        m = result["moving"]
        if "tracking_last_s_mm_median" in m:
            print(f"moving block ({m['trials']} trials, {m.get('tracking_trials', 0)} reached for): tracking error "
                  f"in the last second median {m['tracking_last_s_mm_median']:.1f} mm, p95 "
                  f"{m['tracking_last_s_mm_p95']:.1f} mm; final median {m['median_final_mm']:.1f} mm")
        else:
            print(f"moving block ({m['trials']} trials): no reach was started ({m.get('outcomes')})")
    if "unreachable" in result:
        u = result["unreachable"]
        print(f"unreachable placements: {u['not_attempted']} of {u['trials']} not attempted ({u['outcomes']})")
    for name in ("true", "paper"):
        c = reach_info[f"{name}_classifier"]
        own, vs = c["vs_own_labels"], c["vs_true_reach"]
        print(f"reachability, {name} labels: on its labels acc {own['accuracy']:.3f} prec {own['precision']:.3f} "
              f"rec {own['recall']:.3f}; against the true reach acc {vs['accuracy']:.3f} prec {vs['precision']:.3f} "
              f"rec {vs['recall']:.3f}")
    print(f"arm-placer contacts (true geometry), all trials: {result['true_contacts']} (during retreats "
          f"{result['retreat_contacts']}); teleports {result['teleports']}")
    print(f"wall: prepare {prep_s:.0f} s, trials {trials_s:.0f} s")
    return result


def _median(values: list[float]) -> float:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def look_again_figures(records: list, modes: tuple[str, ...], grasp_tolerance_m: float | None = None) -> dict:
    """How often the learned reaches looked again, the uncertainty before (first look) and after (the fusion
    committed to), and the reach error with and without looking again on the same placements."""
    from tools.report import SUCCESS_MM

    sig = [r for r in records if r.localiser == "learned" and r.look_again == "sigma"]
    off = {r.index: r for r in records if r.localiser == LOOK_OFF_KIND}
    again = [r for r in sig if r.looks > 1]
    tol_m = _grasp_tolerance_m() if grasp_tolerance_m is None else grasp_tolerance_m
    out: dict = {"modes": list(modes), "grasp_tolerance_mm": 1000.0 * tol_m}
    if sig:
        out.update({
            "trials": len(sig),
            "looked_again": len(again),
            "look_again_rate": len(again) / len(sig),
            "gave_up": int(sum(r.outcome == "uncertain" for r in sig)),
            "looks_mean": float(np.mean([r.looks for r in sig])),
            "radius_first_mm_median": _median([r.look_radius_mm[0] for r in sig if r.look_radius_mm]),
            "radius_committed_mm_median": _median([r.fused_radius_mm for r in sig if r.fused_committed]),
            "radius_last_fusion_mm_median": _median([r.fused_radius_mm for r in again]),
            "sigma_first_mm_median": _median([r.look_sigma_mm[0] for r in sig if r.look_sigma_mm]),
            "sigma_committed_mm_median": _median([r.fused_sigma_mm for r in sig if r.fused_committed]),
            "looked_again_radius_first_mm_median": _median([r.look_radius_mm[0] for r in again]),
            "looked_again_radius_committed_mm_median": _median([r.fused_radius_mm for r in again
                                                                if r.fused_committed]),
            "reasons_given_up": [r.message for r in sig if r.outcome == "uncertain"],
        })
    for name, rs in (("sigma", sig), ("off", list(off.values()))):
        if rs:
            final = np.array([r.final_mm for r in rs])
            out[name] = {"trials": len(rs), "median_final_mm": float(np.median(final)),
                         "success_rate_10mm": float(np.mean(final <= SUCCESS_MM)),
                         "median_localiser_mm": _median([r.localiser_mm for r in rs])}
    pairs = [(r, off[r.index]) for r in again if r.index in off]
    if pairs:
        out["paired_looked_again"] = {
            "placements": len(pairs),
            "median_final_mm_sigma": _median([a.final_mm for a, _ in pairs]),
            "median_final_mm_off": _median([b.final_mm for _, b in pairs]),
            "median_localiser_mm_sigma": _median([a.localiser_mm for a, _ in pairs]),
            "median_fused_localiser_mm_sigma": _median([a.fused_localiser_mm for a, _ in pairs]),
            "median_localiser_mm_off": _median([b.localiser_mm for _, b in pairs]),
        }
    return out


def _grasp_tolerance_m() -> float:
    from controller.reach import ReachConfig

    return ReachConfig().grasp_tolerance_m


def look_again_lines(la: dict) -> list[str]:
    lines = []
    if "trials" in la:
        lines.append(f"look again (sigma, grasp tolerance {la['grasp_tolerance_mm']:.0f} mm on the 95 % radius): "
                     f"{la['looked_again']} of {la['trials']} learned reaches looked again (rate "
                     f"{la['look_again_rate']:.2f}, {la['looks_mean']:.2f} looks on average), {la['gave_up']} gave up")
        lines.append(f"  95 % radius median: first look {la['radius_first_mm_median']:.1f} mm, committed "
                     f"{la['radius_committed_mm_median']:.1f} mm (last fusion where it looked again "
                     f"{la['radius_last_fusion_mm_median']:.1f} mm); worst-axis sigma median: first look "
                     f"{la['sigma_first_mm_median']:.1f} mm, committed {la['sigma_committed_mm_median']:.1f} mm")
    if "sigma" in la and "off" in la:
        a, b = la["sigma"], la["off"]
        lines.append(f"  reach error, same placements: look again sigma median {a['median_final_mm']:.1f} mm "
                     f"(within 10 mm {a['success_rate_10mm']:.2f}, localiser {a['median_localiser_mm']:.1f} mm) vs off "
                     f"{b['median_final_mm']:.1f} mm (within 10 mm {b['success_rate_10mm']:.2f}, localiser "
                     f"{b['median_localiser_mm']:.1f} mm)")
    if "paired_looked_again" in la:
        p = la["paired_looked_again"]
        lines.append(f"  where it looked again ({p['placements']} placements): final median "
                     f"{p['median_final_mm_sigma']:.1f} mm vs {p['median_final_mm_off']:.1f} mm off; localiser "
                     f"{p['median_localiser_mm_sigma']:.1f} mm (the looks' fusion "
                     f"{p['median_fused_localiser_mm_sigma']:.1f} mm) vs {p['median_localiser_mm_off']:.1f} mm")
    return lines


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    rows = []
    learned = result.get("learned", {})
    nominal = result.get("geometric_nominal", {})
    if learned:
        rows.append(("reach within 10 mm (learned vs nominal triangulation)", learned.get("success_rate_10mm"),
                     nominal.get("success_rate_10mm"), GOALS["success_rate_10mm"]))
        rows.append(("reach median final distance, mm", learned.get("median_final_mm"), nominal.get("median_final_mm"),
                     "-"))
    la = result.get("look_again", {})
    if "sigma" in la and "off" in la:
        rows.append(("reach median final mm, look again sigma vs off", la["sigma"]["median_final_mm"],
                     la["off"]["median_final_mm"], "-"))
    if "trials" in la:
        rows.append(("reach look-again rate (learned)", la["look_again_rate"], None, "-"))
    if "tick_ms" in result:
        rows.append(("reach control tick, ms", result["tick_ms"], None, GOALS["tick_ms"]))
    if "true_contacts" in result:
        rows.append(("reach arm-placer contacts", result["true_contacts"], 0, GOALS["true_contacts"]))
    if "teleports" in result:
        rows.append(("reach teleports", result["teleports"], 0, GOALS["teleports"]))
    return rows
