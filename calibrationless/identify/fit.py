"""Model-based identification: fit the robot model to reference points by reprojection error.

Every sample says "the target (known in the placer's or the root frame) was seen at these pixels
in both eyes at these encoder angles". ``identify`` fits the free parameters of ``RobotModel`` with
``scipy.optimize.least_squares`` (robust loss) on the reprojection residuals, plus a weak prior on
every free parameter (one pixel per prior sigma) that keeps the directions the data cannot tell
apart (a principal point against a pan offset) at their nominal values. Identifiability is
reported as standard errors from the Jacobian and the correlation matrix.

When the targets' frame is unknown (the authors' data: the Katana's frame), an initial transform
comes from nominal triangulation (a rigid fit of the triangulated points to the targets, trimmed)
and a first stage fits only that transform with the few parameters that move every point at once.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from calibrationless.features import FEATURE_NAMES, JOINT_NAMES
from calibrationless.geometry import triangulate
from calibrationless.identify.model import (
    DEFAULT_FREE,
    EYES,
    ModelError,
    RobotModel,
    eye_poses_batch,
    parameter_specs,
    select_free,
    target_transform,
)
from drivers import description as kin

log = logging.getLogger(__name__)

_PX_COLS = [FEATURE_NAMES.index(c) for c in ("left_cx_px", "left_cy_px", "right_cx_px", "right_cy_px")]
_JOINT_COLS = {j: FEATURE_NAMES.index(f"{j}_deg") for j in JOINT_NAMES}
_BEHIND_PX = 1000.0  # residual of a target that projects behind an eye (keeps the objective finite)
# Stage 1 for an unknown targets' frame: the transform and what moves all points together.
_STAGE1 = ("target.*", "offset.eyes_vergence_deg", "offset.eyes_version_deg", "offset.eyes_tilt_deg",
           "offset.neck_pitch_deg", "camera.*.fx_px", "camera.*.fy_px")


class IdentificationError(ValueError):
    """The data cannot be identified from (too few samples, not finite values)."""


@dataclass(frozen=True)
class IdentifyConfig:
    free: tuple[str, ...] = DEFAULT_FREE  # glob patterns of the free parameters (``!pattern`` removes)
    loss: str = "soft_l1"
    f_scale_px: float = 3.0  # residuals beyond this count less than squared (robust loss)
    prior_weight_px: float = 1.0  # a prior sigma away from nominal costs as much as this many pixels
    max_nfev: int = 300


@dataclass
class Identification:
    """The fitted robot: every parameter's value, the free ones' standard errors and correlations."""

    names: list[str]
    values: dict[str, float]
    nominal: dict[str, float]
    free: list[str]
    std_errors: dict[str, float]
    correlation: np.ndarray  # (n_free, n_free)
    root_T_target0: np.ndarray
    root_T_target: np.ndarray
    target_frame: str
    residual_px: np.ndarray  # (N, 4) predicted minus detected pixels after the fit
    n_samples: int
    success: bool
    message: str
    nfev: int
    extra: dict = field(default_factory=dict)

    def residual_norms_px(self) -> np.ndarray:
        """(N, 2) reprojection error per sample and eye (pixels)."""
        return residual_norms(self.residual_px)

    def residual_stats(self) -> dict[str, float]:
        return residual_stats(self.residual_px)

    def strongest_correlations(self, k: int = 8, threshold: float = 0.9) -> list[tuple[str, str, float]]:
        """The ``k`` largest |correlations| above ``threshold`` between distinct free parameters."""
        c = self.correlation
        pairs = [(abs(c[i, j]), i, j) for i in range(len(self.free)) for j in range(i + 1, len(self.free))
                 if np.isfinite(c[i, j]) and abs(c[i, j]) >= threshold]
        pairs.sort(reverse=True)
        return [(self.free[i], self.free[j], float(c[i, j])) for _, i, j in pairs[:k]]


def residual_norms(residual_px: np.ndarray) -> np.ndarray:
    r = np.asarray(residual_px, dtype=float)
    return np.stack([np.hypot(r[:, 0], r[:, 1]), np.hypot(r[:, 2], r[:, 3])], axis=1)


def residual_stats(residual_px: np.ndarray) -> dict[str, float]:
    """Median, mean and 95th percentile of the per-eye reprojection error (px) over every sample and eye."""
    e = residual_norms(residual_px).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"median": float("nan"), "mean": float("nan"), "p95": float("nan")}
    return {"median": float(np.median(e)), "mean": float(e.mean()), "p95": float(np.percentile(e, 95))}


def joints_from_features(features: np.ndarray) -> dict[str, np.ndarray]:
    f = np.asarray(features, dtype=float)
    return {j: f[:, c] for j, c in _JOINT_COLS.items()}


def pixels_from_features(features: np.ndarray) -> np.ndarray:
    """(N, 4) detected centres ``[u_l, v_l, u_r, v_r]``."""
    return np.asarray(features, dtype=float)[:, _PX_COLS]


def initial_registration(features: np.ndarray, targets: np.ndarray, keep: float = 0.6,
                         vergence_offsets_deg: Sequence[float] = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, -2.0),
                         ) -> tuple[np.ndarray, float]:
    """``(root_T_target, vergence offset)`` from nominal triangulation: a rigid fit of the targets
    to the triangulated points, refitted on the ``keep`` fraction that agree best, for the vergence
    zero offset (tried from a few) whose points fit best. Real eyes are often not parallel when the
    vergence reads 0, and then nominal triangulation puts the points behind the eyes."""
    j = joints_from_features(features)
    uv = pixels_from_features(features)
    best: tuple[float, np.ndarray, float] | None = None
    for off in vergence_offsets_deg:
        geom = kin.NOMINAL_HUMANOID.with_joint_offsets({"eyes_vergence": float(off)})
        poses = [eye_poses_batch(geom, j, eye) for eye in EYES]
        p = triangulate(uv[:, :2], uv[:, 2:], poses[0], poses[1], kin.NOMINAL_CAMERA, kin.NOMINAL_CAMERA)
        pe = np.einsum("nji,nj->ni", poses[0][:, :3, :3], p - poses[0][:, :3, 3])
        ok = np.all(np.isfinite(p), axis=1) & (pe[:, 2] > 0.1) & (pe[:, 2] < 2.0)
        if ok.sum() < max(6, 0.3 * len(p)):
            continue
        idx = np.flatnonzero(ok)
        t = kin.kabsch(targets[idx], p[idx])
        for _ in range(3):
            err = np.linalg.norm(targets[idx] @ t[:3, :3].T + t[:3, 3] - p[idx], axis=1)
            sel = idx[err <= np.quantile(err, keep)] if idx.size > 10 else idx
            t = kin.kabsch(targets[sel], p[sel])
        err = np.linalg.norm(targets[idx] @ t[:3, :3].T + t[:3, 3] - p[idx], axis=1)
        score = float(np.quantile(err, keep)) / ok.mean()  # points behind the eyes count against
        if best is None or score < best[0]:
            best = (score, t, float(off))
    if best is None:
        raise IdentificationError("nominal triangulation places too few targets in front of the eyes "
                                  "to register the targets' frame (for every vergence offset tried)")
    log.info("initial registration: vergence offset %.1f deg, trimmed triangulation error %.0f mm",
             best[2], 1000 * best[0])
    return best[1], best[2]


def _fit_stage(model: RobotModel, x_full: np.ndarray, free_idx: np.ndarray, joints: dict[str, np.ndarray],
               targets: np.ndarray, uv: np.ndarray, cfg: IdentifyConfig, rays: bool = False):
    nominal = model.nominal_vector()
    sigma = np.array([s.prior_sigma for s in model.specs])

    def residuals(xf: np.ndarray) -> np.ndarray:
        x = x_full.copy()
        x[free_idx] = xf
        if rays:
            r = model.ray_residual(x, joints, targets, uv).ravel()
        else:
            r = (model.project(x, joints, targets) - uv).ravel()
        r = np.nan_to_num(r, nan=_BEHIND_PX, posinf=_BEHIND_PX, neginf=-_BEHIND_PX)
        prior = cfg.prior_weight_px * (xf - nominal[free_idx]) / sigma[free_idx]
        return np.concatenate([r, prior])

    res = least_squares(residuals, x_full[free_idx], method="trf", loss=cfg.loss, f_scale=cfg.f_scale_px,
                        x_scale=sigma[free_idx], max_nfev=cfg.max_nfev)
    x = x_full.copy()
    x[free_idx] = res.x
    return x, res


def identify(
    features: np.ndarray,
    targets_m: np.ndarray,
    target_frame: str = "root",
    config: IdentifyConfig | None = None,
    root_T_target0: np.ndarray | None = None,
    start: Identification | None = None,
) -> Identification:
    """Fit the robot model to samples (features (N, 21), targets (N, 3) m in ``target_frame``).

    ``target_frame`` "root": the targets are in the humanoid's root frame (through a registration
    that may be a little off: a small correction is fitted); any other name: the transform to
    the root frame is unknown and fitted from an initial estimate (``root_T_target0`` or nominal
    triangulation). ``start``: begin at an earlier identification's values and transform (a
    refit on part of its data), skipping the rough first stage.
    """
    cfg = config or IdentifyConfig()
    f = np.asarray(features, dtype=float)
    t = np.asarray(targets_m, dtype=float)
    if f.ndim != 2 or f.shape[1] != len(FEATURE_NAMES) or t.shape != (f.shape[0], 3):
        raise IdentificationError(f"identify: features must be (N, 21) and targets (N, 3), got {f.shape}, {t.shape}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(t))):
        raise IdentificationError("identify: features or targets hold values that are not finite")
    known = target_frame == "root"
    try:
        free = select_free(cfg.free)
    except ModelError as exc:
        raise IdentificationError(str(exc)) from None
    if f.shape[0] < 8:
        raise IdentificationError(f"identify: {f.shape[0]} samples are too few (need at least 8)")
    vergence0 = 0.0
    if start is not None:
        t0 = np.asarray(start.root_T_target0, dtype=float)
    elif root_T_target0 is not None:
        t0 = np.asarray(root_T_target0, dtype=float)
    elif known:
        t0 = np.eye(4)
    else:
        t0, vergence0 = initial_registration(f, t)
    model = RobotModel(parameter_specs(target_known=known), root_T_target0=t0)
    names = model.names
    joints = joints_from_features(f)
    uv = pixels_from_features(f)
    x = model.nominal_vector()
    nfev = 0
    if start is not None:
        x = np.array([start.values[n] for n in names])
    elif not known:
        if "offset.eyes_vergence_deg" in free:
            x[names.index("offset.eyes_vergence_deg")] = vergence0
        # from a rough start: first the few parameters that move every point, on smooth ray residuals
        stage1 = [n for n in select_free(_STAGE1) if n in free]
        idx1 = np.array([names.index(n) for n in stage1])
        x, res1 = _fit_stage(model, x, idx1, joints, t, uv, cfg, rays=True)
        nfev += res1.nfev
        x, res1 = _fit_stage(model, x, idx1, joints, t, uv, cfg)
        nfev += res1.nfev
    free_idx = np.array([names.index(n) for n in free], dtype=int)
    x, res = _fit_stage(model, x, free_idx, joints, t, uv, cfg)
    nfev += res.nfev
    m = res.fun.size
    n_free = free_idx.size
    jac = res.jac
    s2 = 2.0 * res.cost / max(m - n_free, 1)
    cov = np.linalg.pinv(jac.T @ jac) * s2
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    values = model.as_dict(x)
    residual = model.project(x, joints, t) - uv
    ident = Identification(
        names=names,
        values=values,
        nominal=model.as_dict(model.nominal_vector()),
        free=free,
        std_errors={n: float(s) for n, s in zip(free, se, strict=True)},
        correlation=corr,
        root_T_target0=t0,
        root_T_target=target_transform(values, t0),
        target_frame=target_frame,
        residual_px=residual,
        n_samples=int(f.shape[0]),
        success=bool(res.success),
        message=str(res.message),
        nfev=int(nfev),
    )
    st = ident.residual_stats()
    log.info("identified %d parameters from %d samples: residual median %.2f px, p95 %.2f px (%s)",
             n_free, f.shape[0], st["median"], st["p95"], res.message)
    return ident


def free_names(patterns: Sequence[str]) -> list[str]:
    """The parameter names a free-set description selects (raises ``IdentificationError``)."""
    try:
        return select_free(patterns)
    except ModelError as exc:
        raise IdentificationError(str(exc)) from None
