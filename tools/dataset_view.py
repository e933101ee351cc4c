"""``dataset-view``: show a dataset in the rerun viewer: where its samples are, how wrong a model is there.

Example: ``dataset-view data/rp1 --model out/model.clm --viewer`` (or ``--rrd data/rp1.rrd``). The
stored targets are drawn in 3-D (root frame), coloured by a model's error (blue small, red large)
when ``--model`` is given; on the ``sample`` timeline each sample's kept images (``images/``, if the
dataset keeps them) with its stored detections, its target and the model's estimate.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from calibrationless.dataset import load_dataset
from calibrationless.dataset.format import DatasetError
from calibrationless.dataset.images import ImageStore, has_images
from tools.logsetup import init_logging
from viewer.cli import add_viewer_arguments, check_viewer_arguments
from viewer.rerun_logger import ViewerUnavailable

PROG = "dataset-view"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, help="a dataset folder (or a CSV in the authors' layout)")
    ap.add_argument("--model", type=Path, default=None, help="a localiser model file: colour by its error")
    ap.add_argument("--max-images", type=int, default=2000, help="log the images of at most this many samples")
    add_viewer_arguments(ap)
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def error_colors(err_m: np.ndarray) -> np.ndarray:
    """RGB per sample from blue (no error) to red (the 95th percentile and above)."""
    top = max(float(np.percentile(err_m, 95)), 1e-9)
    s = np.clip(err_m / top, 0.0, 1.0)[:, None]
    return (np.array([40, 90, 230]) * (1 - s) + np.array([230, 40, 40]) * s).astype(np.uint8)


def log_dataset(rec, ds, estimates_m: np.ndarray | None, store: ImageStore | None, max_images: int) -> dict:
    """Log ``ds`` to the recording stream ``rec``; returns what was logged (counts)."""
    import rerun as rr

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    colors = None
    if estimates_m is not None:
        err = np.linalg.norm(estimates_m - ds.targets_m, axis=1)
        colors = error_colors(err)
        rec.log("world/estimates", rr.Points3D(estimates_m, radii=0.002, colors=[(200, 200, 200)]), static=True)
    rec.log("world/targets", rr.Points3D(ds.targets_m, radii=0.004, colors=colors,
                                         labels=[f"sample {int(s)}" for s in ds.sample_id]), static=True)
    images = 0
    for i in range(len(ds)):
        sid = int(ds.sample_id[i])
        rec.set_time("sample", sequence=sid)
        rec.log("world/current", rr.Points3D([ds.targets_m[i]], radii=0.008, colors=[(40, 200, 60)]))
        if estimates_m is not None:
            rec.log("world/current_estimate", rr.Points3D([estimates_m[i]], radii=0.008, colors=[(230, 40, 40)]))
            rec.log("error_mm", rr.Scalars(float(np.linalg.norm(estimates_m[i] - ds.targets_m[i]) * 1e3)))
        for k, eye in enumerate(("left", "right")):
            cx, cy, x, y, w, h = ds.features[i, 6 * k:6 * k + 6]
            if store is not None and images < max_images and sid in store:
                rec.log(f"cameras/{eye}/image", rr.EncodedImage(contents=_as_jpeg(store.image(sid, eye)),
                                                                 media_type="image/jpeg"))
            rec.log(f"cameras/{eye}/detection", rr.Boxes2D(mins=[[x, y]], sizes=[[w, h]], colors=[(40, 200, 60)]))
            rec.log(f"cameras/{eye}/centre", rr.Points2D([[cx, cy]], radii=3, colors=[(40, 200, 60)]))
        if store is not None and images < max_images and sid in store:
            images += 1
    return {"samples": len(ds), "images": images}


def _as_jpeg(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    return buf.tobytes()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    init_logging(args.verbose)
    try:
        if not args.viewer and args.rrd is None:
            raise ValueError("give --viewer (show it now) or --rrd FILE (record it)")
        check_viewer_arguments(args)
        ds = load_dataset(args.dataset)
        estimates = None
        if args.model is not None:
            from calibrationless.runtime import Localiser

            estimates = Localiser.load(args.model, feature_names=ds.feature_names).predict(ds.features)
        store = ImageStore(args.dataset) if args.dataset.is_dir() and has_images(args.dataset) else None
        import rerun as rr

        rec = rr.RecordingStream(PROG)
        if args.rrd is not None:
            rec.save(str(args.rrd))
        if args.viewer:
            rec.spawn()
        counts = log_dataset(rec, ds, estimates, store, args.max_images)
        rec.flush()
    except (DatasetError, ValueError, ViewerUnavailable, OSError) as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    where = f" to {args.rrd}" if args.rrd is not None else ""
    print(f"{PROG}: {counts['samples']} samples, {counts['images']} with images, logged{where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
