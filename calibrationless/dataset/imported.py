"""A CSV of another layout read into a ``Dataset`` by a declared column mapping (a ``Layout``).

A layout (a small TOML or JSON file, or the same keys as options) names what each column is: a
feature (``left_cx_px``, ``neck_pitch_deg``, ``head_pan_rad``), a target axis with its unit
(``x_mm`` or ``x_m``), ``rp_id``, ``t_s``, or ``-`` (ignored); the targets' frame, the image size,
the scaling preset and the plausible joint ranges. The content is checked against it, not just
the width: image values inside the image, centres consistent with boxes, joints in their ranges,
targets that vary in 3-D within a workcell. A file that does not fit is refused in one line naming
its first offending row and column. Built-in layouts live in ``calibrationless/dataset/layouts/``.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibrationless.dataset.format import Dataset, DatasetError, csv_rows, parse_decimal
from calibrationless.dataset.original import JOINT_MARGIN_DEG, JOINT_RANGES_BY_NAME
from calibrationless.dataset.splits import rp_ids_from_targets
from calibrationless.features import (
    IMAGE_HEIGHT_PX,
    IMAGE_WIDTH_PX,
    TARGET_NAMES,
    FeatureSet,
    FeatureSpec,
    ScalingLimits,
    preset,
)

LAYOUTS_DIR = Path(__file__).with_name("layouts")
SKIP = "-"
TARGET_UNITS = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS = {"deg": 1.0, "rad": 180.0 / math.pi}
EDGE_TOLERANCE_PX = 1.0
CENTRE_TOLERANCE_PX = 1.0
MIN_TARGET_SPAN_M = 0.010  # reference points a placer visits differ by more than this on every axis
MAX_TARGET_M = 10.0  # no reference point of a workcell lies farther from its frame's origin
_KEYS = {"name", "description", "header", "delimiter", "columns", "target_frame", "image_width_px",
         "image_height_px", "scaling", "joint_ranges_deg", "feature_limits", "target_min_m", "target_max_m"}


@dataclass(frozen=True)
class Column:
    """One file column: what it holds (``role``: feature, target, rp_id, t_s or skip), the name it is
    stored under, and the factor from its unit to the stored one (mm -> m, rad -> deg)."""

    index: int
    entry: str
    role: str
    name: str = ""
    factor: float = 1.0


@dataclass(frozen=True)
class Layout:
    name: str
    columns: tuple[Column, ...]
    feature_set: FeatureSet
    target_frame: str
    target_unit: str
    header: bool = False
    delimiter: str = ","
    scaling: ScalingLimits | None = None
    joint_ranges_deg: dict[str, tuple[float, float]] = field(default_factory=dict)
    source: str = ""
    header_names: tuple[str, ...] | None = None  # a mapping by the file's header names

    @property
    def n_columns(self) -> int:
        return len(self.columns)


def _fail(source: str, what: str) -> LayoutError:
    return LayoutError(f"{source}: {what}")


class LayoutError(DatasetError):
    """A layout declaration that is malformed or does not describe a usable dataset."""


def _column(source: str, index: int, entry) -> Column:
    if not isinstance(entry, str) or not entry.strip():
        raise _fail(source, f"column {index}: expected a name (a feature, x_mm/x_m..., rp_id, t_s or '-')")
    entry = entry.strip()
    if entry == SKIP:
        return Column(index, entry, "skip")
    if entry in ("rp_id", "t_s"):
        return Column(index, entry, entry, entry)
    axis, _, unit = entry.partition("_")
    if axis in ("x", "y", "z") and unit in TARGET_UNITS:
        return Column(index, entry, "target", f"{axis}_m", TARGET_UNITS[unit])
    stem, _, unit = entry.rpartition("_")
    if unit in ANGLE_UNITS and stem:
        spec = FeatureSpec.encoder(stem)
        return Column(index, entry, "feature", spec.name, ANGLE_UNITS[unit])
    try:
        spec = FeatureSpec.from_name(entry)
    except ValueError as exc:
        raise _fail(source, f"column {index} '{entry}': {exc}, nor a target x_mm/x_m..., rp_id, t_s or '-'") from None
    return Column(index, entry, "feature", spec.name)


def _pair(source: str, key: str, value) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not value[1] > value[0]):
        raise _fail(source, f"'{key}' must be [low, high] with high > low, got {value!r:.60}")
    return float(value[0]), float(value[1])


def _triple(source: str, key: str, value) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
        raise _fail(source, f"'{key}' must be three numbers (metres), got {value!r:.60}")
    return float(value[0]), float(value[1]), float(value[2])


def _scaling(source: str, d: dict, fs: FeatureSet) -> ScalingLimits:
    """The limits of each feature: ``feature_limits`` where given, else the preset's by name."""
    base_name = d.get("scaling", "paper")
    try:
        base = preset(str(base_name))
    except ValueError as exc:
        raise _fail(source, f"'scaling': {exc}") from None
    own = d.get("feature_limits", {})
    if not isinstance(own, dict):
        raise _fail(source, "'feature_limits' must be a table of name = [low, high]")
    unknown = [k for k in own if k not in fs.names]
    if unknown:
        raise _fail(source, f"'feature_limits' names {', '.join(unknown)}, which no column holds")
    index = {n: i for i, n in enumerate(base.feature_names)}
    lows, highs = [], []
    for name in fs.names:
        if name in own:
            lo, hi = _pair(source, f"feature_limits.{name}", own[name])
        elif name in index:
            lo, hi = base.feature_min[index[name]], base.feature_max[index[name]]
        else:
            raise _fail(source, f"feature '{name}' has no scaling limits in preset '{base.name}': "
                                f"give them in [feature_limits] ({name} = [low, high])")
        lows.append(lo)
        highs.append(hi)
    tmin = _triple(source, "target_min_m", d["target_min_m"]) if "target_min_m" in d else base.target_min_m
    tmax = _triple(source, "target_max_m", d["target_max_m"]) if "target_max_m" in d else base.target_max_m
    own_name = base.name if not own and "target_min_m" not in d and "target_max_m" not in d else str(d["name"])
    try:
        return ScalingLimits(own_name, tuple(lows), tuple(highs), tmin, tmax, feature_names=fs.names, feature_set=fs)
    except ValueError as exc:
        raise _fail(source, str(exc)) from None


def layout_from_dict(d: dict, source: str = "layout") -> Layout:
    """A ``Layout`` from its declaration (the keys of a layout file); LayoutError naming the bad key."""
    if not isinstance(d, dict):
        raise _fail(source, "a layout is a table of keys")
    unknown = sorted(set(d) - _KEYS)
    if unknown:
        raise _fail(source, f"unknown keys {', '.join(unknown)} (known: {', '.join(sorted(_KEYS))})")
    name = d.get("name")
    if not isinstance(name, str) or not name:
        raise _fail(source, "'name' (a string) is required")
    header = d.get("header", False)
    if not isinstance(header, bool):
        raise _fail(source, "'header' must be true or false")
    width, height = d.get("image_width_px", IMAGE_WIDTH_PX), d.get("image_height_px", IMAGE_HEIGHT_PX)
    for key, v in (("image_width_px", width), ("image_height_px", height)):
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
            raise _fail(source, f"'{key}' must be a positive number of pixels")
    raw = d.get("columns")
    header_names = None
    if isinstance(raw, dict):  # header name -> entry: the file's header row says where each column is
        if not header:
            raise _fail(source, "'columns' as a table (header name = entry) needs header = true")
        header_names = tuple(str(k) for k in raw)
        raw = list(raw.values())
    if not isinstance(raw, list) or not raw:
        raise _fail(source, "'columns' must be a non-empty list (one entry per column) or a table")
    columns = tuple(_column(source, i, e) for i, e in enumerate(raw))
    seen: dict[str, int] = {}
    for c in columns:
        if c.role != "skip" and c.name in seen:
            raise _fail(source, f"columns {seen[c.name]} and {c.index} both hold '{c.name}'")
        seen[c.name] = c.index
    targets = [c for c in columns if c.role == "target"]
    if sorted(c.name for c in targets) != sorted(TARGET_NAMES):
        raise _fail(source, "the columns must hold the target's three axes (x_mm, y_mm, z_mm or x_m, y_m, z_m)")
    units = {c.entry.partition("_")[2] for c in targets}
    if len(units) != 1:
        raise _fail(source, f"the target axes mix units ({', '.join(sorted(units))})")
    feats = [c for c in columns if c.role == "feature"]
    if not feats:
        raise _fail(source, "no column holds a feature")
    try:
        fs = FeatureSet(name, tuple(FeatureSpec.from_name(c.name) for c in feats), float(width), float(height))
    except ValueError as exc:
        raise _fail(source, str(exc)) from None
    ranges = {j: JOINT_RANGES_BY_NAME[j] for j in fs.joints if j in JOINT_RANGES_BY_NAME}
    declared = d.get("joint_ranges_deg", {})
    if not isinstance(declared, dict):
        raise _fail(source, "'joint_ranges_deg' must be a table of joint = [low, high]")
    for joint, pair in declared.items():
        if joint not in fs.joints:
            raise _fail(source, f"'joint_ranges_deg' names '{joint}', which no column holds")
        ranges[joint] = _pair(source, f"joint_ranges_deg.{joint}", pair)
    lacking = [j for j in fs.joints if j not in ranges]
    if lacking:
        raise _fail(source, f"joints {', '.join(lacking)} have no known range: declare them in [joint_ranges_deg] "
                            "(joint = [low, high] in degrees)")
    frame = d.get("target_frame")
    if not isinstance(frame, str) or not frame:
        raise _fail(source, "'target_frame' (the frame the targets are in, e.g. root or katana) is required")
    delimiter = d.get("delimiter", ",")
    if not isinstance(delimiter, str) or len(delimiter) != 1:
        raise _fail(source, "'delimiter' must be one character")
    return Layout(name=name, columns=columns, feature_set=fs, target_frame=frame, target_unit=units.pop(),
                  header=header, delimiter=delimiter, scaling=_scaling(source, d, fs), joint_ranges_deg=ranges,
                  source=source, header_names=header_names)


def read_layout_file(path: str | os.PathLike) -> dict:
    """The keys of a layout file (``.toml`` or ``.json``), or of a built-in layout by name."""
    p = Path(path)
    if not p.exists() and not p.suffix and (LAYOUTS_DIR / f"{p.name}.toml").is_file():
        p = LAYOUTS_DIR / f"{p.name}.toml"
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        known = ", ".join(sorted(f.stem for f in LAYOUTS_DIR.glob("*.toml")))
        raise LayoutError(f"{p}: no such layout file (built-in layouts: {known})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LayoutError(f"{p}: cannot read ({exc})") from None
    try:
        return json.loads(text) if p.suffix == ".json" else tomllib.loads(text)
    except json.JSONDecodeError as exc:
        raise LayoutError(f"{p}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except tomllib.TOMLDecodeError as exc:
        raise LayoutError(f"{p}: not valid TOML ({exc})") from None


def load_layout(path: str | os.PathLike, **overrides) -> Layout:
    """A layout file (or built-in name) with ``overrides`` (keys of the file, None: keep) applied."""
    d = read_layout_file(path) if path is not None else {}
    d.update({k: v for k, v in overrides.items() if v is not None})
    return layout_from_dict(d, str(path) if path is not None else "layout options")


def _bind_header(path: Path, layout: Layout, header: list[str]) -> Layout:
    """Columns by the file's header names: their positions in this file."""
    if layout.header_names is None:
        if len(header) != layout.n_columns:
            raise DatasetError(f"{path}:1: {len(header)} columns, the layout '{layout.name}' declares "
                               f"{layout.n_columns}")
        return layout
    where = {h.strip(): i for i, h in enumerate(header)}
    lacking = [h for h in layout.header_names if h not in where]
    if lacking:
        raise DatasetError(f"{path}:1: header lacks the columns {', '.join(lacking)} of layout '{layout.name}'")
    by_pos = {where[h]: c for h, c in zip(layout.header_names, layout.columns, strict=True)}
    cols = tuple(Column(i, by_pos[i].entry, by_pos[i].role, by_pos[i].name, by_pos[i].factor) if i in by_pos
                 else Column(i, header[i], "skip") for i in range(len(header)))
    return Layout(**{**layout.__dict__, "columns": cols, "header_names": None})


def _content_problems(layout: Layout, arr: np.ndarray) -> list[tuple[int, np.ndarray, str]]:
    """(file column, rows whose value does not fit the layout, why) per check; the targets' spread is
    checked as a whole elsewhere."""
    fs = layout.feature_set
    feature_cols = {c.name: c for c in layout.columns if c.role == "feature"}
    col_of = {n: c.index for n, c in feature_cols.items()}
    width, height = fs.image_width_px, fs.image_height_px
    tol = EDGE_TOLERANCE_PX
    out: list[tuple[int, np.ndarray, str]] = []

    def flag(name: str, bad: np.ndarray, why: str) -> None:
        out.append((col_of[name], bad, why))

    inside = f"lies outside the {width:g}x{height:g} image"
    for spec in fs.features:
        v = arr[:, col_of[spec.name]] * feature_cols[spec.name].factor
        if spec.kind == "joint":
            lo, hi = layout.joint_ranges_deg[spec.joint]
            flag(spec.name, (v < lo - JOINT_MARGIN_DEG) | (v > hi + JOINT_MARGIN_DEG),
                 f"is outside the joint's range ({lo:g}..{hi:g} deg, {JOINT_MARGIN_DEG:g} deg margin)")
        elif spec.kind in ("centre_x", "box_x", "centre_y", "box_y"):
            limit = width if spec.kind.endswith("_x") else height
            flag(spec.name, (v < -tol) | (v > limit + tol), inside)
        else:
            limit = width if spec.kind == "box_w" else height
            flag(spec.name, (v < 0) | (v > limit + tol), inside)
    for cam in fs.cameras:
        for axis, size, limit in (("x", "w", width), ("y", "h", height)):
            corner, extent, centre = (f"{cam}_{k}_px" for k in (axis, size, f"c{axis}"))
            if corner in col_of and extent in col_of:
                lo, sz = arr[:, col_of[corner]], arr[:, col_of[extent]]
                flag(extent, lo + sz > limit + tol, inside)
                if centre in col_of:
                    flag(centre, np.abs(arr[:, col_of[centre]] - (lo + sz / 2)) > CENTRE_TOLERANCE_PX,
                         "is not the box's centre (corner + size / 2)")
    for c in layout.columns:
        if c.role == "target":
            v = arr[:, c.index] * c.factor
            out.append((c.index, np.abs(v) > MAX_TARGET_M,
                        f"is farther than {MAX_TARGET_M:g} m from the origin: not a position in {layout.target_unit}"))
        elif c.role == "rp_id":
            out.append((c.index, arr[:, c.index] != np.round(arr[:, c.index]), "is not a whole number"))
    return out


def check_content(path: Path, layout: Layout, arr: np.ndarray, linenos: list[int]) -> None:
    """Refuse, in one line naming the first offending row and column, a file that is not ``layout``."""
    problems = _content_problems(layout, arr)
    bad_rows = [(int(np.flatnonzero(bad)[0]), col, why) for col, bad, why in problems if bad.any()]
    if bad_rows:
        row, col, why = min(bad_rows)
        entry = layout.columns[col].entry
        raise DatasetError(f"{path}:{linenos[row]}: column {col} ({entry}) value {arr[row, col]:g} {why}: "
                           f"not the layout '{layout.name}'")
    targets = [c for c in layout.columns if c.role == "target"]
    values = np.column_stack([arr[:, c.index] for c in targets])
    if layout.target_unit == "m" and np.all(values == np.round(values)):
        c = targets[0]
        raise DatasetError(f"{path}: column {c.index} ({c.entry}) and the other target columns hold whole numbers "
                           f"only: grid cells or indices, not positions in metres (layout '{layout.name}')")
    if len(arr) > 1:
        for c in targets:
            span = float(np.ptp(arr[:, c.index])) * c.factor
            if span < MIN_TARGET_SPAN_M:
                raise DatasetError(
                    f"{path}: column {c.index} ({c.entry}) spans only {span / c.factor:g} {layout.target_unit} over "
                    f"{len(arr)} rows: the targets of layout '{layout.name}' are 3-D positions that vary (at least "
                    f"{MIN_TARGET_SPAN_M / c.factor:g} {layout.target_unit} on every axis)")


def read_csv(path: str | os.PathLike, layout: Layout) -> Dataset:
    """The file at ``path`` read by ``layout``: every value parsed and every row checked."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing file")
    rows: list[list[float]] = []
    linenos: list[int] = []
    with csv_rows(path, delimiter=layout.delimiter) as reader:
        for lineno, row in enumerate(reader, start=1):
            if lineno == 1 and layout.header:
                layout = _bind_header(path, layout, row)
                continue
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != layout.n_columns:
                raise DatasetError(f"{path}:{lineno}: {len(row)} columns, the layout '{layout.name}' declares "
                                   f"{layout.n_columns}")
            values = [math.nan if c.role == "skip" else parse_decimal(path, lineno, f"column {c.index} ({c.entry})",
                                                                       row[c.index]) for c in layout.columns]
            rows.append(values)
            linenos.append(lineno)
    if not rows:
        raise DatasetError(f"{path}: no samples")
    arr = np.asarray(rows, dtype=np.float64)
    check_content(path, layout, arr, linenos)
    by_name = {c.name: c for c in layout.columns if c.role != "skip"}
    features = np.column_stack([arr[:, by_name[n].index] * by_name[n].factor for n in layout.feature_set.names])
    targets_m = np.column_stack([arr[:, by_name[n].index] * by_name[n].factor for n in TARGET_NAMES])
    n = len(arr)
    rp = arr[:, by_name["rp_id"].index].astype(np.int64) if "rp_id" in by_name else rp_ids_from_targets(targets_m)
    t_s = arr[:, by_name["t_s"].index] if "t_s" in by_name else np.full(n, np.nan)
    meta = {
        "format": "imported",
        "layout": layout.name,
        "layout_file": layout.source,
        "source_file": str(path),
        "frame": layout.target_frame,
        "units": {"features": "px and deg", "targets": "m", "targets_in_file": layout.target_unit},
        "reference_points": "rp_id column" if "rp_id" in by_name else "samples with equal targets",
        "feature_set": layout.feature_set.to_dict(),
    }
    if layout.target_frame in ("root", "placer"):
        meta["label_frame"] = layout.target_frame
    if layout.scaling is not None:
        meta["scaling"] = layout.scaling.to_dict()
    return Dataset(features=features, targets_m=targets_m, rp_id=rp, sample_id=np.arange(n, dtype=np.int64),
                   t_s=t_s, reachable=np.full(n, np.nan), meta=meta, source=str(path),
                   feature_set=layout.feature_set)
