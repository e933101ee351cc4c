"""Damped least squares for the reach's task: the solver the control loop steps and the offline IK it iterates.

``dls_solve`` (joint limits by saturation in the null space), the adaptive damping near singularities,
the orientation error with a dead band, and ``solve_ik`` (the feasibility check's and the margins' solver).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from controller.reach.arm_model import ArmModel, arm_model
from controller.reach.config import ARM, ReachConfig, ReachError
from controller.reach.grasp import GraspGeometry, desired_axis
from controller.reach.limits import ArmLimits
from controller.reach.vectors import UP, angle_deg
from drivers.description import HUMANOID_JOINT_NAMES, HumanoidGeometry
from drivers.description.spatial import cross3


def orientation_error(
    n: np.ndarray, a: np.ndarray, n_des: np.ndarray, a_des: np.ndarray, deadband_rad: float = 0.0
) -> np.ndarray:
    """A rotation vector (rad, root frame) that turns (n, a) toward (n_des, a_des).

    With a dead band, an error smaller than ``deadband_rad`` asks for nothing and a larger one only
    for what exceeds it: the orientation is a loose goal, the position is the task.
    """
    e = 0.5 * (cross3(n, n_des) + cross3(a, a_des))
    if deadband_rad > 0.0:
        mag = float(np.linalg.norm(e))
        e = e * (max(0.0, 1.0 - deadband_rad / mag) if mag > 1e-12 else 0.0)
    return e


def dls_solve(
    jac: np.ndarray,
    task: np.ndarray,
    weights: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    damping: float,
    null: np.ndarray | None = None,
) -> np.ndarray:
    """Joint step x minimising ``|W (J x - task)|^2 + damping^2 |x|^2`` with ``lower <= x <= upper``.

    Saturation in the null space: solve; if a joint leaves its box, fix the worst one at its bound,
    take its motion out of the task and solve again with the others. ``null`` (a joint step) is
    added in the null space of the (weighted) task of the free joints.
    """
    n = jac.shape[1]
    jw = jac * weights[:, None]
    tw = task * weights
    free = np.ones(n, dtype=bool)
    fixed = np.zeros(n)
    lam2 = damping * damping
    eye_m = np.eye(jw.shape[0])
    x = np.zeros(n)
    for _ in range(n + 1):
        jf = jw * free[None, :]
        rhs = tw - jw @ fixed
        a = jf @ jf.T + lam2 * eye_m
        y = np.linalg.solve(a, rhs)
        x = fixed + jf.T @ y
        if null is not None:
            z = null * free
            # (I - J^+ J) z with the damped pseudo-inverse of the free columns
            x = x + z - jf.T @ np.linalg.solve(a, jf @ z)
        over = np.maximum(x - upper, 0.0) + np.maximum(lower - x, 0.0)
        over[~free] = 0.0
        if not np.any(over > 1e-12):
            return x
        k = int(np.argmax(over))
        free[k] = False
        fixed[k] = min(max(x[k], lower[k]), upper[k])
        if not free.any():
            break
    return np.clip(x, lower, upper)


def adaptive_damping(jac: np.ndarray, cfg: ReachConfig) -> float:
    """The damping for this Jacobian: ``damping_m`` away from singularities, rising to
    ``damping_max_m`` as the smallest singular value of the position rows goes to zero."""
    s_min = float(np.linalg.svd(jac[:3], compute_uv=False)[-1])
    eps = cfg.singular_value_threshold
    if s_min >= eps:
        return cfg.damping_m
    f = 1.0 - (s_min / eps) ** 2
    return math.sqrt(cfg.damping_m**2 + f * (cfg.damping_max_m**2 - cfg.damping_m**2))


@dataclass
class IKResult:
    """Offline inverse kinematics: the joint angles (deg, ARM order), and how close they came."""

    q_deg: np.ndarray
    position_error_m: float
    orientation_error_deg: float
    iterations: int
    converged: bool

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(ARM, self.q_deg, strict=True)}


def solve_ik(
    target_m: Sequence[float],
    base_joints_deg: Mapping[str, float],
    kinematics: ArmModel | HumanoidGeometry | None = None,
    grasp: GraspGeometry | None = None,
    config: ReachConfig | None = None,
    limits: ArmLimits | None = None,
    start_deg: Mapping[str, float] | None = None,
    tolerance_m: float = 0.002,
    orientation_tolerance_deg: float | None = None,
    iterations: int = 120,
    restarts: Sequence[Mapping[str, float]] = (),
) -> IKResult:
    """Arm angles that put the grasp point at ``target_m`` with the reach orientation.

    The same damped least squares as the controller, iterated offline from ``start_deg`` (default:
    the arm joints of ``base_joints_deg``), then from each of ``restarts`` until one converges.
    ``kinematics`` defaults to the nominal model; pass a robot's true geometry to ask whether
    that robot can reach a point. ``converged``: position within ``tolerance_m`` and orientation
    within ``orientation_tolerance_deg`` (default: the config's), inside the joint limits less the
    margin.
    """
    hk = arm_model(kinematics)
    grasp = grasp or GraspGeometry.for_block()
    cfg = (config or ReachConfig()).validate()
    lim = limits or ArmLimits.nominal()
    tol_deg = cfg.orientation_tolerance_deg if orientation_tolerance_deg is None else orientation_tolerance_deg
    target = np.asarray(target_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(target)):
        raise ReachError(f"solve_ik: target {target.tolist()} is not finite")
    lo = lim.min_deg + cfg.joint_margin_deg
    hi = lim.max_deg - cfg.joint_margin_deg
    base = {n: float(base_joints_deg.get(n, 0.0)) for n in HUMANOID_JOINT_NAMES}
    starts = [start_deg if start_deg is not None else base, *restarts]
    pref = np.array([cfg.preferred_deg.get(n, 0.5 * (lo[i] + hi[i])) for i, n in enumerate(ARM)])
    weights = np.array([1.0, 1.0, 1.0, cfg.rotation_weight_m, cfg.rotation_weight_m, cfg.rotation_weight_m])
    best: IKResult | None = None
    torso = hk.torso_deg(base)
    db = math.radians(cfg.orientation_deadband_deg)
    ik = cfg.ik
    for s in starts:
        q = np.clip(np.array([float(s.get(n, base[n])) for n in ARM]), lo, hi)
        it = best_it = 0
        best_dist = math.inf
        for it in range(1, iterations + 1):  # noqa: B007 (the count is reported)
            g, nrm, ax, jg, shoulder = hk.task(torso, q, grasp)
            e_p = target - g
            e_r = orientation_error(nrm, ax, UP, desired_axis(shoulder, target), db)
            dist = float(np.linalg.norm(e_p))
            if dist > ik.step_max_m:
                e_p = e_p * (ik.step_max_m / dist)
            task = np.concatenate([e_p, np.clip(e_r, -ik.rotation_step_max_rad, ik.rotation_step_max_rad)])
            # the posture pull only while far: near the goal it would bias the solution
            null = ik.null_gain * np.radians(pref - q) if dist > ik.null_beyond_m else None
            step = ik.joint_step_max_rad
            dq = dls_solve(jg, task, weights, np.maximum(np.radians(lo - q), -step),
                           np.minimum(np.radians(hi - q), step), adaptive_damping(jg, cfg), null)
            q = np.clip(q + np.degrees(dq), lo, hi)
            if dist < ik.done_tolerance_share * tolerance_m and float(np.max(np.abs(dq))) < ik.done_step_rad:
                break
            # stalled far from the goal (a limit or the arm's length in the way): give up on this start
            if dist < best_dist - ik.progress_m:
                best_dist, best_it = dist, it
            elif it - best_it > ik.stall_iterations:
                break
        g, nrm, ax, _, shoulder = hk.task(torso, q, grasp)
        pos_err = float(np.linalg.norm(target - g))
        rot_err = max(angle_deg(nrm, UP), angle_deg(ax, desired_axis(shoulder, target)))
        res = IKResult(q.copy(), pos_err, rot_err, it, pos_err <= tolerance_m and rot_err <= tol_deg)
        if best is None or (res.converged and not best.converged) or (
            res.converged == best.converged and res.position_error_m < best.position_error_m
        ):
            best = res
        if res.converged:
            break
    assert best is not None
    return best

