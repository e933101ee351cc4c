"""Where the block and the humanoid's gaze go during a reference-point collection.

More in ``docs/modules.md`` (section ``controller.placement``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from calibrationless.features import JOINT_NAMES
from drivers import description as desc
from drivers.description.gaze import GazeSolver

log = logging.getLogger(__name__)

PLACEMENTS = ("coverage", "random")  # what the planner lays out in advance
ACTIVE = "active"  # chosen while collecting (``controller.collect.active``), seeded with a coverage plan
COLLECT_PLACEMENTS = (ACTIVE, *PLACEMENTS)
_SHARED_TORSO_DRAWS = 5  # gaze draws tried with an attempt's shared torso before drawing another


class PlacementError(ValueError):
    """Bad placement input, or a workspace the checks leave (almost) nothing of."""


# --------------------------------------------------------------------------------------------------
# low-discrepancy sequence

_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29)


def scrambled_halton(n: int, dim: int, seed: int, start: int = 0) -> np.ndarray:
    """Points ``start .. start+n-1`` of a randomly digit-permuted Halton sequence in ``[0, 1)^dim``.

    Each base ``b`` (the first primes) gets an independent random permutation of its digits per digit
    position that keeps 0 fixed (so the sequence stays well defined for every index), drawn from
    ``seed``; this breaks the correlation between dimensions that plain Halton shows in higher bases
    while keeping its low discrepancy.
    """
    if dim < 1 or dim > len(_PRIMES):
        raise PlacementError(f"scrambled_halton: dim must be 1..{len(_PRIMES)}, got {dim}")
    if n < 0 or start < 0:
        raise PlacementError("scrambled_halton: n and start must be >= 0")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x4A17])
    idx = np.arange(start, start + n, dtype=np.int64) + 1  # skip the all-zero first point
    if n and int(idx[-1]) >= 2**40:
        raise PlacementError("scrambled_halton: index beyond 2^40")
    out = np.empty((n, dim))
    for d in range(dim):
        b = _PRIMES[d]
        # the permutations are drawn for every digit an index below 2^40 can have, in a fixed order,
        # so any window of the sequence is the same sequence
        digits = math.ceil(40 * math.log(2) / math.log(b)) + 1
        perms = np.stack([np.concatenate([[0], 1 + rng.permutation(b - 1)]) for _ in range(digits)])
        x = np.zeros(n)
        rem = idx.copy()
        scale = 1.0 / b
        for k in range(digits):
            x += perms[k][rem % b] * scale
            rem //= b
            scale /= b
        out[:, d] = x
    return out


# --------------------------------------------------------------------------------------------------
# workspace


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned box of block-centre positions in the root frame (m)."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo = np.asarray(self.min_m, dtype=float)
        hi = np.asarray(self.max_m, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise PlacementError("workspace: min_m and max_m need 3 finite coordinates each")
        if np.any(lo >= hi):
            raise PlacementError(f"workspace {lo.tolist()} .. {hi.tolist()} m is empty (need min < max per axis)")
        object.__setattr__(self, "min_m", tuple(float(v) for v in lo))
        object.__setattr__(self, "max_m", tuple(float(v) for v in hi))

    @classmethod
    def from_layout(cls, layout: desc.WorkcellLayout = desc.NOMINAL_LAYOUT) -> Workspace:
        return cls(tuple(layout.block_workspace_min_m), tuple(layout.block_workspace_max_m))  # type: ignore[arg-type]

    def contains(self, p_root: Sequence[float] | np.ndarray) -> bool:
        p = np.asarray(p_root, dtype=float)
        return bool(np.all(p >= self.min_m) and np.all(p <= self.max_m))

    def at(self, u: np.ndarray) -> np.ndarray:
        """Points at unit-cube coordinates ``u`` (N,3)."""
        lo, hi = np.asarray(self.min_m), np.asarray(self.max_m)
        return lo + np.asarray(u, dtype=float) * (hi - lo)

    def to_dict(self) -> dict:
        return {"min_m": list(self.min_m), "max_m": list(self.max_m)}


# --------------------------------------------------------------------------------------------------
# humanoid poses


@dataclass(frozen=True)
class PoseRanges:
    """How a humanoid pose that looks at a point is drawn (degrees; ranges are uniform ``(lo, hi)``):
    the torso and neck roll from ranges, a fixation point around the point, the neck's share of the
    gaze shift toward it with a little noise; the eyes do the rest."""

    torso_pitch_deg: tuple[float, float] = (0.0, 30.0)
    torso_roll_deg: tuple[float, float] = (-10.0, 10.0)
    torso_yaw_deg: tuple[float, float] = (-20.0, 20.0)
    neck_roll_deg: tuple[float, float] = (0.0, 0.0)
    neck_share: tuple[float, float] = (0.4, 1.0)  # share of the head turn toward the fixation the neck takes
    neck_jitter_deg: float = 2.0  # normal noise on the neck angles
    fixation_jitter_m: float = 0.03  # normal noise (per axis) of the fixation point around the block

    def ranges(self) -> dict[str, tuple[float, float]]:
        return {
            "torso_pitch": self.torso_pitch_deg,
            "torso_roll": self.torso_roll_deg,
            "torso_yaw": self.torso_yaw_deg,
            "neck_roll": self.neck_roll_deg,
        }

    def draw_torso(self, rng: np.random.Generator,
                   limits_deg: Mapping[str, tuple[float, float]] | None = None) -> dict[str, float]:
        """The torso and neck roll of one pose: uniform in the ranges, clipped to ``limits_deg``."""
        out = {}
        for n, (lo, hi) in self.ranges().items():
            v = rng.uniform(lo, hi)
            if limits_deg is not None and n in limits_deg:
                v = np.clip(v, *limits_deg[n])
            out[n] = float(v)
        return out

    def draw_gaze(self, rng: np.random.Generator,
                  p_root: Sequence[float] | np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
        """Where one pose looks: a fixation point around ``p_root``, the neck's share of the turn
        toward it and the neck's jitter (pitch, yaw) in degrees."""
        fixation = np.asarray(p_root, dtype=float) + rng.normal(0.0, self.fixation_jitter_m, 3)
        share = float(rng.uniform(*self.neck_share))
        jitter = (float(rng.normal(0.0, self.neck_jitter_deg)), float(rng.normal(0.0, self.neck_jitter_deg)))
        return fixation, share, jitter

    def validate_ranges(self, limits_deg: Mapping[str, tuple[float, float]]) -> None:
        """Raise ``PlacementError`` naming the first range that is not one or leaves the joint limits."""
        for name, (lo, hi) in self.ranges().items():
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise PlacementError(f"pose range '{name}' = [{lo:g}, {hi:g}] deg is not a range (need lo <= hi)")
            jlo, jhi = limits_deg[name]
            if lo < jlo or hi > jhi:
                raise PlacementError(
                    f"pose range '{name}' = [{lo:g}, {hi:g}] deg is outside the joint limits [{jlo:g}, {jhi:g}] deg"
                )
        lo, hi = self.neck_share
        if not 0.0 <= lo <= hi <= 1.0:
            raise PlacementError(f"neck_share = [{lo:g}, {hi:g}] must lie within [0, 1] with lo <= hi")
        for name in ("neck_jitter_deg", "fixation_jitter_m"):
            if not getattr(self, name) >= 0:
                raise PlacementError(f"pose spec: {name} must be >= 0")


@dataclass(frozen=True)
class PoseSpec(PoseRanges):
    """How a collection's humanoid poses are drawn: :class:`PoseRanges` plus the checks a proposal
    passes (the block in view, the angles inside the limits) and how hard to try."""

    image_margin_px: float = 40.0  # the nominal block projection keeps this far from every image edge
    limit_margin_deg: float = 0.5  # solved angles keep this far inside the joint limits
    max_draws: int = 30  # draws per proposal before the point is declared not viewable
    torso_hold: int = 2  # consecutive attempts that share a torso draw (the torso is the slow part)

    def validate(self, limits_deg: Mapping[str, tuple[float, float]]) -> None:
        self.validate_ranges(limits_deg)
        for name in ("image_margin_px", "limit_margin_deg"):
            if not getattr(self, name) >= 0:
                raise PlacementError(f"pose spec: {name} must be >= 0")
        if self.max_draws < 1 or self.torso_hold < 1:
            raise PlacementError("pose spec: max_draws and torso_hold must be >= 1")

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, d: Mapping) -> PoseSpec:
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        try:
            return cls(**kw)
        except TypeError as exc:
            raise PlacementError(f"pose spec: {exc}") from None


def stream_rng(seed: int, *keys: int) -> np.random.Generator:
    """A generator that depends only on ``seed`` and ``keys`` (counter-based streams)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, *[int(k) & 0xFFFFFFFF for k in keys]])


_PROPOSALS_KEPT = 512  # proposals a PoseSampler remembers (a few RPs' worth)


class PoseSampler:
    """Random humanoid poses (the joints the buses move) that look at a reference point.

    ``joint_names`` are the joints to return (the humanoid's bus joints); ``fixed_deg`` the joints
    no bus moves (e.g. the arm), used for the kinematics only.
    """

    def __init__(
        self,
        spec: PoseSpec,
        joint_names: Sequence[str],
        limits_deg: Mapping[str, tuple[float, float]],
        gaze: GazeSolver,
        fixed_deg: Mapping[str, float] | None = None,
        seed: int = 0,
    ) -> None:
        spec.validate({**desc.HUMANOID_JOINT_LIMITS_DEG, **limits_deg})
        self.spec = spec
        self.joint_names = tuple(joint_names)
        self.limits = {n: (float(lo), float(hi)) for n, (lo, hi) in limits_deg.items()}
        self.gaze = gaze
        self.fixed = dict(fixed_deg or {})
        self.seed = int(seed)
        # proposals are pure functions of (point, RP, attempt): the tour of an RP and its attempts
        # ask for the same ones, and each costs many gaze solutions
        self._proposed: dict[tuple, dict[str, float] | None] = {}

    def _inside(self, pose: Mapping[str, float]) -> bool:
        m = self.spec.limit_margin_deg
        for n in self.joint_names:
            lo, hi = self.limits[n]
            v = pose[n]
            # the eyes' vergence may rest on its lower limit (0: parallel eyes) without margin
            if not (lo + m <= v <= hi - m) and not (n == "eyes_vergence" and lo <= v <= hi - m):
                return False
        return True

    def propose(self, p_root: Sequence[float] | np.ndarray, rp_id: int, attempt: int) -> dict[str, float] | None:
        """The pose for attempt ``attempt`` at reference point ``rp_id`` (``None``: none found)."""
        key = (tuple(float(v) for v in np.asarray(p_root, dtype=float).reshape(3)), int(rp_id), int(attempt))
        if key not in self._proposed:
            if len(self._proposed) >= _PROPOSALS_KEPT:
                self._proposed.clear()
            self._proposed[key] = self._propose(key[0], key[1], key[2])
        pose = self._proposed[key]
        return None if pose is None else dict(pose)

    def _propose(self, p_root: Sequence[float], rp_id: int, attempt: int) -> dict[str, float] | None:
        s = self.spec
        rng = stream_rng(self.seed, 1, rp_id, attempt)
        # the torso has its own stream, shared by ``torso_hold`` consecutive attempts
        torso_rng = stream_rng(self.seed, 3, rp_id, attempt // s.torso_hold)
        p = np.asarray(p_root, dtype=float).reshape(3)
        shared = s.draw_torso(torso_rng, self.limits)
        for draw in range(s.max_draws):
            # the shared torso first (with fresh gaze draws); if it cannot see the point, new torsos
            base = {**self.fixed, **(shared if draw < _SHARED_TORSO_DRAWS else s.draw_torso(rng, self.limits))}
            fixation, share, jitter = s.draw_gaze(rng, p)
            pose = self.gaze.look_at(base, fixation, share, jitter)
            if not self._inside(pose):
                continue
            if not self.gaze.block_in_view(pose, p, s.image_margin_px):
                continue
            return {n: pose[n] for n in self.joint_names}
        return None

    def tour(self, p_root: Sequence[float] | np.ndarray, rp_id: int, n: int,
             speeds_deg_s: Mapping[str, float]) -> list[int]:
        """The order in which to visit the first ``n`` poses of an RP: pose 0 first, then greedily
        the nearest in time (the slowest joint's travel over its speed). Depends only on the
        poses, so a resumed collection visits them in the same order; poses that cannot be
        proposed go last."""
        v = np.array([max(float(speeds_deg_s.get(j, 1.0)), 1e-6) for j in self.joint_names])
        poses = [self.propose(p_root, rp_id, k) for k in range(n)]
        ok = [k for k, q in enumerate(poses) if q is not None]
        bad = [k for k, q in enumerate(poses) if q is None]
        if not ok:
            return list(range(n))
        q = {k: np.array([poses[k][j] for j in self.joint_names]) for k in ok}  # type: ignore[index]
        order = [ok[0]]
        left = ok[1:]
        while left:
            cur = q[order[-1]]
            t = [float(np.max(np.abs(q[k] - cur) / v)) for k in left]
            order.append(left.pop(int(np.argmin(t))))
        return order + bad


def nominal_features(gaze: GazeSolver, pose_deg: Mapping[str, float],
                     p_root: Sequence[float] | np.ndarray) -> np.ndarray | None:
    """The 21 feature values the humanoid is expected to observe of the block at ``p_root`` from
    ``pose_deg`` (every joint the features name): the block's centre and the box around its 8
    corners projected through the NOMINAL kinematics and cameras, the pose's angles as the
    encoders. ``None`` when the block leaves either image."""
    c = np.asarray(p_root, dtype=float).reshape(3)
    pts = np.vstack([c, c + desc.BLOCK_HALF_M * _CORNERS])
    w, h = gaze.camera.width_px, gaze.camera.height_px
    boxes = []
    for eye in ("left", "right"):
        uv = gaze.project(pose_deg, pts)[eye]
        if not np.all(np.isfinite(uv)):
            return None
        x0, y0 = uv[1:].min(axis=0)
        x1, y1 = uv[1:].max(axis=0)
        if x0 < 0 or y0 < 0 or x1 > w - 1 or y1 > h - 1:
            return None
        boxes.extend([uv[0, 0], uv[0, 1], x0, y0, x1 - x0, y1 - y0])
    return np.array([*boxes, *(float(pose_deg[j]) for j in JOINT_NAMES)], dtype=float)


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


# --------------------------------------------------------------------------------------------------
# reference points


@dataclass(frozen=True)
class ReferencePoint:
    """A planned block position (root frame, nominal) and the placer motors that put it there."""

    rp_id: int
    position_root_m: tuple[float, float, float]
    motors_deg: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"rp_id": self.rp_id, "position_root_m": list(self.position_root_m), "motors_deg": dict(self.motors_deg)}

    @classmethod
    def from_dict(cls, d: Mapping) -> ReferencePoint:
        try:
            pos = tuple(float(v) for v in d["position_root_m"])
            motors = {str(k): float(v) for k, v in d["motors_deg"].items()}
            if len(pos) != 3 or set(motors) != set(desc.KATANA_MOTOR_NAMES):
                raise ValueError("needs 3 coordinates and the 5 Katana motors")
            return cls(int(d["rp_id"]), pos, motors)  # type: ignore[arg-type]
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise PlacementError(f"reference point {d!r}: {exc}") from None


@dataclass
class PlacementReport:
    """How many candidates each check refused while planning."""

    candidates: int = 0
    refused: dict[str, int] = field(default_factory=dict)

    def refuse(self, reason: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1


class ReferencePointPlanner:
    """Plans reference points the placer can reach, the guard accepts and the humanoid can see.

    ``root_T_placer_base`` is the configured (measured) placer base; ``guard`` a
    :class:`controller.safety.CollisionGuard` (with the humanoid's fixed joints); ``neutral_pose_deg``
    the humanoid pose used for the static guard check (the head is solved to look at the point);
    ``motor_limits_deg`` the placer's limits for the IK.
    """

    def __init__(
        self,
        root_T_placer_base: np.ndarray,
        guard,
        workspace: Workspace,
        gaze: GazeSolver,
        neutral_pose_deg: Mapping[str, float],
        motor_limits_deg: Mapping[str, tuple[float, float]] | None = None,
        katana_geom: desc.KatanaGeometry = desc.NOMINAL_KATANA,
        image_margin_px: float = 40.0,
        clearance_m: float | None = None,
    ) -> None:
        self.root_T_base = np.asarray(root_T_placer_base, dtype=float)
        self.base_T_root = desc.invert_transform(self.root_T_base)
        self.guard = guard
        self.workspace = workspace
        self.gaze = gaze
        self.neutral = dict(neutral_pose_deg)
        self.motor_limits = dict(motor_limits_deg or desc.KATANA_MOTOR_LIMITS_DEG)
        self.geom = katana_geom
        self.image_margin_px = float(image_margin_px)
        self.clearance_m = clearance_m

    def check(self, p_root: Sequence[float] | np.ndarray) -> tuple[dict[str, float] | None, str | None]:
        """``(motors, None)`` for a usable point, else ``(None, reason)``: ``outside``, ``ik``,
        ``not_visible`` or ``guard``."""
        p = np.asarray(p_root, dtype=float).reshape(3)
        if not self.workspace.contains(p):
            return None, "outside"
        p_base = self.base_T_root[:3, :3] @ p + self.base_T_root[:3, 3]
        try:
            motors = desc.katana_ik(self.geom, p_base, limits_deg=self.motor_limits)
        except desc.UnreachableError:
            return None, "ik"
        look = self.gaze.look_at(self.neutral, p)
        if not self.gaze.block_in_view(look, p, self.image_margin_px):
            return None, "not_visible"
        h = {n: look[n] for n in desc.HUMANOID_JOINT_NAMES if n in look}
        chk = self.guard.check_plan(h, motors, clearance_m=self.clearance_m)
        if not chk.ok:
            return None, "guard"
        return motors, None

    def plan(self, k: int, placement: str = "coverage", seed: int = 0,
             start_motors_deg: Mapping[str, float] | None = None,
             speeds_deg_s: Mapping[str, float] | None = None) -> tuple[list[ReferencePoint], PlacementReport]:
        """``k`` reference points, ordered for short placer moves from ``start_motors_deg``."""
        if placement not in PLACEMENTS:
            raise PlacementError(f"placement must be one of {', '.join(PLACEMENTS)} (got {placement!r})")
        if k < 1:
            raise PlacementError(f"the number of reference points must be >= 1 (got {k})")
        report = PlacementReport()
        rng = stream_rng(seed, 2)
        chosen: list[tuple[np.ndarray, dict[str, float]]] = []
        batch = max(16, 2 * k)
        index = 0
        limit = 200 * k + 2000
        while len(chosen) < k:
            if report.candidates >= limit:
                raise PlacementError(
                    f"only {len(chosen)} of {k} reference points found in {report.candidates} candidates "
                    f"(refused: {report.refused}); the workspace {self.workspace.to_dict()} is mostly unusable"
                )
            if placement == "coverage":
                u = scrambled_halton(batch, 3, seed, start=index)
            else:
                u = rng.random((batch, 3))
            index += batch
            for p in self.workspace.at(u):
                report.candidates += 1
                motors, reason = self.check(p)
                if motors is None:
                    report.refuse(str(reason))
                    continue
                chosen.append((p, motors))
                if len(chosen) == k:
                    break
        order = tour_order([m for _, m in chosen], start_motors_deg, speeds_deg_s)
        rps = [
            ReferencePoint(i, tuple(float(v) for v in chosen[j][0]), dict(chosen[j][1]))  # type: ignore[arg-type]
            for i, j in enumerate(order)
        ]
        log.info("planned %d reference points from %d candidates (refused: %s)", k, report.candidates,
                 report.refused)
        return rps, report


def tour_order(motors: list[dict[str, float]], start: Mapping[str, float] | None,
          speeds: Mapping[str, float] | None) -> list[int]:
    """Greedy nearest-neighbour order by the slowest motor's travel time."""
    names = desc.KATANA_MOTOR_NAMES
    v = np.array([float((speeds or {}).get(n, desc.KATANA_MAX_SPEED_DEG_S[n])) for n in names])
    q = np.array([[m[n] for n in names] for m in motors])
    cur = np.array([float((start or desc.KATANA_PARK_DEG)[n]) for n in names])
    left = list(range(len(motors)))
    order = []
    while left:
        t = np.max(np.abs(q[left] - cur) / v, axis=1)
        j = left.pop(int(np.argmin(t)))
        order.append(j)
        cur = q[j]
    return order
