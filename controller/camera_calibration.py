"""Taking checkerboard views for a stereo calibration: hold the head still, show the board, grab pairs.

``board_poses_in_view`` proposes board poses in front of both eyes (from the nominal head model at
the current encoders: where a person aims when holding a board up to the robot), at several
distances, tilts and image positions so that every part of each image sees corners.
``collect_views`` asks something to present the board at each pose (a person on hardware, the
simulated world in simulation), grabs a stereo pair taken after it settled through the camera
drivers, finds the corners in both images and keeps the views where both eyes saw the whole board.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from calibrationless.camera_calibration import BoardSpec, StereoView, detect_corners
from drivers.base import DeviceError
from drivers.description import NOMINAL_HUMANOID, HumanoidGeometry, eye_pose, rot_x, rot_y, rot_z

log = logging.getLogger(__name__)


class StereoSource(Protocol):
    clock: Any

    def read_pair(self, timeout_s: float | None = None, not_before_s: float | None = None,
                  latest: bool = True) -> Any: ...


class JointReader(Protocol):
    def positions(self, names: Any = None) -> Mapping[str, Any]: ...


@dataclass
class ViewPlan:
    """Where board poses are drawn: distance (m) from the eyes, tilt (deg), image coverage."""

    distance_m: tuple[float, float] = (0.32, 0.55)
    tilt_deg: float = 35.0
    roll_deg: float = 20.0
    spread: float = 0.55  # board centre offsets as a share of the half field of view


@dataclass
class ViewCounts:
    presented: int = 0
    accepted: int = 0
    missed_left: int = 0
    missed_right: int = 0
    camera_errors: int = 0
    image_size_px: tuple[int, int] | None = None
    images: list = field(default_factory=list)


def board_poses_in_view(
    joints_deg: Mapping[str, float], n: int, rng: np.random.Generator, board: BoardSpec,
    plan: ViewPlan | None = None, geom: HumanoidGeometry = NOMINAL_HUMANOID,
    fx_px: float = 445.0, size_px: tuple[int, int] = (640, 480),
) -> list[np.ndarray]:
    """``n`` root-frame board poses (4, 4) facing the eyes, from the nominal model at ``joints_deg``."""
    plan = plan or ViewPlan()
    left = eye_pose(geom, joints_deg, "left")
    right = eye_pose(geom, joints_deg, "right")
    cyc = left.copy()
    cyc[:3, 3] = 0.5 * (left[:3, 3] + right[:3, 3])
    half_w = math.atan2(size_px[0] / 2, fx_px)
    half_h = math.atan2(size_px[1] / 2, fx_px)
    centre = np.array([(board.inner_cols - 1) * board.square_m / 2, (board.inner_rows - 1) * board.square_m / 2,
                       0.0])
    # the printed face toward the eyes: board x along image right, board y along image up
    facing = rot_x(math.pi)
    out = []
    for _ in range(n):
        d = rng.uniform(*plan.distance_m)
        x = d * math.tan(half_w) * plan.spread * rng.uniform(-1, 1)
        y = d * math.tan(half_h) * plan.spread * rng.uniform(-1, 1)
        tilt = np.radians(rng.uniform(-plan.tilt_deg, plan.tilt_deg, size=2))
        roll = math.radians(rng.uniform(-plan.roll_deg, plan.roll_deg))
        r = facing @ rot_x(tilt[0]) @ rot_y(tilt[1]) @ rot_z(roll)
        cam_T_board = np.eye(4)
        cam_T_board[:3, :3] = r[:3, :3]
        cam_T_board[:3, 3] = np.array([x, y, d]) - r[:3, :3] @ centre
        out.append(cyc @ cam_T_board)
    return out


def read_joints_deg(joints: JointReader) -> dict[str, float]:
    return {n: float(getattr(r, "value", r)) for n, r in joints.positions().items()}


def collect_views(
    stereo: StereoSource,
    joints: JointReader,
    present: Callable[[int], bool],
    board: BoardSpec,
    views: int,
    max_presentations: int,
    settle_s: float = 0.1,
    progress: Callable[[ViewCounts], None] | None = None,
) -> tuple[list[StereoView], ViewCounts]:
    """Present the board until ``views`` stereo views are usable (or ``max_presentations`` are used).

    ``present(k)`` shows the board for the k-th time and returns False to stop (an operator who is
    done). Each view pairs the corners of a stereo pair taken at least ``settle_s`` after the board
    came to rest with the encoders read then (the head is still throughout).
    """
    board.validate()
    out: list[StereoView] = []
    counts = ViewCounts()
    clock = stereo.clock
    for k in range(max_presentations):
        if len(out) >= views:
            break
        if not present(k):
            break
        counts.presented += 1
        t_ready = clock.now() + settle_s
        clock.sleep(settle_s)
        try:
            pair = stereo.read_pair(timeout_s=1.0, not_before_s=t_ready)
        except DeviceError as exc:
            counts.camera_errors += 1
            log.warning("view %d: no stereo pair (%s)", k, exc)
            continue
        left_img, right_img = pair.images
        counts.image_size_px = (int(left_img.shape[1]), int(left_img.shape[0]))
        cl = detect_corners(left_img, board)
        cr = detect_corners(right_img, board)
        counts.missed_left += cl is None
        counts.missed_right += cr is None
        if cl is not None and cr is not None:
            out.append(StereoView(cl, cr, read_joints_deg(joints)))
            counts.accepted += 1
        if progress is not None:
            progress(counts)
    return out, counts
