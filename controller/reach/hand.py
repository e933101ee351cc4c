"""The nominal arm model's error at the hand, measured by the cameras: the hand correction (no arm calibration).

``HandCorrection`` records the encoders at every tick, takes each placement of the hand's marker less the
nominal forward kinematics of the marker at the image's time, and filters these offsets.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from controller.reach.arm_model import ArmModel, arm_model
from controller.reach.config import ARM, ReachError
from controller.reach.target import TargetFilter
from drivers.description import NOMINAL_HAND_MARKER, TORSO_JOINT_NAMES, HandMarker, HumanoidGeometry


def offset_filter_default() -> TargetFilter:
    """The hand offset's filter: static (no velocity), a short window and a tight gate.

    The localiser's error drifts with where the hand is, and what counts is the offset where the hand
    ends, so the latest samples should rule.
    """
    return TargetFilter(window=3, gate_m=0.012, reset_after=3, alpha=0.7, beta=0.0, max_speed_m_s=0.0, min_count=2)


class HandCorrection:
    """The nominal arm model's error at the hand, measured by the cameras (no arm calibration).

    The hand carries a marker (:class:`drivers.description.HandMarker`) that the localiser places
    like the block. Each placement, less the nominal forward kinematics of the marker at the arm's
    joint angles when the image was taken, is one sample of the model's error at the hand, the
    *offset* (root frame). The samples are filtered (``offset_filter``, by default
    :func:`offset_filter_default`: static median, outlier gate, restart when the error really
    changed); the controller then steers the nominal
    grasp point plus the offset onto the block's estimate, so that the arm model's error, and the
    part of the localiser's error that the block and the nearby marker share, cancel.

    A sample is taken only while the marker moves slower than ``max_speed_m_s`` (the joint angles
    of an image are interpolated from those recorded at the control ticks, but encoders and images
    are not exactly simultaneous), and only if it is no larger than ``max_offset_m`` (a detection
    of something else). ``record`` is called at every tick, ``update`` with each placement.
    """

    def __init__(
        self,
        kinematics: ArmModel | HumanoidGeometry | None = None,
        marker: HandMarker = NOMINAL_HAND_MARKER,
        *,
        offset_filter: TargetFilter | None = None,
        max_speed_m_s: float = 0.03,
        max_offset_m: float = 0.05,
        history_s: float = 1.0,
        speed_window_s: float = 0.08,
    ) -> None:
        if not (max_speed_m_s > 0 and max_offset_m > 0 and history_s > 0 and speed_window_s > 0):
            raise ReachError("HandCorrection: max_speed_m_s, max_offset_m, history_s and speed_window_s must be > 0")
        self.kin = arm_model(kinematics)
        self.marker = marker
        self._marker_palm = np.asarray(marker.centre_palm_m, dtype=float)
        self.filter = offset_filter_default() if offset_filter is None else offset_filter
        self.max_speed_m_s = float(max_speed_m_s)
        self.max_offset_m = float(max_offset_m)
        self.history_s = float(history_s)
        self.speed_window_s = float(speed_window_s)
        self._names = (*TORSO_JOINT_NAMES, *ARM)
        self.reset()

    def reset(self) -> None:
        self.filter.reset()
        self._hist: deque[tuple[float, np.ndarray]] = deque()
        self.samples = 0
        self.rejected_moving = 0
        self.rejected_large = 0
        self.last_sample_m: np.ndarray | None = None
        self.t_last: float | None = None

    @property
    def offset_m(self) -> np.ndarray | None:
        """The filtered offset (root, m), or None until ``min_count`` samples agree."""
        if not self.filter.steady or self.filter.x is None:
            return None
        return self.filter.x.copy()

    def nominal_marker(self, joints_deg: Mapping[str, float] | np.ndarray) -> np.ndarray:
        """The marker's centre (root, m) by the nominal model: a joint mapping, or an array of the
        torso then the arm angles (deg)."""
        if isinstance(joints_deg, np.ndarray):
            torso, arm = joints_deg[:3], joints_deg[3:]
        else:
            torso = self.kin.torso_deg(joints_deg)
            arm = [float(joints_deg[n]) for n in ARM]
        palm = self.kin.frames(torso, arm)[-1]
        return palm[:3, :3] @ self._marker_palm + palm[:3, 3]

    def record(self, t_s: float, joints_deg: Mapping[str, float]) -> None:
        """The joint angles measured at a control tick (for the images that come later)."""
        q = np.array([float(joints_deg.get(n, 0.0)) for n in self._names])
        self._hist.append((float(t_s), q))
        while len(self._hist) > 2 and self._hist[0][0] < t_s - self.history_s:
            self._hist.popleft()

    def _joints_at(self, t_s: float) -> tuple[np.ndarray, float] | None:
        """(torso + arm angles at ``t_s`` interpolated from the record, the nominal marker speed m/s)."""
        h = self._hist
        if not h:
            return None
        if t_s <= h[0][0] or len(h) == 1:
            q = h[0][1]
        elif t_s >= h[-1][0]:
            q = h[-1][1]
        else:
            k = next(i for i in range(1, len(h)) if h[i][0] >= t_s)
            (ta, qa), (tb, qb) = h[k - 1], h[k]
            q = qa + (qb - qa) * ((t_s - ta) / max(tb - ta, 1e-9))
        # the speed over the last ``speed_window_s`` of the record around the image
        t_b = min(max(t_s, h[0][0]), h[-1][0])
        older = [e for e in h if e[0] <= t_b - self.speed_window_s]
        ref = older[-1] if older else h[0]
        if t_b - ref[0] < 1e-3:
            return q, 0.0
        after = next((e for e in h if e[0] >= t_b), h[-1])
        d = float(np.linalg.norm(self.nominal_marker(after[1]) - self.nominal_marker(ref[1])))
        return q, d / max(after[0] - ref[0], 1e-3)

    def update(self, marker_root_m: np.ndarray, t_image_s: float) -> bool:
        """A placement of the marker from an image taken at ``t_image_s``; True if it was used."""
        jq = self._joints_at(t_image_s)
        if jq is None:
            return False
        q, speed = jq
        if speed > self.max_speed_m_s:
            self.rejected_moving += 1
            return False
        off = np.asarray(marker_root_m, dtype=float).reshape(3) - self.nominal_marker(q)
        if not np.all(np.isfinite(off)) or float(np.linalg.norm(off)) > self.max_offset_m:
            self.rejected_large += 1
            return False
        self.samples += 1
        self.last_sample_m = off
        self.t_last = float(t_image_s)
        return self.filter.update(off, t_image_s)

