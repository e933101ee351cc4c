"""Input transforms: from a feature set's raw values to what a localiser network sees.

Each transform reads the columns it needs by their declared kind (``FeatureSet`` on the scaling
limits); one that needs features a set lacks refuses it in one line naming them.
More in ``docs/modules.md`` (section ``calibrationless.transforms``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calibrationless.features import BOX_KINDS, CENTRE_KINDS, IMAGE_KINDS, FeatureSet, FeatureSpec, ScalingLimits

# a nominal 640 px wide, ~50 degree camera sees about 30 degrees per half image; the gain only sets
# the relative weight of the two summands, the network rescales freely.
_DEG_PER_HALF_IMAGE = 30.0
_EDGE_MARGIN_PX = 2.0  # a box edge this close to the image border counts as cut by it
_STEREO_PAIR = ("left", "right")  # the names a set lacking two cameras is told to add
# the joints gaze_sum sums into azimuth and elevation proxies (the iCub's gaze chain)
_GAZE_SUM_JOINTS = ("eyes_version", "eyes_tilt", "torso_yaw", "neck_yaw", "neck_pitch", "torso_pitch")
# what each transform reads: image kinds of both stereo cameras, and named joints
_NEEDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "scaled21": ((), ()),
    "stereo": (CENTRE_KINDS, ()),
    "stereo_edge": ((*CENTRE_KINDS, *BOX_KINDS), ()),
    "gaze": ((*CENTRE_KINDS, "box_w", "box_h"), ()),
    "gaze_sum": ((*CENTRE_KINDS, "box_w", "box_h"), _GAZE_SUM_JOINTS),
}


def _stereo_cameras(fs: FeatureSet) -> tuple[str, str]:
    """The stereo pair: the set's first two cameras (padded with the conventional names)."""
    cams = list(fs.cameras[:2])
    for name in _STEREO_PAIR:
        if len(cams) < 2 and name not in cams:
            cams.append(name)
    return cams[0], cams[1]


def required_features(name: str, fs: FeatureSet) -> tuple[str, ...]:
    """The feature names transform ``name`` reads from ``fs`` (beyond scaling every feature)."""
    if name not in _NEEDS:
        get_transform(name)  # the one-line 'unknown input transform'
        return ()
    kinds, joints = _NEEDS[name]
    cams = _stereo_cameras(fs) if kinds else ()
    images = tuple(FeatureSpec.image(c, k).name for c in cams for k in kinds)
    return (*images, *(FeatureSpec.encoder(j).name for j in joints))


def missing_features(name: str, fs: FeatureSet) -> list[str]:
    return fs.missing(required_features(name, fs))


def check_transform(name: str, fs: FeatureSet) -> None:
    """Refuse, in one line naming what is missing, a feature set transform ``name`` cannot read."""
    lacking = missing_features(name, fs)
    if lacking:
        raise ValueError(f"input transform '{name}' needs features the feature set '{fs.name}' lacks: "
                         f"{', '.join(lacking)}")


@dataclass(frozen=True)
class _Columns:
    """Column indices a transform reads, per stereo camera (index 0, 1) and per joint."""

    n: int
    width_px: float
    height_px: float
    kind: dict[str, list[int]]  # image kind -> [camera 0 column, camera 1 column] (where both exist)
    joints: list[int]  # every joint feature, in the set's order
    joint: dict[str, int]
    supported: frozenset[str]  # the transforms this set has every feature for


def _columns(scaling: ScalingLimits, transform: str) -> _Columns:
    """The scaling's feature set read once (cached on the limits, which are immutable)."""
    cache = scaling.__dict__.get("_transform_columns")
    if cache is None:
        fs = scaling.features
        index = {s.name: i for i, s in enumerate(fs.features)}
        cams = _stereo_cameras(fs)
        kind = {}
        for k in IMAGE_KINDS.values():
            cols = [index.get(FeatureSpec.image(c, k).name) for c in cams]
            if None not in cols:
                kind[k] = cols
        joints = [i for i, s in enumerate(fs.features) if s.kind == "joint"]
        cache = _Columns(len(fs), fs.image_width_px, fs.image_height_px, kind, joints,
                         {fs.features[i].joint: i for i in joints},
                         frozenset(t for t in _NEEDS if not missing_features(t, fs)))
        object.__setattr__(scaling, "_transform_columns", cache)
    if transform not in cache.supported:
        check_transform(transform, scaling.features)
    return cache


def _check(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    f = np.asarray(features_raw, dtype=np.float64)
    if f.ndim == 1:
        f = f[None, :]
    n = len(scaling.feature_names)
    if f.ndim != 2 or f.shape[1] != n:
        raise ValueError(f"input transform: features must have shape (N, {n}), got {f.shape}")
    return f


def scaled21(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    """Every feature scaled to [-1, 1] by the limits (the name is the paper's 21; any set works)."""
    return scaling.scale_features(_check(features_raw, scaling))


def _pair(f: np.ndarray, c: _Columns, kind: str) -> tuple[np.ndarray, np.ndarray]:
    i, j = c.kind[kind]
    return f[:, i], f[:, j]


def _joint_scaled(f: np.ndarray, scaling: ScalingLimits, i: int) -> np.ndarray:
    lo, hi = scaling.feature_min[i], scaling.feature_max[i]
    return 2.0 * (f[:, i] - lo) / (hi - lo) - 1.0


def _image_offsets(f: np.ndarray, c: _Columns) -> list[np.ndarray]:
    """Camera 0 u, v, camera 1 u, v: the centre's offset from the image centre in half images."""
    half_w, half_h = c.width_px / 2.0, c.height_px / 2.0
    out = []
    for e in range(2):
        out.append((f[:, c.kind["centre_x"][e]] - half_w) / half_w)
        out.append((f[:, c.kind["centre_y"][e]] - half_h) / half_h)
    return out


def _disparity_columns(f: np.ndarray, c: _Columns) -> list[np.ndarray]:
    half_w, half_h = c.width_px / 2.0, c.height_px / 2.0
    cx0, cx1 = _pair(f, c, "centre_x")
    cy0, cy1 = _pair(f, c, "centre_y")
    return [(cx0 - cx1) / half_w * 4.0, (cy0 - cy1) / half_h * 4.0]


def _gaze_columns(f: np.ndarray, scaling: ScalingLimits, c: _Columns) -> list[np.ndarray]:
    half_w, half_h = c.width_px / 2.0, c.height_px / 2.0
    cols = _image_offsets(f, c)
    cols.extend(_disparity_columns(f, c))
    w0, w1 = _pair(f, c, "box_w")
    h0, h1 = _pair(f, c, "box_h")
    cols.append(0.5 * (w0 + w1) / half_w * 4.0 - 1.0)
    cols.append(0.5 * (h0 + h1) / half_h * 4.0 - 1.0)
    cols.extend(_joint_scaled(f, scaling, i) for i in c.joints)
    return cols


def stereo(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    c = _columns(scaling, "stereo")
    f = _check(features_raw, scaling)
    return np.concatenate([scaling.scale_features(f), np.stack(_disparity_columns(f, c), axis=1)], axis=1)


def edge_columns(scaling: ScalingLimits) -> tuple[list[int], list[int], list[int], list[int], np.ndarray]:
    """For ``stereo_edge``: the centre, box corner, box size and other camera's box size columns, in
    (camera 0 x, camera 0 y, camera 1 x, camera 1 y) order, and each one's image limit in px."""
    cached = scaling.__dict__.get("_edge_columns")
    if cached is None:
        cached = _edge_columns(_columns(scaling, "stereo_edge"))
        object.__setattr__(scaling, "_edge_columns", cached)
    return cached


def _edge_columns(c: _Columns) -> tuple[list[int], list[int], list[int], list[int], np.ndarray]:
    k = c.kind
    centre = [k["centre_x"][0], k["centre_y"][0], k["centre_x"][1], k["centre_y"][1]]
    lo = [k["box_x"][0], k["box_y"][0], k["box_x"][1], k["box_y"][1]]
    size = [k["box_w"][0], k["box_h"][0], k["box_w"][1], k["box_h"][1]]
    other = [size[2], size[3], size[0], size[1]]
    return centre, lo, size, other, np.array([c.width_px, c.height_px] * 2, dtype=np.float64)


def _edge_fix_1d(c: float, lo: float, size: float, ref: float, limit: float) -> float:
    """One centre coordinate: box [lo, lo + size] in an image [0, limit], object size ``ref``."""
    cut_lo = lo <= _EDGE_MARGIN_PX
    cut_hi = lo + size >= limit - _EDGE_MARGIN_PX
    if cut_lo and not cut_hi:
        return lo + size - 0.5 * ref
    if cut_hi and not cut_lo:
        return lo + 0.5 * ref
    return c


def _stereo_edge_row(f: np.ndarray, scaling: ScalingLimits, c: _Columns) -> np.ndarray:
    # a single estimate (a control loop): plain floats are several times faster than array ops here
    v = f.tolist()
    fixed = list(v)
    tail = []
    centre, corner, size, other, _ = edge_columns(scaling)
    for e in (0, 2):  # camera 0, then camera 1: its (x, y) entries in the column lists
        w, h = v[size[e]], v[size[e + 1]]
        w_ref = max(w, v[other[e]])
        h_ref = max(h, v[other[e + 1]])
        ix, iy = centre[e], centre[e + 1]
        fixed[ix] = _edge_fix_1d(v[ix], v[corner[e]], w, w_ref, c.width_px)
        fixed[iy] = _edge_fix_1d(v[iy], v[corner[e + 1]], h, h_ref, c.height_px)
        tail.append((w_ref - w) / (c.width_px / 8.0))
        tail.append((h_ref - h) / (c.height_px / 8.0))
    row = [
        2.0 * (val - lo) / (hi - lo) - 1.0
        for val, lo, hi in zip(fixed, scaling.feature_min, scaling.feature_max, strict=True)
    ]
    row.append((fixed[centre[0]] - fixed[centre[2]]) / (c.width_px / 2.0) * 4.0)
    row.append((fixed[centre[1]] - fixed[centre[3]]) / (c.height_px / 2.0) * 4.0)
    row.extend(tail)
    return np.array(row)


def stereo_edge(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    c = _columns(scaling, "stereo_edge")
    f = _check(features_raw, scaling)
    if f.shape[0] == 1:
        return _stereo_edge_row(f[0], scaling, c)[None, :]
    n_rows = f.shape[0]
    k = c.kind
    x, y, w, h = (f[:, k[kind]] for kind in BOX_KINDS)  # (rows, camera)
    w_ref = np.maximum(w, w[:, ::-1])  # the other eye's box may show the whole object
    h_ref = np.maximum(h, h[:, ::-1])
    fixed = f.copy()
    for lo, size, ref, limit, kind in ((x, w, w_ref, c.width_px, "centre_x"), (y, h, h_ref, c.height_px, "centre_y")):
        cut_lo = lo <= _EDGE_MARGIN_PX
        cut_hi = lo + size >= limit - _EDGE_MARGIN_PX
        centre = fixed[:, k[kind]]
        np.copyto(centre, lo + size - 0.5 * ref, where=cut_lo & ~cut_hi)
        np.copyto(centre, lo + 0.5 * ref, where=cut_hi & ~cut_lo)
        fixed[:, k[kind]] = centre
    n = c.n
    out = np.empty((n_rows, n + 6))
    out[:, :n] = scaling.scale_features(fixed)
    out[:, n : n + 2] = np.stack(_disparity_columns(fixed, c), axis=1)
    missing = out[:, n + 2 :].reshape(n_rows, 2, 2)
    missing[:, :, 0] = (w_ref - w) / (c.width_px / 8.0)
    missing[:, :, 1] = (h_ref - h) / (c.height_px / 8.0)
    return out


def gaze(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    c = _columns(scaling, "gaze")
    f = _check(features_raw, scaling)
    return np.stack(_gaze_columns(f, scaling, c), axis=1)


def gaze_sum(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    c = _columns(scaling, "gaze_sum")
    f = _check(features_raw, scaling)
    cols = _gaze_columns(f, scaling, c)
    lu, lv, ru, rv = _image_offsets(f, c)
    g = 1.0 / _DEG_PER_HALF_IMAGE  # half images per degree
    deg = {j: f[:, c.joint[j]] for j in _GAZE_SUM_JOINTS}
    u_mean = 0.5 * (lu + ru)
    v_mean = 0.5 * (lv + rv)
    # azimuth and elevation proxies in half-image units (about 30 degrees), not scaled by limits
    azim_eye = u_mean + g * deg["eyes_version"]
    elev_eye = v_mean - g * deg["eyes_tilt"]
    cols.append(azim_eye)
    cols.append(elev_eye)
    cols.append(azim_eye + g * deg["torso_yaw"] + g * deg["neck_yaw"])
    cols.append(elev_eye - g * deg["neck_pitch"] - g * deg["torso_pitch"])
    return np.stack(cols, axis=1)


INPUT_TRANSFORMS: dict[str, Callable[[np.ndarray, ScalingLimits], np.ndarray]] = {
    "scaled21": scaled21,
    "stereo": stereo,
    "stereo_edge": stereo_edge,
    "gaze": gaze,
    "gaze_sum": gaze_sum,
}


def get_transform(name: str) -> Callable[[np.ndarray, ScalingLimits], np.ndarray]:
    try:
        return INPUT_TRANSFORMS[name]
    except KeyError:
        raise ValueError(f"unknown input transform '{name}' (known: {', '.join(sorted(INPUT_TRANSFORMS))})") from None


def apply_transform(name: str, features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    return get_transform(name)(features_raw, scaling)
