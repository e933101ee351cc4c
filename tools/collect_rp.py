"""``collect-rp``: collect a reference-point dataset through the device drivers.

More in ``docs/modules.md`` (section ``tools.collect_rp``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.active import ActiveError, ActiveSettings
from calibrationless.dataset.format import SCHEMA_VERSION, DatasetError
from calibrationless.dataset.images import CODECS, DEFAULT_CODEC, DEFAULT_QUALITY, ImageCodec
from controller.collect import (
    COLLECTION_KIND,
    CollectConfig,
    CollectError,
    CollectionDevices,
    Collector,
    CollectReport,
)
from controller.placement import COLLECT_PLACEMENTS
from controller.registration import from_profile
from drivers.base import DeviceError, MonotonicClock
from drivers.profile import ProfileError, load_profile
from sim_devices.paired_render import use_parallel_rendering
from tools.cli_options import add_devices_argument
from tools.logsetup import init_logging
from tools.profile_args import add_set_option, profile_overrides
from tools.scoring import TruthScore, registration_score, sim_truth, true_contacts, true_instance
from viewer.cli import add_viewer_arguments, check_viewer_arguments, open_viewer
from viewer.rerun_logger import ViewerUnavailable

PROG = "collect-rp"
log = logging.getLogger(PROG)

INSTANCE_FILE = "robot_instance.json"
# The fault set, applied with --faults (rates per frame / byte). The scheduled crash and
# bus-off are placed after the placer's calibration (about 18 s of clock time) at fractions of the
# expected collection time.
FAULT_RATES = {"can_frame_loss": 0.05, "serial_corrupt_byte_rate": 0.01, "camera_drop_rate": 0.05}
CALIBRATION_S = 20.0
EXPECTED_CLOCK_S_PER_SAMPLE = 1.1
BUS_OFF_DURATION_S = 0.3


class UsageError(ValueError):
    pass


def fault_options(samples: int, start_s: float = CALIBRATION_S) -> dict:
    """The ``[sim.faults]`` tables of the issue's fault set for a collection of ``samples``."""
    span = max(4.0, EXPECTED_CLOCK_S_PER_SAMPLE * samples)
    crash_at = round(start_s + 0.35 * span, 3)
    bus_off_at = round(start_s + 0.65 * span, 3)
    return {
        "can": {"frame_loss": FAULT_RATES["can_frame_loss"], "bus_off": [[bus_off_at, BUS_OFF_DURATION_S]]},
        "katana": {"corrupt_byte_rate": FAULT_RATES["serial_corrupt_byte_rate"], "crash_at_s": [crash_at]},
        "cameras": {"drop_rate": FAULT_RATES["camera_drop_rate"]},
    }


# --------------------------------------------------------------------------------------------------
# arguments


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    add_devices_argument(ap.add_mutually_exclusive_group(), default=None, old=("--profile",))
    add_set_option(ap)
    ap.add_argument("--samples", type=int, default=None, help="number of accepted samples to store")
    ap.add_argument("--out", type=Path, required=True, help="dataset folder (created; with --resume: continued)")
    ap.add_argument("--rps", type=int, default=None, help="reference points (default: samples / poses-per-rp)")
    ap.add_argument("--poses-per-rp", type=int, default=10, help="humanoid poses per reference point (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the RP plan and the poses (default 0)")
    ap.add_argument("--placement", choices=COLLECT_PLACEMENTS, default="coverage",
                    help="coverage: low-discrepancy spread (default); random: uniform, as the paper; active: a "
                         "coverage seed set, then batches where the localiser (retrained as samples arrive) is "
                         "least sure, weighted by the reach demand")
    ap.add_argument("--active-seed-rps", type=int, default=None,
                    help=f"with --placement active: coverage RPs before the first model (default "
                         f"{ActiveSettings.seed_rps})")
    ap.add_argument("--active-batch", type=int, default=None,
                    help=f"with --placement active: RPs chosen per retrain (default {ActiveSettings.batch_rps})")
    ap.add_argument("--instance-seed", type=int, default=None,
                    help="simulated robot instance (and fault streams) drawn from this seed (default: the profile's)")
    ap.add_argument("--faults", action="store_true",
                    help="simulation: CAN frame loss 5%%, serial corruption 1%%, camera drops 5%%, one placer crash, "
                         "one bus-off period")
    ap.add_argument("--renderer", choices=("auto", "tiny", "egl"), default=None,
                    help="simulation: renderer (default: the profile's)")
    ap.add_argument("--parallel-render", action="store_true",
                    help="simulation: render the right eye in a worker process (faster with two free cores)")
    ap.add_argument("--realtime", action="store_true", help="pace a simulated run to the wall clock")
    ap.add_argument("--resume", action="store_true", help="continue the collection in --out")
    ap.add_argument("--keep-images", action="store_true",
                    help="store each accepted sample's stereo pair beside samples.csv (images/, one stream per eye)")
    ap.add_argument("--image-codec", choices=tuple(CODECS), default=DEFAULT_CODEC,
                    help=f"with --keep-images: compression (default {DEFAULT_CODEC}; png and webp-lossless are "
                         f"lossless)")
    ap.add_argument("--image-quality", type=int, default=DEFAULT_QUALITY,
                    help=f"with --keep-images: quality 1..100 of the lossy codecs (default {DEFAULT_QUALITY})")
    ap.add_argument("--control-rate", type=float, default=None, help="trajectory set points per second (default 20)")
    ap.add_argument("--learn", action="store_true",
                    help="train the localiser while collecting (OUT/model.online.json, updated after every RP)")
    ap.add_argument("--learn-recipe", default="edge-ensemble", help="recipe learnt online (default edge-ensemble)")
    ap.add_argument("--learn-heldout", type=Path, default=None,
                    help="a dataset folder scored after every update (held-out MAE curve, OUT/online_mae.png)")
    ap.add_argument("--render-canvas", choices=("full", "camera"), default=None,
                    help="simulation: render canvas (full: the default; camera: no more pixels than the camera has, "
                         "about 40%% less rendering, detections move by up to 0.3 px)")
    add_viewer_arguments(ap)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def active_settings(args: argparse.Namespace) -> ActiveSettings:
    """The active choice's settings from the options (refused with any placement but active)."""
    given = {k: v for k, v in (("seed_rps", args.active_seed_rps), ("batch_rps", args.active_batch))
             if v is not None}
    if given and args.placement != "active":
        raise UsageError("--active-seed-rps and --active-batch apply to --placement active only")
    try:
        return ActiveSettings.from_dict(given)
    except ActiveError as exc:
        raise UsageError(str(exc).replace("seed_rps", "--active-seed-rps").replace("batch_rps", "--active-batch")) \
            from None


def _check_out(out: Path, resume: bool) -> dict | None:
    """Refuse what cannot work before any device is opened; returns the stored meta on resume."""
    meta_path = out / "meta.json"
    csv_path = out / "samples.csv"
    if resume:
        if not csv_path.is_file() or not meta_path.is_file():
            raise UsageError(f"{out}: nothing to resume (samples.csv and meta.json needed)")
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise UsageError(f"{meta_path}: not valid JSON ({exc})") from None
        if not isinstance(meta, dict) or meta.get("schema_version") != SCHEMA_VERSION:
            got = meta.get("schema_version") if isinstance(meta, dict) else None
            raise UsageError(f"{meta_path}: schema_version {got!r}, this toolkit writes {SCHEMA_VERSION}")
        if meta.get("kind") != COLLECTION_KIND:
            raise UsageError(f"{meta_path}: not a reference-point collection (kind {meta.get('kind')!r})")
        if not os.access(out, os.W_OK) or not os.access(csv_path, os.W_OK):
            raise UsageError(f"{out}: output folder is not writable")
        return meta
    if csv_path.exists() and csv_path.stat().st_size > 0:
        if meta_path.is_file():
            try:
                version = json.loads(meta_path.read_text()).get("schema_version")
            except (OSError, ValueError, AttributeError):
                version = None
            if version != SCHEMA_VERSION:
                raise UsageError(f"{meta_path}: a dataset of schema_version {version!r} is there (this toolkit writes "
                                 f"{SCHEMA_VERSION}); choose another folder")
        raise UsageError(f"{csv_path}: already holds samples (use --resume, or another folder)")
    probe_dir = out
    while not probe_dir.exists():
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir() or not os.access(probe_dir, os.W_OK | os.X_OK):
        raise UsageError(f"{out}: output folder is not writable")
    return None


# --------------------------------------------------------------------------------------------------
# simulation-only helpers (the loop never sees these)


def _pacer(clock: Any):
    """A clock listener that keeps simulated time from running ahead of the wall clock."""
    wall = MonotonicClock()
    t0, w0 = clock.now(), wall.now()

    def pace(t_s: float) -> None:
        ahead = (t_s - t0) - (wall.now() - w0)
        if ahead > 0:
            wall.sleep(ahead)

    return pace


# --------------------------------------------------------------------------------------------------
# running


class _Bar:
    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="sample", desc="collect", dynamic_ncols=True)
        self.n = initial

    def __call__(self, rep: CollectReport) -> None:
        if self.bar is None:
            return
        if rep.samples > self.n:
            self.bar.update(rep.samples - self.n)
            self.n = rep.samples
        acc = rep.counts.accepted / rep.counts.attempts if rep.counts.attempts else 0.0
        self.bar.set_postfix(acc=f"{acc:.0%}", avoided=rep.counts.collisions_avoided, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def open_devices(profile_arg: str | Path, sim: dict | None) -> Any:
    from drivers.workcell import open_workcell

    return open_workcell(profile_arg, sim_options=sim or None)


def measured_placer_base(wc: Any) -> tuple[np.ndarray, str]:
    """The placer base transform to use: the profile's measured ``[placer_base]`` (simulated or not;
    the simulator's true base is never used)."""
    return np.asarray(wc.profile.root_T_placer_base, dtype=float).copy(), "profile [placer_base]"


def print_summary(rep: CollectReport, extra: dict, setup_s: float) -> None:
    split = rep.time_split_s
    core = {k: split.get(k, 0.0) for k in ("moving", "rendering", "bus", "detection")}
    other = max(0.0, rep.wall_s - sum(core.values()))
    rate = rep.new_samples / rep.wall_s if rep.wall_s > 0 else 0.0
    rows = [
        ("dataset", str(rep.folder)),
        ("samples", f"{rep.samples} of {rep.samples_target} ({rep.new_samples} this run, {rate:.2f}/s)"),
        ("reference points", str(rep.reference_points)),
        ("attempts", f"{rep.counts.attempts} ({rep.acceptance:.0%} accepted)"),
        ("moves", f"{rep.counts.moves} ({rep.counts.placer_moves} with the placer)"),
        ("guard", f"{rep.counts.plans_rejected} of {rep.counts.plans_checked} plans rejected "
                  f"({rep.guard_rejected_share:.1%}), collisions avoided {rep.counts.collisions_avoided}, "
                  f"retreats {rep.counts.retreats}"),
        ("device faults", f"{rep.counts.device_faults} (recoveries {rep.counts.recoveries})"),
        ("rejected", ", ".join(f"{k} {v}" for k, v in rep.rejections.items()) or "none"),
        ("time split", ", ".join(f"{k} {v:.1f} s" for k, v in core.items()) + f", other {other:.1f} s"),
        ("wall time", f"{rep.wall_s:.1f} s (+ {setup_s:.1f} s set-up), clock {rep.clock_s:.1f} s"),
    ]
    rows += [(k, str(v)) for k, v in extra.items()]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")


def run(args: argparse.Namespace) -> int:
    stored = _check_out(args.out, args.resume)
    rec = dict(stored.get("collect_rp", {})) if stored else {}
    if args.resume:
        profile_arg: str | Path = rec.get("profile") or "sim"
        instance_seed = rec.get("instance_seed")
        faults = bool(rec.get("faults", False))
        renderer = rec.get("renderer_option")
        given = args.devices
        if given is not None and str(given) != str(profile_arg):
            log.warning("resuming with the recorded device profile %s (not %s)", profile_arg, given)
    else:
        if args.samples is None:
            raise UsageError("--samples is required (unless --resume)")
        if args.samples < 1:
            raise UsageError(f"--samples must be >= 1 (got {args.samples})")
        if args.rps is not None and not 1 <= args.rps <= args.samples:
            raise UsageError(f"--rps must be within 1..samples (got {args.rps})")
        if args.poses_per_rp < 1:
            raise UsageError(f"--poses-per-rp must be >= 1 (got {args.poses_per_rp})")
        profile_arg = str(args.devices or "sim")
        instance_seed, faults, renderer = args.instance_seed, args.faults, args.renderer
        active = active_settings(args)
    profile = load_profile(profile_arg, overrides=profile_overrides(args))
    sim: dict | None = None
    if profile.simulated:
        sim = {}
        if instance_seed is not None:
            sim["seed"] = int(instance_seed)
        if renderer is not None:
            sim["renderer"] = renderer
        if faults:
            samples = int(args.samples if args.samples is not None else stored.get("collection", {})
                          .get("config", {}).get("samples", 100))
            sim["faults"] = fault_options(samples)
    elif faults or instance_seed is not None or renderer is not None or args.parallel_render:
        raise UsageError(f"profile {profile.name!r} is not simulated: --faults, --instance-seed, --renderer and "
                         f"--parallel-render apply to simulated profiles only")

    check_viewer_arguments(args)
    if getattr(args, "render_canvas", None) is not None:
        if not profile.simulated:
            raise UsageError(f"profile {profile.name!r} is not simulated: --render-canvas applies to simulated "
                             f"profiles only")
        sim = {**(sim or {}), "render_canvas": args.render_canvas}
    keep = None
    if args.keep_images:
        try:
            keep = ImageCodec(args.image_codec, args.image_quality)
        except DatasetError as exc:
            raise UsageError(f"--image-codec/--image-quality: {exc}") from None
    t_setup = time.perf_counter()
    wc = open_devices(profile, sim)
    parallel = None
    try:
        if args.realtime and callable(getattr(wc.clock, "add_listener", None)):
            wc.clock.add_listener(_pacer(wc.clock))
        wc.activate()
        if args.parallel_render:
            parallel = use_parallel_rendering(wc)
        base, base_source = measured_placer_base(wc)
        wc.root_T_placer_base = base
        registration = from_profile(base, base_source)
        devices = CollectionDevices.from_workcell(wc)
        score = TruthScore(sim_truth(wc), base) if wc.host is not None else None
        meta: dict[str, Any] = {
            "placer_base_source": base_source,
            "registration": registration.to_meta(),
            "collect_rp": {"profile": str(profile_arg), "instance_seed": instance_seed, "faults": faults,
                           "renderer_option": renderer, "argv": sys.argv[1:]},
            "faults": (sim or {}).get("faults", {}),
        }
        if wc.host is not None:
            meta["robot_instance"] = {"simulated": True, "seed": getattr(wc.host.options, "seed", None),
                                      "file": INSTANCE_FILE}
            meta["renderer"] = getattr(wc.host.renderer, "renderer", None)
        else:
            meta["robot_instance"] = {"simulated": False, "profile": profile.name}
        config = None
        if not args.resume:
            kw: dict[str, Any] = {"samples": args.samples, "rps": args.rps, "poses_per_rp": args.poses_per_rp,
                                  "seed": args.seed, "placement": args.placement, "active": active}
            if args.control_rate is not None:
                kw["control_rate_hz"] = args.control_rate
            config = CollectConfig(**kw)
        initial = int(stored.get("samples", 0)) if stored else 0
        bar = _Bar(args.samples or int(stored["collection"]["config"]["samples"]), initial, not args.quiet)
        setup_s = time.perf_counter() - t_setup
        learn = None
        if args.learn:
            from calibrationless.dataset import load_dataset
            from tools.learn_online import LearnWhileCollecting

            held = load_dataset(args.learn_heldout) if args.learn_heldout is not None else None
            learn = LearnWhileCollecting(args.out, args.learn_recipe, held)
        observer = None
        try:
            from drivers.description import CollisionModel
            from tools.learn_online import chain

            truth = sim_truth(wc).block_position_root if wc.host is not None else None
            observer = open_viewer(args, PROG, model=CollisionModel.for_profile(devices), sim_truth=truth)
            collector = Collector(devices, config, args.out, resume=args.resume, meta=meta, progress=bar,
                                  on_sample=chain(score, learn), keep_images=keep, observer=observer)
            if observer is not None:
                observer.set_fixed_humanoid(collector.fixed_deg)
            rep = collector.run()
        finally:
            bar.close()
            learned = learn.close() if learn is not None else None
            if observer is not None:
                observer.close()
            if wc.host is not None and (args.out / "meta.json").is_file():
                inst = true_instance(wc)
                (args.out / INSTANCE_FILE).write_text(inst.to_json())
        extra: dict[str, Any] = {}
        if collector.active is not None:
            a = collector.active
            chosen = len(collector.plan) - min(collector.cfg.resolved_rps(), a.settings.seed_rps)
            extra["active choice"] = (f"{a.chooser.model.rounds} rounds over {len(a.pool)} candidates, "
                                      f"{a.cpu_s:.1f} s CPU ({a.cpu_s / max(chosen, 1):.2f} s per chosen RP)")
        if collector.images is not None:
            mb = collector.images.bytes_written / 1e6
            per = mb / rep.new_samples * 1000 if rep.new_samples else 0.0
            codec = collector.images.codec.name
            extra["images kept"] = f"{mb:.1f} MB this run ({per:.1f} MB per 1000 samples, {codec})"
        if wc.host is not None:
            s = score.summary() if score is not None else {}
            extra["label error vs truth (sim)"] = (
                f"median {s['median_mm']:.2f} mm, p95 {s['p95_mm']:.2f} mm, max {s['max_target_error_mm']:.2f} mm"
                if s.get("scored") else "no samples")
            r = registration_score(sim_truth(wc), base)
            extra["registration vs truth (sim)"] = (f"{registration.method}: {r['error_mm']:.2f} mm, "
                                                    f"{r['error_deg']:.2f} deg")
            extra["true contacts (sim)"] = true_contacts(wc.host)
            extra["faults injected (sim)"] = _fault_summary(wc.host.fault_counts())
        if learned is not None:
            from tools.learn_online import describe

            extra["learnt online"] = describe(learned)
        print_summary(rep, extra, setup_s)
        return 0 if rep.complete else 1
    finally:
        if parallel is not None:
            parallel.close()
        wc.close()


def _fault_summary(counts: dict) -> str:
    parts = []
    for emu, kinds in sorted(counts.items()):
        nonzero = {k: v for k, v in kinds.items() if isinstance(v, int | float) and v and (
            "lost" in k or "fault" in k or "corrupt" in k or "crash" in k or "bus_off" in k or "silent" in k)
            and "no_buffer" not in k}
        if nonzero:
            parts.append(f"{emu}: " + ", ".join(f"{k} {v}" for k, v in nonzero.items()))
    return "; ".join(parts) or "none"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    init_logging(args.verbose)
    if not args.verbose:
        # per-event driver and guard messages would break the progress bar; the summary counts them
        for name in ("drivers", "controller", "sim_devices"):
            logging.getLogger(name).setLevel(logging.ERROR)
    try:
        return run(args)
    except (UsageError, ProfileError, CollectError, DeviceError, ValueError, ViewerUnavailable) as exc:
        msg = " ".join(str(exc).split())
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted (resume with --resume --out {args.out})", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
