"""Input transforms: from the 21 raw features to what a localiser network sees.

More in ``docs/modules.md`` (section ``calibrationless.transforms``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from calibrationless.features import FEATURE_NAMES, IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX, JOINT_NAMES, ScalingLimits

_IDX = {name: i for i, name in enumerate(FEATURE_NAMES)}
# a nominal 640 px wide, ~50 degree camera sees about 30 degrees per half image; the gain only sets
# the relative weight of the two summands, the network rescales freely.
_DEG_PER_HALF_IMAGE = 30.0


def _check(features_raw: np.ndarray) -> np.ndarray:
    f = np.asarray(features_raw, dtype=np.float64)
    if f.ndim == 1:
        f = f[None, :]
    if f.ndim != 2 or f.shape[1] != len(FEATURE_NAMES):
        raise ValueError(f"input transform: features must have shape (N, {len(FEATURE_NAMES)}), got {f.shape}")
    return f


def scaled21(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    return scaling.scale_features(_check(features_raw))


def _column(f: np.ndarray, name: str) -> np.ndarray:
    return f[:, _IDX[name]]


def _joint_scaled(f: np.ndarray, scaling: ScalingLimits, joint: str) -> np.ndarray:
    i = _IDX[f"{joint}_deg"]
    lo, hi = scaling.feature_min[i], scaling.feature_max[i]
    return 2.0 * (f[:, i] - lo) / (hi - lo) - 1.0


def _image_offsets(f: np.ndarray) -> dict[str, np.ndarray]:
    half_w, half_h = IMAGE_WIDTH_PX / 2.0, IMAGE_HEIGHT_PX / 2.0
    out = {}
    for eye in ("left", "right"):
        out[f"{eye}_u"] = (_column(f, f"{eye}_cx_px") - half_w) / half_w
        out[f"{eye}_v"] = (_column(f, f"{eye}_cy_px") - half_h) / half_h
    return out


def _gaze_columns(f: np.ndarray, scaling: ScalingLimits) -> list[np.ndarray]:
    off = _image_offsets(f)
    half_w, half_h = IMAGE_WIDTH_PX / 2.0, IMAGE_HEIGHT_PX / 2.0
    cols = [off["left_u"], off["left_v"], off["right_u"], off["right_v"]]
    cols.extend(_disparity_columns(f))
    size_w = 0.5 * (_column(f, "left_w_px") + _column(f, "right_w_px"))
    size_h = 0.5 * (_column(f, "left_h_px") + _column(f, "right_h_px"))
    cols.append(size_w / half_w * 4.0 - 1.0)
    cols.append(size_h / half_h * 4.0 - 1.0)
    cols.extend(_joint_scaled(f, scaling, j) for j in JOINT_NAMES)
    return cols


def _disparity_columns(f: np.ndarray) -> list[np.ndarray]:
    half_w, half_h = IMAGE_WIDTH_PX / 2.0, IMAGE_HEIGHT_PX / 2.0
    return [
        (_column(f, "left_cx_px") - _column(f, "right_cx_px")) / half_w * 4.0,
        (_column(f, "left_cy_px") - _column(f, "right_cy_px")) / half_h * 4.0,
    ]


def stereo(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    f = _check(features_raw)
    return np.concatenate([scaling.scale_features(f), np.stack(_disparity_columns(f), axis=1)], axis=1)


_EDGE_MARGIN_PX = 2.0  # a box edge this close to the image border counts as cut by it
_N_EDGE = len(FEATURE_NAMES) + 2 + 4


def _edge_fix_1d(c: float, lo: float, size: float, ref: float, limit: float) -> float:
    """One centre coordinate: box [lo, lo + size] in an image [0, limit], object size ``ref``."""
    cut_lo = lo <= _EDGE_MARGIN_PX
    cut_hi = lo + size >= limit - _EDGE_MARGIN_PX
    if cut_lo and not cut_hi:
        return lo + size - 0.5 * ref
    if cut_hi and not cut_lo:
        return lo + 0.5 * ref
    return c


def _stereo_edge_row(f: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    # a single estimate (a control loop): plain floats are several times faster than array ops here
    v = f.tolist()
    fixed = list(v)
    tail = []
    for b, o in ((0, 6), (6, 0)):
        cx, cy, x, y, w, h = v[b : b + 6]
        w_ref = max(w, v[o + 4])
        h_ref = max(h, v[o + 5])
        fixed[b] = _edge_fix_1d(cx, x, w, w_ref, IMAGE_WIDTH_PX)
        fixed[b + 1] = _edge_fix_1d(cy, y, h, h_ref, IMAGE_HEIGHT_PX)
        tail.append((w_ref - w) / (IMAGE_WIDTH_PX / 8.0))
        tail.append((h_ref - h) / (IMAGE_HEIGHT_PX / 8.0))
    row = [
        2.0 * (val - lo) / (hi - lo) - 1.0
        for val, lo, hi in zip(fixed, scaling.feature_min, scaling.feature_max, strict=True)
    ]
    row.append((fixed[0] - fixed[6]) / (IMAGE_WIDTH_PX / 2.0) * 4.0)
    row.append((fixed[1] - fixed[7]) / (IMAGE_HEIGHT_PX / 2.0) * 4.0)
    row.extend(tail)
    return np.array(row)


def stereo_edge(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    f = _check(features_raw)
    if f.shape[0] == 1:
        return _stereo_edge_row(f[0], scaling)[None, :]
    n_rows = f.shape[0]
    boxes = f[:, :12].reshape(n_rows, 2, 6)  # (rows, eye, [cx, cy, x, y, w, h])
    x, y, w, h = boxes[:, :, 2], boxes[:, :, 3], boxes[:, :, 4], boxes[:, :, 5]
    w_ref = np.maximum(w, w[:, ::-1])  # the other eye's box may show the whole object
    h_ref = np.maximum(h, h[:, ::-1])
    fixed = f.copy()
    centres = fixed[:, :12].reshape(n_rows, 2, 6)
    for lo, size, ref, limit, k in ((x, w, w_ref, IMAGE_WIDTH_PX, 0), (y, h, h_ref, IMAGE_HEIGHT_PX, 1)):
        cut_lo = lo <= _EDGE_MARGIN_PX
        cut_hi = lo + size >= limit - _EDGE_MARGIN_PX
        c = centres[:, :, k]
        np.copyto(c, lo + size - 0.5 * ref, where=cut_lo & ~cut_hi)
        np.copyto(c, lo + 0.5 * ref, where=cut_hi & ~cut_lo)
    n = len(FEATURE_NAMES)
    out = np.empty((n_rows, _N_EDGE))
    out[:, :n] = scaling.scale_features(fixed)
    out[:, n : n + 2] = np.stack(_disparity_columns(fixed), axis=1)
    missing = out[:, n + 2 :].reshape(n_rows, 2, 2)
    missing[:, :, 0] = (w_ref - w) / (IMAGE_WIDTH_PX / 8.0)
    missing[:, :, 1] = (h_ref - h) / (IMAGE_HEIGHT_PX / 8.0)
    return out


def gaze(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    f = _check(features_raw)
    return np.stack(_gaze_columns(f, scaling), axis=1)


def gaze_sum(features_raw: np.ndarray, scaling: ScalingLimits) -> np.ndarray:
    f = _check(features_raw)
    cols = _gaze_columns(f, scaling)
    off = _image_offsets(f)
    g = 1.0 / _DEG_PER_HALF_IMAGE  # half images per degree
    deg = {j: _column(f, f"{j}_deg") for j in JOINT_NAMES}
    u_mean = 0.5 * (off["left_u"] + off["right_u"])
    v_mean = 0.5 * (off["left_v"] + off["right_v"])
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
