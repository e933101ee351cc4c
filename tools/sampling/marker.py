"""The hand marker shown at given poses, for a placer registration estimated from data: the humanoid
holds each pose, the placer is parked, and both eyes look for the marker on the palm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from calibrationless.features import JOINT_NAMES, feature_vector
from calibrationless.vision import Detector
from drivers import description as desc
from sim_devices.instance import RobotInstance
from sim_devices.render import StereoRenderer
from sim_devices.world import World
from tools.sampling.poses import quantise_encoders


@dataclass(frozen=True)
class MarkerView:
    """One pose of the hand-marker procedure: features (both marker boxes and the encoders, as the
    localiser takes them) and every humanoid joint's encoder reading (deg)."""

    features: np.ndarray
    joints_deg: dict[str, float]


def observe_hand_marker(
    instance: RobotInstance,
    poses_deg: Sequence[Mapping[str, float]],
    seed: int = 0,
    renderer: str = "tiny",
    encoder_noise_ticks: float = 1.0,
    image_noise_std: float = 2.0,
    detector: Detector | None = None,
) -> tuple[list[MarkerView], int]:
    """The humanoid at each of ``poses_deg`` (encoder angles; planned by the caller with the nominal
    model), the placer parked; returns the views where the marker is found whole in both eyes, and
    how many poses were not. Nothing here reads the truth."""
    from calibrationless.vision import MarkerDetector

    detector = detector or MarkerDetector()
    rng = np.random.default_rng(int(seed))
    views: list[MarkerView] = []
    missed = 0
    with World(instance=instance) as world, StereoRenderer(world, renderer=renderer, noise_std=image_noise_std,
                                                          seed=int(seed) + 1) as cams:
        world.set_placer_motors_deg({n: desc.KATANA_PARK_DEG[n] for n in desc.KATANA_MOTOR_NAMES})
        for pose in poses_deg:
            full = {**desc.HUMANOID_HOME_DEG, **{n: float(v) for n, v in pose.items()}}
            world.set_humanoid_pose_deg(full)
            pair = cams.render_pair()
            left, right = detector.detect(pair.left), detector.detect(pair.right)
            if not (left.found and right.found):
                missed += 1
                continue
            enc = quantise_encoders(full, rng, encoder_noise_ticks)
            f = feature_vector(left.box, right.box, {n: enc[n] for n in JOINT_NAMES})
            views.append(MarkerView(np.asarray(f, dtype=float), enc))
    return views, missed
