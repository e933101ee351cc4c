"""The collision guard: minimum distances between both robots and the table, with a margin.

More in ``docs/modules.md`` (section ``controller.safety``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from controller.distances import _dot3, _seg_aabb_soa, _segseg_soa
from controller.guard_verdicts import GuardError, GuardStats, GuardStatus, Pair, PlanCheck, RetreatPlan
from controller.retreat import complete_pose, retreat_candidates, retreat_ends
from controller.trajectory import MotionLimits, PlannedMove
from drivers.description import (
    HUMANOID_JOINT_NAMES,
    KATANA_GRIPPER_NAME,
    KATANA_MOTOR_NAMES,
    KATANA_PARK_DEG,
    CollisionModel,
    humanoid_vector,
    placer_vector,
)

log = logging.getLogger(__name__)

# How much closer a pair that starts inside its margin may come during a retreat (m).
START_VIOLATION_TOLERANCE_M = 0.002


@dataclass(frozen=True)
class SafePoses:
    """Where each robot goes when the guard stops a move: out of the shared workspace.

    The humanoid stands upright, looking ahead, its left arm lifted out to the side and forward with
    the elbow bent, the hand at shoulder-to-head height (it clears the workspace by about 12 cm and
    is reached without sweeping low over the table, which a hanging arm is not); the placer parks
    upright over its base with the gripper turned away from the humanoid (``KATANA_PARK_DEG``).
    Joints not named keep their current position.
    """

    humanoid_deg: Mapping[str, float] = field(
        default_factory=lambda: {
            "torso_pitch": 0.0,
            "torso_roll": 0.0,
            "torso_yaw": 0.0,
            "neck_pitch": 0.0,
            "neck_roll": 0.0,
            "neck_yaw": 0.0,
            "l_shoulder_pitch": -60.0,
            "l_shoulder_roll": 90.0,
            "l_shoulder_yaw": 0.0,
            "l_elbow": 60.0,
            "l_wrist_prosup": 0.0,
            "l_wrist_pitch": 0.0,
            "l_wrist_yaw": 0.0,
        }
    )
    placer_deg: Mapping[str, float] = field(default_factory=lambda: dict(KATANA_PARK_DEG))


DEFAULT_SAFE_POSES = SafePoses()


# --------------------------------------------------------------------------------------------------
# the guard


def _norm_pair(a: str, b: str) -> frozenset[str]:
    return frozenset((a, b))


def default_capsule_pairs(specs, check_self: bool, margin_m: float, self_margin_m: float):
    """(i, j, default margin) of the capsule pairs the guard checks.

    Every humanoid body against every placer body; the placer's moving parts beyond link 2 against
    its own column (link 2 turns on top of it); with ``check_self``, the humanoid's forearm and hand
    against its torso and head, and the upper arm against the head (it meets the torso at the
    shoulder by construction).
    """
    out = []
    hum = [i for i, c in enumerate(specs) if c.robot == "humanoid"]
    pla = [i for i, c in enumerate(specs) if c.robot == "placer"]
    for i in hum:
        for j in pla:
            out.append((i, j, margin_m))
    base = [j for j in pla if specs[j].group == "placer_base"]
    for i in pla:
        if specs[i].group != "placer_base" and specs[i].name != "placer_link2":
            out.extend((i, j, margin_m) for j in base)
    if check_self:
        for i in hum:
            lower_limb = specs[i].group == "hand" or specs[i].name == "forearm"
            for j in hum:
                if (lower_limb and specs[j].group in ("torso", "head")) or (
                    specs[i].name == "upper_arm" and specs[j].name == "head"
                ):
                    out.append((i, j, self_margin_m))
    return out


class CollisionGuard:
    """Minimum distances on a :class:`CollisionModel`, with margins per pair.

    The per-tick :meth:`watch` keeps each robot's capsules from its previous call and recomputes
    only those of a robot whose reading changed (one robot usually holds while the other moves);
    ``reuse_unchanged_robot = False`` (on the class or an instance) turns that off, for comparison.

    ``margin_m`` applies to every pair between the robots and against the table; self pairs (the
    humanoid's forearm and hand against its torso and head, the upper arm against the head) use
    ``self_margin_m`` and are left out with ``check_self=False``. ``pair_margins`` overrides single
    pairs: keys are pairs of body names, body groups (``"hand"``, ``"block"``, ``"placer_link"``, ...)
    or robots (``"humanoid"``, ``"placer"``), values a margin in metres or ``None`` to exempt the
    pair; a more specific key (body over group over robot) wins.

    ``plan_clearance_m`` is added to the margin when checking plans, so that a move that passed its
    check does not trip the watchdog because the measured motion lags the plan a little.
    ``sweep_factor`` scales the allowance for motion between the samples of a checked plan.
    """

    def __init__(
        self,
        model: CollisionModel,
        margin_m: float = 0.03,
        pair_margins: Mapping[tuple[str, str], float | None] | None = None,
        check_self: bool = True,
        self_margin_m: float = 0.005,
        plan_clearance_m: float = 0.01,
        sweep_factor: float = 1.25,
        fixed_humanoid_deg: Mapping[str, float] | None = None,
    ) -> None:
        for name, v in (("margin_m", margin_m), ("self_margin_m", self_margin_m),
                        ("plan_clearance_m", plan_clearance_m), ("sweep_factor", sweep_factor)):
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"CollisionGuard: {name} is {v} (must be finite and >= 0)")
        self.model = model
        self.margin_m = float(margin_m)
        self.self_margin_m = float(self_margin_m)
        self.plan_clearance_m = float(plan_clearance_m)
        self.sweep_factor = float(sweep_factor)
        self.stats = GuardStats()
        self.fixed_humanoid_deg = dict(fixed_humanoid_deg or {})
        unknown = set(self.fixed_humanoid_deg) - set(HUMANOID_JOINT_NAMES)
        if unknown:
            raise ValueError(f"CollisionGuard: fixed_humanoid_deg names unknown joints {sorted(unknown)}")
        self._build_pairs(pair_margins or {}, check_self)
        self._watch_cache: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        robots = np.asarray(model.robots)
        self._robot_capsules = {r: np.flatnonzero(robots == r) for r in ("humanoid", "placer")}

    reuse_unchanged_robot = True

    # pair table ---------------------------------------------------------------------------------

    def _build_pairs(self, overrides: Mapping[tuple[str, str], float | None], check_self: bool) -> None:
        m = self.model
        specs = m.capsules_specs
        names = [c.name for c in specs]
        known = {k for key in [(c.name, c.group, c.robot) for c in specs] for k in key}
        known |= {b.name for b in m.boxes} | {b.group for b in m.boxes}
        rules: dict[frozenset[str], tuple[int, float | None]] = {}
        for key, value in overrides.items():
            if len(key) != 2 or any(k not in known for k in key):
                raise ValueError(f"CollisionGuard: pair_margins key {key!r} names an unknown body or group "
                                 f"(known: {', '.join(sorted(known))})")
            if value is not None and (not math.isfinite(value)):
                raise ValueError(f"CollisionGuard: pair_margins[{key!r}] is {value} (must be finite or None)")
            rules[_norm_pair(*key)] = (0, value)

        def margin_for(a: tuple[str, ...], b: tuple[str, ...], default: float) -> float | None:
            # a and b list a body's names from the most to the least specific (name, group, robot);
            # the rule whose key is the most specific in total wins
            best: tuple[int, float | None] | None = None
            for ia, ka in enumerate(a):
                for ib, kb in enumerate(b):
                    rule = rules.get(_norm_pair(ka, kb))
                    score = -(ia + ib)
                    if rule is not None and (best is None or score > best[0]):
                        best = (score, rule[1])
            return default if best is None else best[1]

        keys = [(c.name, c.group, c.robot) for c in specs]
        box_keys = [(b.name, b.group) for b in m.boxes]
        cap_pairs: list[tuple[int, int, float]] = []
        box_pairs: list[tuple[int, int, float]] = []
        for i, j, default in default_capsule_pairs(specs, check_self, self.margin_m, self.self_margin_m):
            mg = margin_for(keys[i], keys[j], default)
            if mg is not None:
                cap_pairs.append((i, j, mg))
        for k, box in enumerate(m.boxes):
            for i, c in enumerate(specs):
                if c.group == "placer_base" or (box.group == "placer_base" and c.name == "placer_link2"):
                    continue  # the column stands on the table; link 2 turns on top of the column
                mg = margin_for(keys[i], box_keys[k], self.margin_m)
                if mg is not None:
                    box_pairs.append((i, k, mg))
        self.pairs: list[Pair] = [(names[i], names[j]) for i, j, _ in cap_pairs] + [
            (names[i], m.boxes[k].name) for i, k, _ in box_pairs
        ]
        self.margins_m = np.array([mg for *_, mg in cap_pairs] + [mg for *_, mg in box_pairs], dtype=float)
        self._ci = np.array([i for i, _, _ in cap_pairs], dtype=int)
        self._cj = np.array([j for _, j, _ in cap_pairs], dtype=int)
        self._bi = np.array([i for i, _, _ in box_pairs], dtype=int)
        self._bk = np.array([k for _, k, _ in box_pairs], dtype=int)
        radii = m.radii_m
        self._rsum = radii[self._ci] + radii[self._cj]
        self._rbox = radii[self._bi]
        if box_pairs:
            poses = np.array([m.boxes[k].root_T_box for k in self._bk])
            self._box_R = poses[:, :3, :3]
            self._boxes_axis_aligned = bool(np.allclose(self._box_R, np.eye(3), atol=1e-15))
            self._box_c = poses[:, :3, 3].T[:, None, :]  # (3, 1, B)
            self._box_h = np.array([m.boxes[k].half_extents_m for k in self._bk], dtype=float).T[:, None, :]
        # which robot each pair's bodies belong to (for the motion allowance of plan checks)
        self._pair_bodies = np.concatenate([np.stack([self._ci, self._cj], 1),
                                            np.stack([self._bi, np.full_like(self._bi, -1)], 1)])

    # distances ----------------------------------------------------------------------------------

    def _distances_from_capsules(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Pair distances (N, P) from capsule end points given as (3, N, C) coordinate arrays."""
        out = np.empty((p0.shape[1], len(self.pairs)))
        nc = self._ci.size
        if nc:
            ci, cj = self._ci, self._cj
            out[:, :nc] = _segseg_soa(p0[:, :, ci], p1[:, :, ci], p0[:, :, cj], p1[:, :, cj])[0] - self._rsum
        if self._bi.size:
            # into each box's frame: R^T (p - c)
            a = p0[:, :, self._bi] - self._box_c
            b = p1[:, :, self._bi] - self._box_c
            if not self._boxes_axis_aligned:
                a = np.einsum("pji,jnp->inp", self._box_R, a)
                b = np.einsum("pji,jnp->inp", self._box_R, b)
            out[:, nc:] = _seg_aabb_soa(a, b, self._box_h) - self._rbox
        return out

    def distances(self, humanoid_deg, placer_deg) -> np.ndarray:
        """Surface distances (N, P) of every pair (``self.pairs`` order) for N configurations.

        ``humanoid_deg``: (16,) / (N,16) in ``HUMANOID_JOINT_NAMES`` order, or a mapping by name;
        ``placer_deg``: (5,) / (N,5) motor angles, or a mapping (the gripper is ignored). A mapping
        must hold every joint that moves a body (the eyes may be left out), or the guard's
        ``fixed_humanoid_deg`` must give it (joints that no bus reports); otherwise ``ValueError``.
        """
        p0, p1 = self.model.capsules_soa(self._humanoid_input(humanoid_deg), self._placer_input(placer_deg))
        return self._distances_from_capsules(p0, p1)

    def _humanoid_input(self, joints):
        if not isinstance(joints, Mapping):
            return joints
        merged = {**self.fixed_humanoid_deg, **joints}
        missing = [n for n in HUMANOID_JOINT_NAMES if n not in merged and not n.startswith("eyes_")]
        if missing:
            raise ValueError(f"collision guard: no position for humanoid joint(s) {', '.join(missing)} "
                             f"(measure them or give them in fixed_humanoid_deg)")
        return merged

    @staticmethod
    def _placer_input(motors):
        if isinstance(motors, Mapping):
            missing = [n for n in KATANA_MOTOR_NAMES if n not in motors]
            if missing:
                raise ValueError(f"collision guard: no position for placer motor(s) {', '.join(missing)}")
        return motors

    def min_distances(self, humanoid_joints_deg, placer_motors_deg) -> dict[Pair, float]:
        """The distance of every checked pair, in metres (negative: the bodies overlap)."""
        d = self.distances(humanoid_joints_deg, placer_motors_deg)[0]
        return {pair: float(v) for pair, v in zip(self.pairs, d, strict=True)}

    # runtime watchdog ---------------------------------------------------------------------------

    def _capsules_of(self, robot: str, vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One robot's capsule end points (3, 1, C_robot) for one configuration, reused while the
        configuration is the one of the previous call."""
        cached = self._watch_cache.get(robot)
        if cached is not None and self.reuse_unchanged_robot and np.array_equal(cached[0], vec):
            return cached[1], cached[2]
        m = self.model
        idx = self._robot_capsules[robot]
        if robot == "humanoid":
            f, off = m.humanoid.frames(vec), 0
        else:
            f, off = m.placer.frames(vec), m.humanoid.N_FRAMES
        p0 = np.einsum("ncij,cj->inc", f[:, m._fa[idx] - off, :3, :], m._pa[idx])
        p1 = np.einsum("ncij,cj->inc", f[:, m._fb[idx] - off, :3, :], m._pb[idx])
        self._watch_cache[robot] = (vec.copy(), p0, p1)
        return p0, p1

    def _watch_distances(self, measured_humanoid, measured_placer) -> np.ndarray:
        hv = humanoid_vector(self._humanoid_input(measured_humanoid))
        pv = placer_vector(self._placer_input(measured_placer))
        if hv.ndim != 1 or pv.ndim != 1:
            return self.distances(measured_humanoid, measured_placer)[0]
        h0, h1 = self._capsules_of("humanoid", hv)
        q0, q1 = self._capsules_of("placer", pv)
        # capsules_specs order: the humanoid's capsules, then the placer's
        return self._distances_from_capsules(np.concatenate([h0, q0], axis=2), np.concatenate([h1, q1], axis=2))[0]

    def watch(self, measured_humanoid, measured_placer) -> GuardStatus:
        """``stop`` when any pair is closer than its margin at the measured positions."""
        self.stats.watch_calls += 1
        clearance = self._watch_distances(measured_humanoid, measured_placer) - self.margins_m
        k = int(np.argmin(clearance))
        dist = float(clearance[k] + self.margins_m[k])
        if clearance[k] < 0.0:
            self.stats.stops += 1
            log.warning("guard stop: %s-%s at %.1f mm (margin %.1f mm)", *self.pairs[k], dist * 1e3,
                        self.margins_m[k] * 1e3)
            return GuardStatus("stop", self.pairs[k], dist, self.pairs[k])
        d = clearance + self.margins_m
        j = int(np.argmin(d))
        return GuardStatus("ok", None, float(d[j]), self.pairs[j])

    # plans --------------------------------------------------------------------------------------

    def _configs(self, move_or_pose, t: np.ndarray, base, robot: str) -> np.ndarray:
        """(K, n) joint angles of one robot at the times ``t`` from a planned move or a fixed pose."""
        if robot == "humanoid":
            all_names, to_vec = HUMANOID_JOINT_NAMES, humanoid_vector
        else:
            all_names, to_vec = KATANA_MOTOR_NAMES, placer_vector
        fixed = self.fixed_humanoid_deg if robot == "humanoid" else {}
        if not isinstance(move_or_pose, PlannedMove):
            pose = self._humanoid_input(move_or_pose) if robot == "humanoid" else self._placer_input(move_or_pose)
            return np.broadcast_to(to_vec(pose), (t.size, len(all_names)))
        move = move_or_pose
        idx = []
        cols = []
        for j, name in enumerate(move.names):
            if name == KATANA_GRIPPER_NAME:
                continue
            if name not in all_names:
                raise ValueError(f"check_plan: {robot} move has unknown joint '{name}'")
            idx.append(all_names.index(name))
            cols.append(j)
        if isinstance(base, Mapping):
            base = {**fixed, **base}
        elif base is None and fixed:
            base = fixed
        if base is None:
            covered = set(move.names)
        elif isinstance(base, Mapping):
            covered = set(move.names) | set(base)
        else:  # a full vector
            covered = set(all_names)
        missing = [n for n in all_names if n not in covered and not n.startswith("eyes_")]
        if missing:
            raise ValueError(f"check_plan: the {robot} move does not cover {', '.join(missing)}; "
                             f"give the {robot} pose the other joints hold")
        out = np.empty((t.size, len(all_names)))
        out[:] = 0.0 if base is None else to_vec(base)
        out[:, idx] = move.positions_at(t)[:, cols]
        return out

    def check_plan(
        self,
        humanoid_move: PlannedMove | Mapping[str, float] | np.ndarray,
        placer_move: PlannedMove | Mapping[str, float] | np.ndarray,
        dt_s: float = 0.02,
        humanoid_pose: Mapping[str, float] | np.ndarray | None = None,
        placer_pose: Mapping[str, float] | np.ndarray | None = None,
        allow_start_violation: bool = False,
        clearance_m: float | None = None,
    ) -> PlanCheck:
        """Check a move of both robots (or of one while the other holds a pose) along its whole time.

        Each robot is given by a :class:`PlannedMove` (its joints; others from ``*_pose``) or a fixed
        pose. The trajectory is sampled every ``dt_s``; between two samples a pair's distance is
        bounded below by ``(d_k + d_k+1 - sweep) / 2``, where sweep is how far the two bodies' end
        points moved (times ``sweep_factor``), and that bound must stay at least margin +
        ``plan_clearance_m`` (or ``clearance_m`` when given). With ``allow_start_violation``
        (retreats), a pair already closer than that at the start passes as long as it gets no closer
        than it started.
        """
        check = self._evaluate_plan(humanoid_move, placer_move, dt_s, humanoid_pose, placer_pose,
                                    allow_start_violation, clearance_m)
        self.stats.plans_checked += 1
        if not check.ok:
            self.stats.plans_rejected += 1
            log.info("plan rejected: %s-%s at t=%.3f s (%.1f mm)", *check.pair, check.first_violation_t_s,
                     check.distance_m * 1e3)
        return check

    def _evaluate_plan(self, humanoid_move, placer_move, dt_s, humanoid_pose, placer_pose,
                       allow_start_violation, clearance_m) -> PlanCheck:
        dt = float(dt_s)
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"check_plan: dt_s is {dt_s} (must be finite and > 0)")
        duration = max(
            (m.duration_s for m in (humanoid_move, placer_move) if isinstance(m, PlannedMove)), default=0.0
        )
        k = int(math.floor(duration / dt + 1e-9)) + 1
        t = np.arange(k) * dt
        if t[-1] < duration - 1e-12:
            t = np.append(t, duration)
        qh = self._configs(humanoid_move, t, humanoid_pose, "humanoid")
        qp = self._configs(placer_move, t, placer_pose, "placer")
        p0, p1 = self.model.capsules_soa(qh, qp)
        d = self._distances_from_capsules(p0, p1)  # (K, P)
        threshold = self.margins_m + (self.plan_clearance_m if clearance_m is None else float(clearance_m))
        # lower bound of each pair's distance over each interval between samples
        if t.size > 1:
            dp0 = np.diff(p0, axis=1)
            dp1 = np.diff(p1, axis=1)
            step = np.sqrt(np.maximum(_dot3(dp0, dp0), _dot3(dp1, dp1)))  # (K-1, C)
            step = np.concatenate([step, np.zeros((step.shape[0], 1))], axis=1)  # index -1: a box
            sweep = self.sweep_factor * (step[:, self._pair_bodies[:, 0]] + step[:, self._pair_bodies[:, 1]])
            lower = np.minimum(np.minimum(d[:-1], d[1:]), 0.5 * (d[:-1] + d[1:] - sweep))
            bound = np.concatenate([lower, d[-1:]], axis=0)
        else:
            bound = d
        if allow_start_violation:
            # A pair that starts too close must not come closer (checked at the samples, with a
            # 2 mm tolerance): the move may only take it away.
            start_bad = d[0] < threshold
            if start_bad.any():
                threshold = np.where(start_bad, d[0] - START_VIOLATION_TOLERANCE_M, threshold)
                bound = np.where(start_bad[None, :], d, bound)
        flat_min = int(np.argmin(d))
        kmin, pmin = divmod(flat_min, d.shape[1])
        bad = bound < threshold
        if not bad.any():
            return PlanCheck(True, None, None, None, float(d[kmin, pmin]), self.pairs[pmin], t.size)
        kv = int(np.argmax(bad.any(axis=1)))
        pv = int(np.argmax(np.where(bad[kv], threshold - bound[kv], -np.inf)))
        return PlanCheck(False, float(t[kv]), self.pairs[pv], float(bound[kv, pv]), float(d[kmin, pmin]),
                         self.pairs[pmin], t.size)

    # retreat ------------------------------------------------------------------------------------

    def retreat_plan(
        self,
        humanoid_deg: Mapping[str, float],
        placer_deg: Mapping[str, float],
        humanoid_limits: MotionLimits,
        placer_limits: MotionLimits,
        safe: SafePoses = DEFAULT_SAFE_POSES,
        dt_s: float = 0.02,
    ) -> RetreatPlan:
        """Plan both robots (at rest, at the given positions) to their safe poses, checked.

        Tried in order: both together; the placer first, then the humanoid; the humanoid first,
        then the placer. The first that passes :meth:`check_plan` (allowing the start to lie inside
        the margin, never closer) is returned; :class:`GuardError` when none does.
        """
        h_now = {n: float(v) for n, v in humanoid_deg.items()}
        p_now = {n: float(v) for n, v in placer_deg.items() if n != KATANA_GRIPPER_NAME}
        ends = retreat_ends(humanoid_limits, placer_limits, h_now, p_now, safe)
        self.stats.retreats_planned += 1
        candidates = retreat_candidates(humanoid_limits, placer_limits, ends)

        failures = []
        for strategy, stages in candidates:
            checks = []
            h_pose, p_pose = dict(h_now), dict(p_now)
            for hm_, pm_ in stages:
                chk = self.check_plan(hm_, pm_, dt_s, humanoid_pose=complete_pose(h_pose, HUMANOID_JOINT_NAMES),
                                      placer_pose=complete_pose(p_pose, KATANA_MOTOR_NAMES), allow_start_violation=True)
                checks.append(chk)
                if not chk.ok:
                    break
                h_pose = {**h_pose, **dict(zip(hm_.names, hm_.end_deg, strict=True))}
                p_pose = {**p_pose, **dict(zip(pm_.names, pm_.end_deg, strict=True))}
            if all(c.ok for c in checks) and len(checks) == len(stages):
                log.info("retreat planned (%s)", strategy)
                return RetreatPlan(stages, strategy, checks)
            bad = checks[-1]
            failures.append(f"{strategy}: {bad.pair} at t={bad.first_violation_t_s:.2f} s")
        raise GuardError("retreat: no way to the safe poses passes the guard (" + "; ".join(failures) + ")")
