"""``bench collect``: the reference-point collection through the drivers, timed and scored on the truth.

More in ``docs/modules.md`` (section ``tools.benchmarks.collect``).
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from calibrationless.dataset.images import ImageCodec
from tools.benchmarks.cpu_split import CpuSplit

NAME = "collect"
HELP = "RP collection through the drivers: samples/s, time split, guard, true contacts, accuracy"

GOALS = {
    "accepted_samples_per_s": ">= 10",
    "viewer_overhead_pct": "<= 10",
    "keep_images_mb_per_1000": "<= 60",
    "true_contacts": "0",
    "faults_added_p95_mm": "<= 0.5",
    "accuracy_ratio": "<= 1.25",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=1000, help="samples over all seeds (default 1000)")
    parser.add_argument("--seeds", default="1,2", help="collection seeds, comma-separated (default 1,2)")
    parser.add_argument("--instance-seed", type=int, default=7, help="simulated robot instance (default 7)")
    parser.add_argument("--poses-per-rp", type=int, default=10, help="humanoid poses per RP (default 10)")
    parser.add_argument("--renderer", choices=("auto", "tiny", "egl"), default="auto")
    parser.add_argument("--sequential-render", action="store_true", help="render both eyes in this process")
    parser.add_argument("--no-accuracy", action="store_true", help="skip the training comparison")
    parser.add_argument("--recipe", default="best", help="training recipe for the accuracy check (default best)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the collected datasets in this folder")
    parser.add_argument("--faults", action="store_true",
                        help="the collect-rp fault set (CAN loss, serial corruption, camera drops, a crash, a bus-off)")
    parser.add_argument("--paths", default=None,
                        help="collection paths to run side by side, comma-separated: old (full render canvas, the "
                             "guard recomputing both robots every tick), same (the same pixels, the guard reusing a "
                             "still robot), new (also the canvas at the camera's resolution), images (new + "
                             "--keep-images), rrd (new + recording the viewer's log to a file); default all (with "
                             "--quick: old,new). The first is the baseline.")


# Where a sample's CPU goes (``cpu_split``): the functions of each part of the loop and the simulated
# workcell; the render worker's CPU (a child process) is its own part.
CPU_PARTS: tuple[tuple[str, str], ...] = (
    ("render", "sim_devices.render:StereoRenderer.render_eye"),
    ("render", "sim_devices.render:StereoRenderer.render_pair"),
    ("physics", "sim_devices.world:World._substeps"),
    ("can_emulator", "sim_devices.can_boards:CanBoardsEmulator._on_clock"),
    ("can_emulator", "sim_devices.can_boards:CanBoardsEmulator._on_frame"),
    ("can_codec", "drivers.can_joints.codec:decode_frame"),
    ("can_codec", "drivers.can_joints.codec:encode"),
    ("can_driver", "drivers.can_joints.bus:JointBus.move_to"),
    ("can_driver", "drivers.can_joints.bus:JointBus._on_tick"),
    ("can_driver", "drivers.can_joints.bus:JointBus.positions"),
    ("placer_serial", "drivers.katana.arm:KatanaArm._transact"),
    ("placer_serial", "sim_devices.katana_fw:KatanaFirmware._on_tick"),
    ("guard_watch", "controller.safety:CollisionGuard.watch"),
    ("guard_lookahead", "controller.braking:BrakingWatch.__call__"),
    ("guard_plan_check", "controller.safety:CollisionGuard.check_plan"),
    ("trajectory_planning", "controller.motion.guarded:plan_synchronised"),
    ("trajectory_streaming", "controller.trajectory.runner:TrajectoryRunner.run"),
    ("detection", "calibrationless.vision:RedBlockDetector.detect"),
    ("images", "calibrationless.dataset.images:ImageStoreWriter.append"),
    ("dataset_io", "calibrationless.dataset.format:DatasetWriter.append"),
    ("dataset_io", "calibrationless.dataset.format:DatasetWriter.update_meta"),
    *(("viewer", f"viewer.rerun_logger:RerunLogger.{m}") for m in (
        "on_move", "on_tick", "on_stereo", "on_sample", "on_reject", "on_fault", "on_estimate")),
)


def _children_cpu_s() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _collect_one(seed: int, samples: int, args: argparse.Namespace, folder: Path) -> dict:
    from controller.collect import CollectConfig, CollectionDevices, Collector
    from controller.safety import CollisionGuard
    from drivers.workcell import open_workcell
    from sim_devices.paired_render import use_parallel_rendering
    from tools.collect_rp import fault_options, measured_placer_base
    from tools.scoring import TruthScore, registration_score, sim_truth, true_contact_events

    path = PATHS[getattr(args, "path", "old")]
    CollisionGuard.reuse_unchanged_robot = path["guard_reuse"]
    sim = {"seed": args.instance_seed, "renderer": args.renderer, "render_canvas": path["render_canvas"]}
    if getattr(args, "faults", False):
        sim["faults"] = fault_options(samples)
    wc = open_workcell("sim", sim_options=sim)
    renderer = None
    children0 = _children_cpu_s()
    try:
        wc.activate()
        wc.root_T_placer_base = measured_placer_base(wc)[0]
        if not args.sequential_render:
            renderer = use_parallel_rendering(wc)
        score = TruthScore(sim_truth(wc), wc.root_T_placer_base)
        reg_score = registration_score(sim_truth(wc), wc.root_T_placer_base)
        cfg = CollectConfig(samples=samples, poses_per_rp=args.poses_per_rp, seed=seed)
        observer = None
        if path["rrd"]:
            from viewer.rerun_logger import RerunLogger

            observer = RerunLogger.recording(folder.parent / f"{folder.name}.rrd", application="bench-collect")
        keep = ImageCodec() if path["keep_images"] else None
        collector = Collector(CollectionDevices.from_workcell(wc), cfg, folder, on_sample=score, keep_images=keep,
                              observer=observer)
        cpu0 = time.process_time()
        with CpuSplit(CPU_PARTS) as split:
            rep = collector.run()
        cpu_s = time.process_time() - cpu0
        contacts = true_contact_events(wc)
        result = {
            "seed": seed,
            "report": rep,
            "score": score.summary(),
            "errors_m": list(score.errors_m),
            "clean_errors_m": list(score.clean_errors_m),
            "registration": reg_score,
            "contacts": [f"{c.body_a}/{c.link_a}-{c.body_b}/{c.link_b} at {c.distance_m * 1e3:.1f} mm"
                         for c in contacts],
            "renderer": getattr(wc.host.renderer, "renderer", "?"),
            "parallel_render": renderer is not None,
            "cpu_split_s": split.split(),
            "images_bytes": collector.images.bytes_written if collector.images is not None else 0,
        }
        if observer is not None:
            observer.close()
    finally:
        CollisionGuard.reuse_unchanged_robot = True
        if renderer is not None:
            renderer.close()
        wc.close()
    # the render worker's CPU (its start-up included) counts too: it is a child, finished by now
    worker_s = _children_cpu_s() - children0
    result["cpu_s"] = cpu_s + worker_s
    result["cpu_split_s"]["render_worker"] = worker_s
    return result


def _accuracy(datasets: list, recipe: str, instance_seed: int, samples: int, rps: int, workdir: Path,
              renderer: str, parallel: bool) -> dict:
    from calibrationless.dataset import load_folder, make_split
    from calibrationless.features import ScalingLimits
    from calibrationless.train import fit, mae_mm, predict
    from sim_devices.instance import RobotInstance
    from tools.sampling import SamplerConfig, run_sampler

    def score(features, targets, rp_id, scaling, label) -> dict:
        split = make_split("rp", rp_id, seed=0)
        t0 = time.perf_counter()
        (model,) = fit(recipe, features[split.train], targets[split.train], scaling, seed=0)
        mean, _ = predict(model, features[split.test])
        return {"mae_mm": mae_mm(mean, targets[split.test]), "n_train": int(split.train.size),
                "n_test": int(split.test.size), "test_rps": int(np.unique(rp_id[split.test]).size),
                "train_s": time.perf_counter() - t0, "data": label}

    feats = np.concatenate([d.features for d in datasets])
    targets = np.concatenate([d.targets_m for d in datasets])
    rp_id = np.concatenate([d.rp_id + 100_000 * i for i, d in enumerate(datasets)])
    scaling = ScalingLimits.from_dict(datasets[0].meta["scaling"])
    out = {"recipe": recipe, "collected": score(feats, targets, rp_id, scaling, "collected through the drivers")}
    t0 = time.perf_counter()
    cfg = SamplerConfig(samples=samples, rps=rps, seed=1, renderer=renderer, parallel=parallel)
    run_sampler(cfg, RobotInstance.sample(instance_seed), workdir / "direct", progress=False)
    ds = load_folder(workdir / "direct")
    out["direct_sampler_s"] = time.perf_counter() - t0
    out["direct"] = score(ds.features, ds.targets_m, ds.rp_id, scaling, "direct sampler (bench sim data)")
    c, d = out["collected"]["mae_mm"], out["direct"]["mae_mm"]
    out["ratio"] = {a: c[a] / d[a] if d[a] > 0 else float("inf") for a in c}
    return out


def _quiet_logs() -> None:
    # per-event messages (plans refused, faults recovered) are counted in the result instead
    for name in ("controller", "drivers", "sim_devices"):
        logging.getLogger(name).setLevel(logging.WARNING)
    # brake checks log overshoots that are not there for joints whose range excludes 0
    logging.getLogger("controller.trajectory").setLevel(logging.ERROR)


# The collection paths ``bench collect`` compares in one run (``--paths``).
PATHS: dict[str, dict] = {
    "old": {"render_canvas": "full", "guard_reuse": False, "keep_images": False, "rrd": False},
    "same": {"render_canvas": "full", "guard_reuse": True, "keep_images": False, "rrd": False},
    "new": {"render_canvas": "camera", "guard_reuse": True, "keep_images": False, "rrd": False},
    "images": {"render_canvas": "camera", "guard_reuse": True, "keep_images": True, "rrd": False},
    "rrd": {"render_canvas": "camera", "guard_reuse": True, "keep_images": False, "rrd": True},
}


def run(args: argparse.Namespace) -> dict:
    paths = getattr(args, "paths", None) or ("old,new" if getattr(args, "quick", False) else ",".join(PATHS))
    names = [n.strip() for n in str(paths).split(",") if n.strip()]
    bad = [n for n in names if n not in PATHS]
    if not names or bad:
        raise SystemExit(f"bench collect: --paths takes {', '.join(PATHS)} (got {', '.join(bad) or 'none'})")
    results: dict[str, dict] = {}
    keep = getattr(args, "keep", None)
    for name in names:
        print(f"--- path {name}: {PATHS[name]}", flush=True)
        args.path = name
        args.keep = keep / name if keep is not None else None
        results[name] = _run_path(args)
    args.keep = keep
    base = results[names[0]]
    keyed = {name: r.pop("_by_key") for name, r in results.items()}
    for name in names[1:]:
        common = sorted(set(keyed[name]) & set(keyed[names[0]]))
        if common:
            a = np.array([keyed[names[0]][k][0] for k in common])
            b = np.array([keyed[name][k][0] for k in common])
            ta = np.array([keyed[names[0]][k][1] for k in common])
            tb = np.array([keyed[name][k][1] for k in common])
            results[name]["vs_baseline"] = {
                "common_samples": len(common),
                "max_centre_change_px": float(np.max(np.abs(b[:, [0, 1, 6, 7]] - a[:, [0, 1, 6, 7]]))),
                "max_box_change_px": float(np.max(np.abs(b[:, :12] - a[:, :12]))),
                "max_label_change_mm": float(np.max(np.abs(tb - ta)) * 1e3),
            }
    result = dict(results["new"] if "new" in results else base)
    result["paths"] = results
    result["baseline_path"] = names[0]
    for name, r in results.items():
        if name == names[0]:
            continue
        r["speedup_samples_per_s"] = (r["accepted_samples_per_s"] / base["accepted_samples_per_s"]
                                      if base["accepted_samples_per_s"] else None)
        r["cpu_per_sample_ratio"] = (r["cpu_s_per_sample"] / base["cpu_s_per_sample"]
                                     if base["cpu_s_per_sample"] else None)
    # An overhead is the CPU its own functions take (the split's part) over the CPU of the rest of
    # that run: comparing whole runs would mostly measure how the machine's load changed between
    # them. The rerun SDK's own background threads are not in the part (they land in "other");
    # the whole-run difference against the "new" path is given beside it.
    for name, part, key in (("rrd", "viewer", "viewer_overhead_pct"), ("images", "images", "keep_images_overhead_pct")):
        r = results.get(name)
        if r is None or not r["cpu_s_per_sample"]:
            continue
        own = r["cpu_split_s_per_sample"].get(part, 0.0)
        result[key] = 100.0 * own / (r["cpu_s_per_sample"] - own)
        if "new" in results and results["new"]["cpu_s_per_sample"]:
            result[key.replace("_pct", "_whole_run_pct")] = 100.0 * (
                r["cpu_s_per_sample"] / results["new"]["cpu_s_per_sample"] - 1.0)
    if "images" in results and results["images"]["samples"]:
        result["keep_images_mb_per_1000"] = results["images"]["images_bytes"] / 1e6 / results["images"]["samples"] * 1e3
    _print_paths(result, names)
    return json.loads(json.dumps(result, default=float))


def _print_paths(result: dict, names: list[str]) -> None:
    print("side by side (the first path is the baseline; wall figures are noisy on a loaded machine):")
    print(f"{'path':<8} {'samples/s':>10} {'CPU s/sample':>13} {'x samples/s':>12} {'x CPU/sample':>13}")
    for name in names:
        r = result["paths"][name]
        sp, cr = r.get("speedup_samples_per_s"), r.get("cpu_per_sample_ratio")
        print(f"{name:<8} {r['accepted_samples_per_s']:>10.2f} {r['cpu_s_per_sample']:>13.4f} "
              f"{(f'{sp:.2f}' if sp else '-'):>12} {(f'{cr:.2f}' if cr else '-'):>13}")
    for name in names[1:]:
        v = result["paths"][name].get("vs_baseline")
        if v:
            print(f"{name} vs {names[0]} on {v['common_samples']} common samples: detections' centres move by up to "
                  f"{v['max_centre_change_px']:.3f} px, boxes by up to {v['max_box_change_px']:.3f} px, labels by up "
                  f"to {v['max_label_change_mm']:.4f} mm")
    if "viewer_overhead_pct" in result:
        print(f"viewer_overhead_pct (recording to a .rrd file, the logger's own CPU): "
              f"{result['viewer_overhead_pct']:.1f}  [<= 10]  (whole run vs new: "
              f"{result.get('viewer_overhead_whole_run_pct', float('nan')):.1f}%)")
    if "keep_images_mb_per_1000" in result:
        print(f"keep_images_mb_per_1000: {result['keep_images_mb_per_1000']:.1f}  [<= 60]  (CPU overhead "
              f"{result.get('keep_images_overhead_pct', float('nan')):.1f}%, whole run vs new: "
              f"{result.get('keep_images_overhead_whole_run_pct', float('nan')):.1f}%)")


def _run_path(args: argparse.Namespace) -> dict:
    _quiet_logs()
    seeds = [int(s) for s in str(args.seeds).split(",") if s.strip()]
    if not seeds or args.samples < len(seeds):
        raise SystemExit("bench collect: need at least one seed and one sample per seed")
    per = [args.samples // len(seeds) + (1 if i < args.samples % len(seeds) else 0) for i in range(len(seeds))]
    work = Path(tempfile.mkdtemp(prefix="bench-collect-"))
    runs = []
    try:
        for seed, n in zip(seeds, per, strict=True):
            print(f"collecting {n} samples, seed {seed} ...", flush=True)
            runs.append(_collect_one(seed, n, args, work / f"seed{seed}"))
        from calibrationless.dataset import load_folder

        datasets = [load_folder(work / f"seed{r['seed']}") for r in runs]
        reps = [r["report"] for r in runs]
        samples = sum(r.new_samples for r in reps)
        wall = sum(r.wall_s for r in reps)
        cpu = sum(r["cpu_s"] for r in runs)
        split = {k: sum(r.time_split_s.get(k, 0.0) for r in reps) for k in ("moving", "rendering", "bus", "detection")}
        split["other"] = max(0.0, wall - sum(split.values()))
        counts = {k: sum(getattr(r.counts, k) for r in reps) for k in (
            "attempts", "moves", "placer_moves", "plans_checked", "plans_rejected", "collisions_avoided", "retreats",
            "device_faults")}
        rejections: dict[str, int] = {}
        for r in reps:
            for k, v in r.rejections.items():
                rejections[k] = rejections.get(k, 0) + v
        contacts = [c for r in runs for c in r["contacts"]]
        errors = np.asarray([e for r in runs for e in r["errors_m"]])
        clean = np.asarray([e for r in runs for e in r["clean_errors_m"]])

        def stats(e: np.ndarray) -> dict:
            return {"median": float(1e3 * np.median(e)), "p95": float(1e3 * np.percentile(e, 95)),
                    "max": float(1e3 * e.max())} if e.size else {"median": None, "p95": None, "max": None}
        result: dict = {
            "samples": samples,
            "reference_points": sum(r.reference_points for r in reps),
            "seeds": seeds,
            "instance_seed": args.instance_seed,
            "renderer": runs[0]["renderer"],
            "parallel_render": runs[0]["parallel_render"],
            "wall_s": wall,
            "cpu_s": cpu,
            "clock_s": sum(r.clock_s for r in reps),
            "accepted_samples_per_s": samples / wall if wall > 0 else 0.0,
            "accepted_samples_per_cpu_s": samples / cpu if cpu > 0 else 0.0,
            "moves": counts["moves"],
            "placer_moves": counts["placer_moves"],
            "true_contacts": len(contacts),
            "contacts": contacts,
            "guard_rejected_share": (counts["plans_rejected"] / counts["plans_checked"]
                                     if counts["plans_checked"] else 0.0),
            "collisions_avoided": counts["collisions_avoided"],
            "retreats": counts["retreats"],
            "acceptance": samples / counts["attempts"] if counts["attempts"] else 0.0,
            "rejections": rejections,
            "time_split": split,
            "time_split_share": {k: v / wall for k, v in split.items()} if wall > 0 else {},
            "clock_s_per_sample": sum(r.clock_s for r in reps) / samples if samples else 0.0,
            "render_pair_ms": 1e3 * split["rendering"] / max(1, counts["attempts"]),
            "label_error_mm": stats(errors),
            "label_error_fault_free_mm": stats(clean),
            "faults": bool(getattr(args, "faults", False)),
            "faults_added_p95_mm": float(1e3 * (np.percentile(errors, 95) - np.percentile(clean, 95)))
            if errors.size and clean.size else None,
            "registration": {"method": "profile", "error_mm": runs[0]["registration"]["error_mm"],
                             "error_deg": runs[0]["registration"]["error_deg"]},
            "target_error_mm": float(1e3 * errors.max()) if errors.size else None,
        }
        parts: dict[str, float] = {}
        for r in runs:
            for k, v in r["cpu_split_s"].items():
                parts[k] = parts.get(k, 0.0) + v
        result["_by_key"] = {(r["seed"], int(ds.rp_id[i]), int(ds.diagnostics["pose_attempt"][i])):
                             (ds.features[i], ds.targets_m[i]) for r, ds in zip(runs, datasets, strict=True)
                             for i in range(len(ds))}
        result["images_bytes"] = sum(r["images_bytes"] for r in runs)
        result["cpu_s_per_sample"] = cpu / samples if samples else 0.0
        result["cpu_split_s_per_sample"] = {k: v / samples for k, v in parts.items()} if samples else {}
        if getattr(args, "quick", False) and not args.no_accuracy:
            result["accuracy"] = None
            print("accuracy check skipped (--quick)")
        elif not args.no_accuracy:
            print("training on the collected data and on the direct sampler's ...", flush=True)
            rps = max(1, round(samples / args.poses_per_rp))
            result["accuracy"] = _accuracy(datasets, args.recipe, args.instance_seed, samples, rps, work,
                                           args.renderer, not args.sequential_render)
            result["accuracy_ratio"] = max(result["accuracy"]["ratio"].values())
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            for r in runs:
                dst = args.keep / f"seed{r['seed']}"
                if dst.exists():
                    shutil.rmtree(dst)
                shutil.copytree(work / f"seed{r['seed']}", dst)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    _print(result)
    by_key = result.pop("_by_key")
    out = json.loads(json.dumps(result, default=float))
    out["_by_key"] = by_key  # for the side-by-side comparison; taken out before collect.json is written
    return out


def _print(r: dict) -> None:
    split = r["time_split"]
    wall = r["wall_s"] or 1.0
    rows = [
        ("accepted samples / s (wall)", f"{r['accepted_samples_per_s']:.2f}", GOALS["accepted_samples_per_s"]),
        ("accepted samples / s of CPU (loop + render worker)", f"{r['accepted_samples_per_cpu_s']:.2f}", ""),
        ("samples, reference points", f"{r['samples']}, {r['reference_points']}", ""),
        ("wall / clock time", f"{r['wall_s']:.1f} s / {r['clock_s']:.1f} s "
                              f"({r['clock_s_per_sample']:.2f} clock s per sample)", ""),
        ("time split", ", ".join(f"{k} {v:.1f} s ({v / wall:.0%})" for k, v in split.items()), ""),
        ("CPU s per sample (loop + render worker)", f"{r.get('cpu_s_per_sample', 0.0):.4f}", ""),
        ("CPU split, ms per sample", ", ".join(f"{k} {v * 1e3:.1f}" for k, v in sorted(
            r.get("cpu_split_s_per_sample", {}).items(), key=lambda kv: -kv[1])), ""),
        ("render per stereo pair", f"{r['render_pair_ms']:.0f} ms ({r['renderer']}, "
                                   f"{'parallel' if r['parallel_render'] else 'sequential'})", ""),
        ("moves (with the placer)", f"{r['moves']} ({r['placer_moves']})", ">= 1000 (full run)"),
        ("true contacts", str(r["true_contacts"]), GOALS["true_contacts"]),
        ("guard-rejected share of planned moves", f"{r['guard_rejected_share']:.1%}", ""),
        ("collisions avoided (guard stops)", str(r["collisions_avoided"]), ""),
        ("acceptance", f"{r['acceptance']:.1%}  " + ", ".join(f"{k} {v}" for k, v in r["rejections"].items()), ""),
    ]
    le, reg = r["label_error_mm"], r["registration"]
    rows += [
        ("label error vs truth (median / p95 / max)", f"{le['median']:.2f} / {le['p95']:.2f} / {le['max']:.2f} mm"
         if le["median"] is not None else "-", ""),
        ("faults added to the p95 label error" + ("" if r["faults"] else " (faults off)"),
         f"{r['faults_added_p95_mm']:.3f} mm" if r["faults_added_p95_mm"] is not None else "-",
         GOALS["faults_added_p95_mm"]),
        (f"registration ({reg['method']}) vs true base", f"{reg['error_mm']:.2f} mm, {reg['error_deg']:.2f} deg", ""),
    ]
    acc = r.get("accuracy")
    if acc:
        for key, label in (("collected", "MAE on held-out RPs, collected"), ("direct", "MAE, direct sampler")):
            m = acc[key]["mae_mm"]
            rows.append((label, f"x {m['x']:.1f}  y {m['y']:.1f}  z {m['z']:.1f} mm (n_train {acc[key]['n_train']})",
                         ""))
        rows.append(("collected / direct MAE (worst axis)", f"{r['accuracy_ratio']:.2f}", GOALS["accuracy_ratio"]))
    width = max(len(a) for a, _, _ in rows)
    print(f"{'figure':<{width}}  value  [goal]")
    for a, b, g in rows:
        print(f"{a:<{width}}  {b}" + (f"  [{g}]" if g else ""))


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    rows: list[tuple[str, object, object, str]] = [
        ("collection: accepted samples / s", result.get("accepted_samples_per_s"), 10.0,
         GOALS["accepted_samples_per_s"]),
        ("collection: true contacts", result.get("true_contacts"), 0, GOALS["true_contacts"]),
        ("collection: guard-rejected share", result.get("guard_rejected_share"), None, "reported"),
        ("collection: label error vs truth (mm, p95)", (result.get("label_error_mm") or {}).get("p95"), None,
         "reported"),
        ("collection: faults added to the p95 label error (mm)", result.get("faults_added_p95_mm"), None,
         GOALS["faults_added_p95_mm"]),
    ]
    if "viewer_overhead_pct" in result:
        rows.append(("collection: viewer overhead, recording to .rrd (% CPU)", result["viewer_overhead_pct"], None,
                     "<= 10"))
    if "keep_images_mb_per_1000" in result:
        rows.append(("collection: kept images (MB per 1000 samples)", result["keep_images_mb_per_1000"], None,
                     "<= 60"))
    if "accuracy_ratio" in result:
        rows.append(("collection: MAE collected / direct (worst axis)", result["accuracy_ratio"], 1.0,
                     GOALS["accuracy_ratio"]))
    return rows
