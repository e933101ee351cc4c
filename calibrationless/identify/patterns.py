"""What identification cannot explain: the reprojection residual left after the fit, and its patterns.

Per sample, the residual (mean of the two eyes, px) is set against candidate causes: where the
target is in the image, the joint angles, how far the head moved since the previous sample at the
same reference point, and a left/right box size mismatch (a misdetection). The image-lag test
asks whether the pixels fit a pose between the previous and the current encoder reading better
(the image taken before the head arrived where the encoders say); boxes cut by the image border
are counted.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from calibrationless.dataset import Dataset
from calibrationless.features import FEATURE_NAMES, IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX, JOINT_NAMES
from calibrationless.identify.fit import Identification, joints_from_features, pixels_from_features, residual_norms
from calibrationless.identify.model import RobotModel, parameter_specs

_EDGE_PX = 2.0
_LAG_STEPS = np.linspace(0.0, 1.0, 11)


def _col(f: np.ndarray, name: str) -> np.ndarray:
    return f[:, FEATURE_NAMES.index(name)]


def _model(ident: Identification) -> tuple[RobotModel, np.ndarray]:
    model = RobotModel(parameter_specs(target_known=ident.target_frame == "root"), root_T_target0=ident.root_T_target0)
    return model, np.array([ident.values[n] for n in model.names])


def residual_patterns(ds: Dataset, ident: Identification) -> dict:
    """Residual statistics and patterns of an identification on the samples of ``ds`` (rows in file order)."""
    f = ds.features
    model, x = _model(ident)
    joints = joints_from_features(f)
    uv = pixels_from_features(f)
    e = np.nanmean(residual_norms(model.project(x, joints, ds.targets_m) - uv), axis=1)
    head = f[:, [FEATURE_NAMES.index(f"{j}_deg") for j in JOINT_NAMES[:6]]]
    same_rp = np.r_[False, ds.rp_id[1:] == ds.rp_id[:-1]]
    motion = np.r_[np.nan, np.abs(np.diff(head, axis=0)).max(axis=1)]
    motion[~same_rp] = np.nan  # a new reference point: the previous row says nothing
    radius = np.hypot(_col(f, "left_cx_px") - IMAGE_WIDTH_PX / 2, _col(f, "left_cy_px") - IMAGE_HEIGHT_PX / 2)
    area_l = np.maximum(_col(f, "left_w_px") * _col(f, "left_h_px"), 1.0)
    area_r = np.maximum(_col(f, "right_w_px") * _col(f, "right_h_px"), 1.0)
    mismatch = np.abs(np.log(area_l / area_r))
    edge = np.zeros(len(f), dtype=bool)
    for eye in ("left", "right"):
        x0, y0 = _col(f, f"{eye}_x_px"), _col(f, f"{eye}_y_px")
        x1, y1 = x0 + _col(f, f"{eye}_w_px"), y0 + _col(f, f"{eye}_h_px")
        edge |= (x0 <= _EDGE_PX) | (y0 <= _EDGE_PX)
        edge |= (x1 >= IMAGE_WIDTH_PX - _EDGE_PX) | (y1 >= IMAGE_HEIGHT_PX - _EDGE_PX)
    misdetected = mismatch > np.log(1.5**2)  # one box more than 1.5 times the other's side
    cands = {"head_motion_deg": motion, "image_radius_px": radius, "box_size_mismatch": mismatch}
    for j, col in zip(JOINT_NAMES, head.T, strict=False):
        if np.nanstd(col) > 1e-3:
            cands[f"{j}_deg"] = col
    spearman = {}
    for name, v in cands.items():
        ok = np.isfinite(v) & np.isfinite(e)
        # a constant pattern (e.g. no head motion in a sampler's data) has no rank correlation
        varies = ok.sum() > 10 and np.ptp(v[ok]) > 0 and np.ptp(e[ok]) > 0
        spearman[name] = float(spearmanr(v[ok], e[ok]).statistic) if varies else float("nan")
    # image lag: the pose a share `a` of the way from the previous reading to this one
    best = np.full(len(f), np.inf)
    best_a = np.ones(len(f))
    prev = {k: np.r_[v[:1], v[:-1]] for k, v in joints.items()}
    for a in _LAG_STEPS:
        ja = {k: prev[k] + a * (v - prev[k]) for k, v in joints.items()}
        ea = np.nanmean(residual_norms(model.project(x, ja, ds.targets_m) - uv), axis=1)
        upd = same_rp & (ea < best)
        best[upd], best_a[upd] = ea[upd], a
    lagged = same_rp & (best_a < 0.8)

    def med(mask: np.ndarray) -> float:
        return float(np.median(e[mask])) if mask.any() else float("nan")

    return {
        "median_px": float(np.nanmedian(e)), "p95_px": float(np.nanpercentile(e, 95)),
        "spearman": spearman,
        "fraction_box_cut_by_border": float(edge.mean()), "median_px_box_cut": med(edge),
        "fraction_misdetected": float(misdetected.mean()), "median_px_misdetected": med(misdetected),
        "fraction_image_lag": float(lagged.sum() / max(same_rp.sum(), 1)),
        "median_px_image_lag": med(lagged), "median_px_no_lag": med(same_rp & ~lagged),
        "median_px_best_lag": float(np.median(best[same_rp])) if same_rp.any() else float("nan"),
        "median_px_clean": med(~edge & ~misdetected & ~lagged),
    }


def format_patterns(p: dict) -> list[str]:
    corr = ", ".join(f"{k} {v:+.2f}" for k, v in p["spearman"].items() if np.isfinite(v))
    return [
        f"residual per sample: median {p['median_px']:.2f} px, p95 {p['p95_px']:.2f} px; Spearman vs {corr}",
        f"boxes cut by the border {100 * p['fraction_box_cut_by_border']:.1f} % "
        f"(median {p['median_px_box_cut']:.1f} px), "
        f"left/right size mismatch > 1.5x {100 * p['fraction_misdetected']:.1f} % "
        f"(median {p['median_px_misdetected']:.1f} px)",
        f"image lag (pixels fit a pose short of the encoder reading): {100 * p['fraction_image_lag']:.1f} % of samples "
        f"(median {p['median_px_image_lag']:.1f} px against {p['median_px_no_lag']:.1f} px); with the best lag per "
        f"sample the median is {p['median_px_best_lag']:.2f} px; clean samples {p['median_px_clean']:.2f} px",
    ]
