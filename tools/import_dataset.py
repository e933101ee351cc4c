"""``import-dataset``: a CSV of another layout into a dataset folder, by a declared column mapping.

    import-dataset FILE --layout icub-red-dot --out DIR
    import-dataset FILE --layout my-layout.toml --out DIR
    import-dataset FILE --columns left_cx_px,left_cy_px,...,x_mm,y_mm,z_mm --target-frame katana --out DIR

``--layout`` is a layout file (TOML or JSON) or a built-in layout's name (``icub-red-dot``: the
authors' 16-column red-dot data; ``icub-katana-boxes``: their 24-column original); the options
override its keys (``--joint-range`` and ``--limits`` add to its tables), or declare a layout
without a file. Every row is checked against the layout
(image values inside the image, centres consistent with boxes, joints in range, 3-D targets); a
file that does not fit is refused in one line naming the row and column. The folder's
``meta.json`` declares the feature set, the targets' frame and the scaling limits.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from calibrationless.dataset import DatasetError
from calibrationless.dataset.format import write_dataset
from calibrationless.dataset.imported import LAYOUTS_DIR, load_layout, read_csv
from tools.logsetup import init_logging

PROG = "import-dataset"
log = logging.getLogger(PROG)


def parse_image_size(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--image-size must be WIDTHxHEIGHT in pixels (e.g. 640x480), got {text!r}") from None
    return w, h


def parse_ranges(items: list[str] | None, option: str) -> dict[str, list[float]] | None:
    """``NAME=LOW,HIGH`` items as a table (None when none were given)."""
    if not items:
        return None
    out = {}
    for item in items:
        name, _, pair = item.partition("=")
        try:
            low, high = (float(v) for v in pair.split(","))
        except ValueError:
            raise ValueError(f"{option} must be NAME=LOW,HIGH (e.g. head_pan=-90,90), got {item!r}") from None
        out[name.strip()] = [low, high]
    return out


def build_parser() -> argparse.ArgumentParser:
    built_in = ", ".join(sorted(f.stem for f in LAYOUTS_DIR.glob("*.toml")))
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("file", type=Path, help="the CSV to import")
    p.add_argument("--layout", default=None, help=f"layout file (.toml/.json) or built-in name ({built_in})")
    p.add_argument("--out", type=Path, required=True, help="the dataset folder to write (must not hold samples)")
    p.add_argument("--name", default=None, help="the layout's name (with --columns; default: the file's stem)")
    p.add_argument("--columns", default=None,
                   help="what each column holds, comma-separated: a feature (left_cx_px, neck_pitch_deg, "
                        "head_pan_rad), x_mm/y_mm/z_mm or x_m/y_m/z_m, rp_id, t_s, or - to ignore it")
    p.add_argument("--header", action=argparse.BooleanOptionalAction, default=None, help="the first row is a header")
    p.add_argument("--delimiter", default=None, help="the column separator (default ,)")
    p.add_argument("--target-frame", default=None, help="the frame the targets are in (root, placer, katana, ...)")
    p.add_argument("--image-size", default=None, help="WIDTHxHEIGHT of the images in pixels (default 640x480)")
    p.add_argument("--scaling", default=None, help="the preset whose limits apply by feature name (paper, authors)")
    p.add_argument("--joint-range", action="append", default=None, metavar="JOINT=LOW,HIGH",
                   help="a joint's plausible range in degrees for the content check (repeatable)")
    p.add_argument("--limits", action="append", default=None, metavar="FEATURE=LOW,HIGH",
                   help="a feature's scaling limits where the preset has none (repeatable)")
    return p


def run(args: argparse.Namespace) -> dict:
    size = parse_image_size(args.image_size)
    if args.layout is None and args.columns is None:
        raise ValueError("give --layout FILE|NAME or --columns ...")
    overrides = {
        "name": args.name or (args.file.stem if args.layout is None else None),
        "columns": [c.strip() for c in args.columns.split(",")] if args.columns is not None else None,
        "header": args.header,
        "delimiter": args.delimiter,
        "target_frame": args.target_frame,
        "image_width_px": size[0] if size else None,
        "image_height_px": size[1] if size else None,
        "scaling": args.scaling,
    }
    layout_file = {} if args.layout is None else None
    for key, table in (("joint_ranges_deg", parse_ranges(args.joint_range, "--joint-range")),
                       ("feature_limits", parse_ranges(args.limits, "--limits"))):
        if table is not None:  # merged into the layout file's table
            if layout_file is None:
                from calibrationless.dataset.imported import read_layout_file

                layout_file = read_layout_file(args.layout)
            overrides[key] = {**layout_file.get(key, {}), **table}
    layout = load_layout(args.layout, **overrides)
    ds = read_csv(args.file, layout)
    write_dataset(args.out, ds, ds.meta)
    return {"samples": len(ds), "reference_points": ds.n_reference_points, "features": list(ds.feature_names),
            "layout": layout.name, "frame": layout.target_frame, "out": str(args.out)}


def main(argv: list[str] | None = None) -> int:
    init_logging()
    args = build_parser().parse_args(argv)
    try:
        summary = run(args)
    except (DatasetError, ValueError, OSError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    print(f"{summary['samples']} samples at {summary['reference_points']} reference points, "
          f"{len(summary['features'])} features (layout {summary['layout']}, targets in the {summary['frame']} frame)")
    print(f"  features: {', '.join(summary['features'])}")
    print(f"  dataset: {summary['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
