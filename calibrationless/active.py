"""Active choice of reference points: the next ones go where the current localiser should improve most.

A small ensemble is kept trained on the samples collected so far (warm-started every round, so a
round costs a few hundred optimiser steps); each candidate reference point carries a few feature
rows (what the humanoid is expected to observe there), where the ensemble's disagreement is read; a
candidate's expected improvement is the demand-weighted variance it would remove around it, and a
batch is picked greedily, each pick removing that variance so that a batch does not cluster.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from calibrationless.features import ScalingLimits
from calibrationless.model import LocaliserModel

log = logging.getLogger(__name__)


class ActiveError(ValueError):
    """Bad active-choice settings or inputs."""


@dataclass(frozen=True)
class ActiveSettings:
    """How the active choice runs: the coverage seed set, the batch, the chooser's ensemble, the
    candidate pool and the demand and diversity terms (lengths in metres)."""

    seed_rps: int = 12  # coverage reference points collected before the first model exists
    batch_rps: int = 2  # reference points chosen per round (one retrain per round)
    members: int = 4  # ensemble members of the chooser's model
    first_steps: int = 600  # optimiser steps of the first model (from scratch)
    steps: int = 150  # optimiser steps of every later round (warm start)
    lr: float = 3e-3  # learning rate of the warm-started rounds
    recipe: str = "edge-ensemble"  # recipe of the chooser's model (its ensemble size set by ``members``)
    candidates: int = 192  # candidate reference points in the pool
    views: int = 3  # predicted observations per candidate
    diversity_m: float = 0.06  # a pick damps candidates within about this distance of it
    demand_floor: float = 0.25  # reach demand far from the demanded region (of 1 at its centre)

    def validate(self) -> None:
        for name in ("seed_rps", "batch_rps", "members", "candidates", "views"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ActiveError(f"active settings: {name} must be an integer >= 1 (got {v!r})")
        if self.members < 2:
            raise ActiveError(f"active settings: members must be >= 2 for a disagreement (got {self.members})")
        for name in ("first_steps", "steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ActiveError(f"active settings: {name} must be an integer >= 1 (got {v!r})")
        for name in ("lr", "diversity_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ActiveError(f"active settings: {name} must be a finite number > 0 (got {v!r})")
        if not 0.0 <= self.demand_floor <= 1.0:
            raise ActiveError(f"active settings: demand_floor must lie in [0, 1] (got {self.demand_floor!r})")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping | None) -> ActiveSettings:
        try:
            s = cls(**dict(d or {}))
        except TypeError as exc:
            raise ActiveError(f"active settings: {exc}") from None
        s.validate()
        return s


@dataclass(frozen=True)
class ReachDemand:
    """Where reaches will be asked for: a Gaussian bump over the workspace (root frame, m) on a floor,
    1 at ``centre_m``, ``floor`` far away."""

    centre_m: tuple[float, float, float]
    spread_m: tuple[float, float, float]
    floor: float = 0.25

    def __post_init__(self) -> None:
        c, s = np.asarray(self.centre_m, dtype=float), np.asarray(self.spread_m, dtype=float)
        if c.shape != (3,) or s.shape != (3,) or not np.all(np.isfinite(c)) or not np.all(s > 0):
            raise ActiveError("reach demand: centre_m needs 3 finite coordinates and spread_m 3 positive lengths")
        if not 0.0 <= self.floor <= 1.0:
            raise ActiveError(f"reach demand: floor must lie in [0, 1] (got {self.floor!r})")

    @classmethod
    def over_box(cls, lo_m: Sequence[float], hi_m: Sequence[float], floor: float = 0.25) -> ReachDemand:
        """The default: objects lie on the table in front of the robot, so the demand peaks over the
        box's middle in x and y and low in z (a quarter of its height above the bottom, near the
        table top), spread over about a third of the box."""
        lo, hi = np.asarray(lo_m, dtype=float), np.asarray(hi_m, dtype=float)
        size = hi - lo
        centre = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2] + 0.25 * size[2])
        return cls(tuple(float(v) for v in centre), tuple(float(v) for v in 0.35 * size), floor)  # type: ignore[arg-type]

    def weight(self, points_m: np.ndarray) -> np.ndarray:
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        z = (p - np.asarray(self.centre_m)) / np.asarray(self.spread_m)
        return self.floor + (1.0 - self.floor) * np.exp(-0.5 * np.sum(z * z, axis=1))

    def to_dict(self) -> dict:
        return {"centre_m": list(self.centre_m), "spread_m": list(self.spread_m), "floor": self.floor}


def choose_batch(points_m: np.ndarray, uncertainty: np.ndarray, demand: np.ndarray, n: int,
                 diversity_m: float, allowed: np.ndarray | None = None,
                 taken_m: np.ndarray | None = None) -> list[int]:
    """Indices of ``n`` candidates where the demand-weighted uncertainty should drop most.

    A reference point at candidate i is taken to remove the share ``k_ij = exp(-d_ij^2 / (2 l^2))``
    (``l = diversity_m``) of the variance ``u_j^2`` at every candidate j, so its expected improvement is
    ``sum_j demand_j u_j^2 k_ij``: high where the localiser is unsure AND reaches are asked, over a
    neighbourhood, not at one isolated edge point. Picks are greedy; after each the variances near it
    are reduced by that share, which is what keeps a batch from clustering. The reference points
    already taken (``taken_m``, (M, 3)) have removed their share before the first pick: an ensemble
    trained on few samples is only weakly less sure far from them, so without it a round would go
    back to the same demanded spot. Only ``allowed`` candidates (default all) are picked;
    non-finite uncertainties count as no information there.
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    u = np.asarray(uncertainty, dtype=float).reshape(-1)
    w = np.asarray(demand, dtype=float).reshape(-1)
    if not (len(p) == len(u) == len(w)):
        raise ActiveError(f"choose_batch: {len(p)} points, {len(u)} uncertainties and {len(w)} demands")
    ok = np.ones(len(p), dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool).copy()
    ok &= np.isfinite(u)
    var = np.where(np.isfinite(u), u, 0.0) ** 2
    d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=2)
    k = np.exp(-0.5 * d2 / diversity_m**2)
    if taken_m is not None and len(taken_m):
        q = np.asarray(taken_m, dtype=float).reshape(-1, 3)
        dq = np.sum((q[:, None, :] - p[None, :, :]) ** 2, axis=2)
        var = var * np.prod(1.0 - np.exp(-0.5 * dq / diversity_m**2), axis=0)
    chosen: list[int] = []
    for _ in range(min(n, int(ok.sum()))):
        gain = k @ (w * var)
        gain[~ok] = -np.inf
        i = int(np.argmax(gain))
        if not np.isfinite(gain[i]):
            break
        chosen.append(i)
        ok[i] = False
        var = var * (1.0 - k[i])
    return chosen


class ActiveModel:
    """The chooser's localiser: a small ensemble of the settings' recipe, retrained each round on all
    samples so far (the first round from scratch, later ones warm-started), and its disagreement at
    candidate observations."""

    def __init__(self, settings: ActiveSettings, scaling: ScalingLimits, seed: int = 0) -> None:
        from calibrationless.train.recipes import resolve_recipe

        settings.validate()
        base = resolve_recipe(settings.recipe)
        if base.engine != "torch":
            raise ActiveError(f"active choice needs a torch-engine recipe, '{base.name}' is not")
        self.settings = settings
        self.recipe = dataclasses.replace(base, name=f"{base.name}[active {settings.members}]",
                                          ensemble=settings.members, epochs=settings.first_steps)
        self.scaling = scaling
        self.seed = int(seed)
        self.model: LocaliserModel | None = None
        self._localiser = None
        self.rounds = 0
        self.cpu_s = 0.0  # process CPU time of every update and scoring so far

    def update(self, features: np.ndarray, targets_m: np.ndarray) -> None:
        """Retrain on every sample so far (warm start after the first round)."""
        from calibrationless.runtime import Localiser
        from calibrationless.train.fitting import fit

        t0 = time.process_time()
        s = self.settings
        if self.model is None:
            (m,) = fit(self.recipe, features, targets_m, self.scaling, seed=self.seed, epochs=s.first_steps)
        else:
            (m,) = fit(self.recipe, features, targets_m, self.scaling, seed=self.seed, epochs=s.steps,
                       init_model=self.model, lr=s.lr)
        self.model = m
        self._localiser = Localiser.from_model(m)
        self.rounds += 1
        self.cpu_s += time.process_time() - t0

    def uncertainty(self, view_features: np.ndarray) -> np.ndarray:
        """(N,) expected error at each candidate: the norm of the ensemble's spread (m), averaged over
        the candidate's finite feature rows ``view_features`` (N, V, F); NaN for a candidate with none
        (or before the first update)."""
        v = np.asarray(view_features, dtype=float)
        if v.ndim != 3:
            raise ActiveError(f"uncertainty: view features must be (candidates, views, features), got {v.shape}")
        out = np.full(v.shape[0], np.nan)
        if self._localiser is None:
            return out
        t0 = time.process_time()
        rows = v.reshape(-1, v.shape[2])
        ok = np.all(np.isfinite(rows), axis=1)
        spread = np.full(rows.shape[0], np.nan)
        if np.any(ok):
            _, std = self._localiser.predict_with_uncertainty(rows[ok])
            spread[ok] = np.linalg.norm(std, axis=1)
        spread = spread.reshape(v.shape[0], v.shape[1])
        has = np.any(np.isfinite(spread), axis=1)
        out[has] = np.nanmean(spread[has], axis=1)
        self.cpu_s += time.process_time() - t0
        return out


class ActiveChooser:
    """One round of the active choice over a fixed candidate pool: retrain, score, pick a batch.

    ``points_m`` (N, 3) are the candidates (root frame), ``view_features`` (N, V, F) what the humanoid
    is expected to observe at each, ``demand`` the reach demand. A candidate is used once.
    """

    def __init__(self, settings: ActiveSettings, scaling: ScalingLimits, points_m: np.ndarray,
                 view_features: np.ndarray, demand: ReachDemand, seed: int = 0) -> None:
        self.settings = settings
        self.points = np.asarray(points_m, dtype=float).reshape(-1, 3)
        self.views = np.asarray(view_features, dtype=float)
        if self.views.shape[0] != len(self.points):
            raise ActiveError(f"active chooser: {len(self.points)} candidates but {self.views.shape[0]} view sets")
        self.demand = demand.weight(self.points)
        self.model = ActiveModel(settings, scaling, seed)
        self.used = np.zeros(len(self.points), dtype=bool)

    def next_batch(self, features: np.ndarray, targets_m: np.ndarray, n: int | None = None,
                   taken_m: np.ndarray | None = None) -> list[int]:
        """Candidate indices of the next batch given every sample so far (retrains first) and the
        reference points already taken (``taken_m``; default: the chosen candidates)."""
        n = self.settings.batch_rps if n is None else int(n)
        self.model.update(features, targets_m)
        u = self.model.uncertainty(self.views)
        if taken_m is None:
            taken_m = self.points[self.used]
        picked = choose_batch(self.points, u, self.demand, n, self.settings.diversity_m, allowed=~self.used,
                              taken_m=taken_m)
        self.used[picked] = True
        log.debug("active round %d: %d samples, picked %s (uncertainty %s mm)", self.model.rounds, len(targets_m),
                 picked, np.round(u[picked] * 1000, 1).tolist())
        return picked

    def mark_used(self, points_m: np.ndarray, tol_m: float = 1e-6) -> None:
        """Mark the candidates at ``points_m`` as used (a resumed collection's chosen points)."""
        for p in np.asarray(points_m, dtype=float).reshape(-1, 3):
            self.used |= np.linalg.norm(self.points - p, axis=1) <= tol_m
