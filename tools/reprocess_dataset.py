"""``reprocess-dataset``: recompute a dataset's image features from its kept images with a detector.

Example: ``reprocess-dataset data/rp1 --detector red-block:sat_min=100 --out data/rp1-sat100``. The
source needs ``images/`` (``collect-rp --keep-images``); the new folder has the same samples (those
the detector still finds whole), ids and images, and the new features.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from calibrationless.dataset.format import DatasetError
from calibrationless.dataset.reprocess import DETECTORS, reprocess
from tools.logsetup import init_logging

PROG = "reprocess-dataset"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, help="a dataset folder with kept images")
    ap.add_argument("--detector", default="red-block",
                    help=f"NAME or NAME:key=value,... ({', '.join(DETECTORS)}; keys: the detector's config "
                         f"fields); default red-block")
    ap.add_argument("--out", type=Path, required=True, help="the new dataset folder (must not hold samples)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    init_logging(args.verbose)
    try:
        rep = reprocess(args.dataset, args.out, args.detector, progress=not args.quiet)
    except (DatasetError, ValueError) as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    dropped = ", ".join(f"{k} {v}" for k, v in rep.dropped.items()) or "none"
    print(f"{rep.out}: {rep.samples_out} of {rep.samples_in} samples (dropped: {dropped}); "
          f"largest image-feature change {rep.max_feature_change_px:.3f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
