"""The collection's dataset folder: create it, resume it, and keep its progress in ``meta.json``.

``samples.csv`` holds one whole row per sample (written by :class:`calibrationless.dataset.DatasetWriter`);
``meta.json`` holds the plan and the progress, so a killed collection resumes where it stopped.
"""

from __future__ import annotations

import csv
import importlib.metadata
import json
import logging
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.dataset import DatasetWriter
from calibrationless.dataset.format import DatasetError
from calibrationless.dataset.images import ImageCodec, ImageStoreWriter, has_images
from calibrationless.features import JOINT_NAMES, ScalingLimits
from controller.collect.config import CollectConfig, CollectError
from controller.collect.devices import CollectionDevices
from controller.collect.records import (
    COLLECTION_KIND,
    DIAGNOSTIC_COLUMNS,
    TIME_KEYS,
    CollectCounts,
    Progress,
)
from controller.placement import PlacementError, ReferencePoint, Workspace
from drivers import description as kin

log = logging.getLogger(__name__)

UNITS = {"targets": "m", "features_px": "px", "features_deg": "deg", "t_s": "s (collecting clock)",
         "skew_s": "s", "encoder_age_s": "s", "humanoid_motion_deg": "deg", "placer_motion_deg": "deg",
         "placer_error_deg": "deg", "target_vs_plan_m": "m", "left_area_px": "px^2", "right_area_px": "px^2"}


def collection_scaling(limits: Mapping[str, Any], workspace: Workspace, image_size_px: tuple[int, int],
                       name: str, target_margin_m: float = 0.05) -> ScalingLimits:
    """Fixed scaling limits for collected data: the image size, the profile's joint limits, and the
    reference-point workspace plus a margin (the paper's Table I, for this robot)."""
    w, h = image_size_px
    img = (w, h, w, h, w, h)
    fmin, fmax = [], []
    for j in JOINT_NAMES:
        lim = limits.get(j)
        lo, hi = (lim.min_deg, lim.max_deg) if lim is not None else kin.HUMANOID_JOINT_LIMITS_DEG[j]
        fmin.append(float(lo))
        fmax.append(float(hi))
    return ScalingLimits(
        name=name,
        feature_min=(0.0,) * 12 + tuple(fmin),
        feature_max=tuple(float(v) for v in img * 2) + tuple(fmax),
        target_min_m=tuple(v - target_margin_m for v in workspace.min_m),  # type: ignore[arg-type]
        target_max_m=tuple(v + target_margin_m for v in workspace.max_m),  # type: ignore[arg-type]
    )


def config_from_folder(folder: Path, given: CollectConfig | None) -> CollectConfig:
    """The configuration a folder was collected with (the one to resume it with)."""
    meta_path = folder / "meta.json"
    if not (folder / "samples.csv").is_file() or not meta_path.is_file():
        raise CollectError(f"{folder}: nothing to resume (samples.csv and meta.json needed)")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as exc:
        raise CollectError(f"{meta_path}: cannot resume ({exc})") from None
    coll = meta.get("collection") if isinstance(meta, dict) else None
    if not isinstance(meta, dict) or meta.get("kind") != COLLECTION_KIND or not isinstance(coll, dict) \
            or "config" not in coll:
        raise CollectError(f"{meta_path}: not a reference-point collection (no collection plan to resume)")
    cfg = CollectConfig.from_dict(coll["config"])
    if given is not None and given.to_dict() != cfg.to_dict():
        log.warning("resuming with the configuration stored in %s (the one given differs)", meta_path)
    return cfg


def open_images(folder: Path, writer: DatasetWriter, keep_images: ImageCodec | None) -> ImageStoreWriter | None:
    """The image store beside the samples: resumed (kept consistent with the CSV) whenever the
    folder has one, created when ``keep_images`` asks for one."""
    try:
        if has_images(folder):
            if keep_images is None:
                log.info("%s keeps images: the resumed collection keeps them too", folder)
            return ImageStoreWriter.resume(folder, writer.next_sample_id)
        if keep_images is not None:
            if writer.rows:
                log.warning("%s: images kept from sample %d on (the earlier ones have none)", folder,
                            writer.next_sample_id)
            return ImageStoreWriter.create(folder, keep_images)
    except DatasetError as exc:
        raise CollectError(str(exc)) from None
    return None


def base_meta(cfg: CollectConfig, dev: CollectionDevices, workspace: Workspace, max_skew_s: float,
              plan_rps: list[ReferencePoint], quotas: list[int], extra_meta: Mapping[str, Any]) -> dict:
    """``meta.json`` of a new collection: frames, units, scaling, devices, tolerances, the plan."""
    scaling = collection_scaling(dev.limits, workspace, dev.image_size_px, name=f"{dev.profile_name}-collect",
                                 target_margin_m=cfg.scaling_margin_m)
    return {
        "kind": COLLECTION_KIND,
        "frame": "root",
        "units": dict(UNITS),
        "frames": {"targets": "humanoid root (iCub root = CSWorld): x backward, y right, z up",
                   "target_from": "placer motors (serial) through nominal Katana FK and root_T_placer_base",
                   "root_T_placer_base": np.asarray(dev.root_T_placer_base).tolist()},
        "label_frame": "root",
        "registration": {"method": "profile", "source": "root_T_placer_base of the devices",
                         "root_T_placer_base": np.asarray(dev.root_T_placer_base).tolist()},
        "scaling": scaling.to_dict(),
        "seed": cfg.seed,
        "software_version": software_version(),
        "device_profile": {"name": dev.profile_name, "model": dev.model, "placer_model": dev.placer_model,
                           "limits": {n: limit_dict(v) for n, v in dev.limits.items()}},
        "tolerances": {"max_skew_s": max_skew_s, "max_encoder_age_s": cfg.max_encoder_age_s,
                       "still_tolerance_deg": cfg.still_tolerance_deg,
                       "placer_tolerance_deg": cfg.placer_tolerance_deg},
        **extra_meta,
        "collection": {
            "config": cfg.to_dict(),
            "plan": [rp.to_dict() for rp in plan_rps],
            "quotas": list(quotas),
            "workspace": workspace.to_dict(),
            "progress": Progress().to_dict(),
            "status": "running",
        },
        "rejections": {},
        "counts": CollectCounts().to_dict(),
        "time_split_s": dict.fromkeys(TIME_KEYS, 0.0),
    }


def create_store(folder: Path, meta: dict) -> DatasetWriter:
    try:
        return DatasetWriter.create(folder, meta, DIAGNOSTIC_COLUMNS)
    except DatasetError as exc:
        raise CollectError(str(exc)) from None


@dataclass
class ResumedStore:
    """A collection folder opened to go on: its writer, plan and progress, and what it counted."""

    writer: DatasetWriter
    plan: list[ReferencePoint]
    quotas: list[int]
    progress: Progress
    counts: CollectCounts
    rejections: Counter[str]
    time_split_s: Mapping[str, float] | None
    session: int


def resume_store(folder: Path) -> ResumedStore:
    """Open a folder to resume: the plan and progress from ``meta.json``, advanced by the rows
    written after the last progress update; ``counts.resumes`` counts this resume."""
    try:
        writer = DatasetWriter.resume(folder)
    except DatasetError as exc:
        raise CollectError(str(exc)) from None
    meta = writer.meta
    coll = meta["collection"]
    try:
        plan_rps = [ReferencePoint.from_dict(d) for d in coll["plan"]]
        quotas = [int(q) for q in coll["quotas"]]
        prog = Progress(**{k: int(v) for k, v in coll.get("progress", {}).items()})
    except (KeyError, TypeError, ValueError, PlacementError) as exc:
        writer.close()
        raise CollectError(f"{folder / 'meta.json'}: collection plan is damaged ({exc})") from None
    missing = [c for c in DIAGNOSTIC_COLUMNS if c not in writer.header]
    if missing:
        writer.close()
        raise CollectError(f"{folder / 'samples.csv'}: not written by this collection loop "
                           f"(no columns {missing})")
    counts = CollectCounts.from_dict(meta.get("counts", {}))
    counts.resumes += 1
    rejections = Counter({k: int(v) for k, v in meta.get("rejections", {}).items()})
    rows = read_rows(folder, writer.header)
    session = max([int(coll.get("session", 0))] + [int(float(r["session"])) for r in rows]) + 1
    counts.accepted = len(rows)
    # rows written after the last progress update advance the progress
    at_rp = [r for r in rows if int(r["rp_id"]) == plan_rps[min(prog.rp_index, len(plan_rps) - 1)].rp_id]
    if prog.rp_index < len(plan_rps) and at_rp:
        prog.accepted_at_rp = len(at_rp)
        prog.attempt = max(prog.attempt, max(int(float(r["pose_attempt"])) for r in at_rp) + 1)
    log.info("resuming %s: %d samples stored, at RP %d attempt %d", folder, len(rows), prog.rp_index,
             prog.attempt)
    return ResumedStore(writer, plan_rps, quotas, prog, counts, rejections, meta.get("time_split_s"), session)


def write_progress(writer: DatasetWriter, prog: Progress, session: int, rejections: Mapping[str, int],
                   counts: CollectCounts, time_split_s: Mapping[str, float], status: str | None = None) -> None:
    """The progress, counts and time split into ``meta.json`` (``status``: "complete" / "stopped")."""
    coll = dict(writer.meta["collection"])
    coll["progress"] = prog.to_dict()
    coll["session"] = session
    if status is not None:
        coll["status"] = status
    writer.update_meta(
        collection=coll,
        rejections=dict(sorted(rejections.items())),
        counts=counts.to_dict(),
        time_split_s={k: round(v, 6) for k, v in time_split_s.items()},
        samples=writer.rows,
    )


def write_plan(writer: DatasetWriter, plan_rps: Sequence[ReferencePoint], quotas: Sequence[int],
               active: Mapping[str, Any] | None = None) -> None:
    """A grown plan (placement ``active``) into ``meta.json``, with the chooser's figures."""
    coll = dict(writer.meta["collection"])
    coll["plan"] = [rp.to_dict() for rp in plan_rps]
    coll["quotas"] = [int(q) for q in quotas]
    if active is not None:
        coll["active"] = dict(active)
    writer.update_meta(collection=coll)


def software_version() -> str:
    try:
        return importlib.metadata.version("calibrationless")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def limit_dict(lim: Any) -> dict:
    return {k: float(getattr(lim, k)) for k in ("min_deg", "max_deg", "max_speed_deg_s", "max_accel_deg_s2",
                                                "max_jerk_deg_s3") if hasattr(lim, k)}


def read_rows(folder: Path, header: Sequence[str]) -> list[dict[str, str]]:
    with (folder / "samples.csv").open(newline="") as fh:
        reader = csv.reader(fh)
        next(reader, None)
        return [dict(zip(header, row, strict=False)) for row in reader if row]
