"""Placement ``active``: the collection's next reference points chosen where the localiser is least sure.

The candidate pool is a coverage plan of the planner (reachable, visible, guard-free), each
candidate with the observations the humanoid is expected to make there (nominal projection from
proposed poses); :class:`calibrationless.active.ActiveChooser` retrains and picks every batch.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping

import numpy as np

from calibrationless.active import ActiveChooser, ActiveSettings, ReachDemand
from calibrationless.features import JOINT_NAMES, ScalingLimits
from controller.placement import (
    PoseSampler,
    ReferencePoint,
    ReferencePointPlanner,
    nominal_features,
    tour_order,
)

log = logging.getLogger(__name__)

CANDIDATE_SEED_KEY = 0xAC71  # the pool's plan draws from its own stream of the collection's seed
CANDIDATE_RP_BASE = 1_000_000  # pose streams of the candidates' predicted views (never a real RP's id)


class ActivePlacement:
    """The active choice over a collection's candidate pool (see the module doc).

    ``planner`` gives the candidates (its checks decide what is usable), ``poses`` the humanoid
    poses whose nominal view of each candidate is predicted; ``scaling`` is the dataset's.
    """

    def __init__(self, settings: ActiveSettings, planner: ReferencePointPlanner, poses: PoseSampler,
                 scaling: ScalingLimits, seed: int, demand: ReachDemand | None = None) -> None:
        settings.validate()
        t0 = time.process_time()
        self.settings = settings
        self.planner = planner
        ws = planner.workspace
        self.demand = demand or ReachDemand.over_box(ws.min_m, ws.max_m, settings.demand_floor)
        pool, _ = planner.plan(settings.candidates, "coverage", seed=int(seed) ^ CANDIDATE_SEED_KEY)
        self.pool = pool
        points = np.array([rp.position_root_m for rp in pool])
        views = np.array([[self._view(poses, rp, v) for v in range(settings.views)] for rp in pool])
        self.chooser = ActiveChooser(settings, scaling, points, views, self.demand, seed=seed)
        self.pool_cpu_s = time.process_time() - t0
        log.info("active placement: %d candidates, %d views each, in %.1f s CPU", len(pool), settings.views,
                 self.pool_cpu_s)

    @staticmethod
    def _view(poses: PoseSampler, rp: ReferencePoint, view: int) -> np.ndarray:
        pose = poses.propose(rp.position_root_m, CANDIDATE_RP_BASE + rp.rp_id, view)
        f = None
        if pose is not None:
            full = {**poses.fixed, **pose}
            if all(j in full for j in JOINT_NAMES):
                f = nominal_features(poses.gaze, full, rp.position_root_m)
        return np.full(len(JOINT_NAMES) + 12, np.nan) if f is None else f

    @property
    def cpu_s(self) -> float:
        """Process CPU time of the choice so far: the pool's set-up and every round."""
        return self.pool_cpu_s + self.chooser.model.cpu_s

    def mark_planned(self, plan: list[ReferencePoint]) -> None:
        """Candidates already in the plan (a resumed collection) are not chosen again."""
        if plan:
            self.chooser.mark_used(np.array([rp.position_root_m for rp in plan]))

    def next_reference_points(self, features: np.ndarray, targets_m: np.ndarray, first_id: int, n: int,
                              start_motors_deg: Mapping[str, float] | None = None,
                              speeds_deg_s: Mapping[str, float] | None = None,
                              taken: list[ReferencePoint] | None = None) -> list[ReferencePoint]:
        """The next ``n`` reference points given every sample so far and the plan so far (``taken``),
        numbered from ``first_id`` and ordered for short placer moves from ``start_motors_deg``."""
        taken_m = None if not taken else np.array([rp.position_root_m for rp in taken])
        picked = self.chooser.next_batch(features, targets_m, n, taken_m=taken_m)
        rps = [self.pool[i] for i in picked]
        order = tour_order([rp.motors_deg for rp in rps], start_motors_deg, speeds_deg_s) if rps else []
        return [ReferencePoint(first_id + k, rps[j].position_root_m, dict(rps[j].motors_deg))
                for k, j in enumerate(order)]
