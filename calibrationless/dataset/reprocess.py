"""Re-detect the object in a dataset's kept images and write the recomputed features as a new dataset.

The image features (the 12 per-eye box values) come from running a detector on each stored stereo
pair; the joint features, targets, ids and diagnostics are copied. Samples whose images are missing
or whose new detection is not whole are left out and counted by reason. The new folder keeps the
sample ids and gets a copy of the kept images (not re-encoded), so it can be reprocessed again.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from calibrationless.dataset.format import DatasetError, DatasetWriter, load_folder
from calibrationless.dataset.images import EYES, ImageStore, ImageStoreWriter
from calibrationless.features import FEATURE_NAMES, TARGET_NAMES
from calibrationless.vision import (
    DetectionStatus,
    Detector,
    MarkerConfig,
    MarkerDetector,
    RedBlockConfig,
    RedBlockDetector,
)

DETECTORS = {"red-block": (RedBlockDetector, RedBlockConfig), "marker": (MarkerDetector, MarkerConfig)}
N_IMAGE_FEATURES = 12


def make_detector(spec: str) -> tuple[Detector, dict]:
    """A detector from ``NAME`` or ``NAME:key=value,key=value`` (the fields of its config), and its
    settings as a dict; ValueError naming the bad part."""
    name, _, opts = spec.partition(":")
    if name not in DETECTORS:
        raise ValueError(f"detector '{name}' unknown ({', '.join(DETECTORS)})")
    cls, cfg_cls = DETECTORS[name]
    types = {f.name: f.type for f in fields(cfg_cls)}
    kw: dict = {}
    for part in filter(None, (p.strip() for p in opts.split(","))):
        key, eq, value = part.partition("=")
        if not eq or key not in types:
            raise ValueError(f"detector '{name}': option '{part}' is not key=value with a key of "
                             f"{', '.join(types)}")
        try:
            kw[key] = float(value) if "float" in str(types[key]) else int(value)
        except ValueError:
            raise ValueError(f"detector '{name}': option '{key}' needs a number (got {value!r})") from None
    cfg = cfg_cls(**kw)
    return cls(cfg), {"name": name, **{f.name: getattr(cfg, f.name) for f in fields(cfg_cls)}}


@dataclass
class ReprocessReport:
    source: Path
    out: Path
    samples_in: int
    samples_out: int
    dropped: dict[str, int] = field(default_factory=dict)
    max_feature_change_px: float = 0.0  # largest |new - old| image feature over the kept samples


def reprocess(src: str | os.PathLike, out: str | os.PathLike, detector_spec: str = "red-block",
              progress: bool = True) -> ReprocessReport:
    src, out = Path(src), Path(out)
    if src.resolve() == out.resolve():
        raise DatasetError(f"{out}: the output folder must differ from the source")
    ds = load_folder(src)
    store = ImageStore(src)
    detector, settings = make_detector(detector_spec)
    meta = {k: v for k, v in ds.meta.items() if k not in ("schema_version", "columns")}
    meta["reprocessed"] = {"from": str(src), "detector": settings, "source_fingerprint": ds.fingerprint()}
    dropped: Counter[str] = Counter()
    max_change = 0.0
    kept = 0
    with DatasetWriter.create(out, meta, tuple(ds.diagnostics)) as writer, \
            ImageStoreWriter.create(out, store.codec) as images:
        for i in tqdm(range(len(ds)), desc="reprocess", unit="sample", disable=not progress):
            sid = int(ds.sample_id[i])
            if sid not in store:
                dropped["no_images"] += 1
                continue
            payloads = {eye: store.payload(sid, eye) for eye in EYES}
            boxes = []
            for eye in EYES:
                det = detector.detect(store.codec.decode(payloads[eye]))
                if det.status is not DetectionStatus.FOUND:
                    dropped[f"{det.status.value}_{eye}"] += 1
                    break
                boxes.extend(det.box)
            else:
                feats = np.concatenate([np.asarray(boxes, dtype=float), ds.features[i, N_IMAGE_FEATURES:]])
                max_change = max(max_change, float(np.max(np.abs(feats[:N_IMAGE_FEATURES]
                                                                  - ds.features[i, :N_IMAGE_FEATURES]))))
                row: dict = {"rp_id": int(ds.rp_id[i]), "t_s": float(ds.t_s[i]),
                             "reachable": None if math.isnan(ds.reachable[i]) else int(ds.reachable[i])}
                row.update(zip(FEATURE_NAMES, feats.tolist(), strict=True))
                row.update(zip(TARGET_NAMES, ds.targets_m[i].tolist(), strict=True))
                row.update({k: float(v[i]) for k, v in ds.diagnostics.items()})
                # images before the row, as the collection writes them
                images.append_encoded(sid, payloads)
                writer.append(row, sample_id=sid)
                kept += 1
        writer.update_meta(samples=kept, reprocessed={**meta["reprocessed"], "dropped": dict(sorted(dropped.items()))})
    if kept == 0:
        raise DatasetError(f"{out}: no sample kept (dropped: {dict(dropped)})")
    return ReprocessReport(src, out, len(ds), kept, dict(sorted(dropped.items())), max_change)
