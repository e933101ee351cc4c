"""Humanoid poses for the direct sampler: drawn one after the other from one generator, each looking at
the block with the nominal gaze solution; and encoder readings as the encoders give them (noise,
whole ticks).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from drivers import description as desc
from drivers.description.gaze import look_at
from tools.sampling.config import ENCODER_TICKS_PER_DEG, PoseSpec


def quantise_encoders(
    joints_deg: Mapping[str, float], rng: np.random.Generator, noise_ticks: float
) -> dict[str, float]:
    """What the encoders read: the angle plus normal noise, rounded to whole ticks (2^16/360 per deg)."""
    out = {}
    for name, v in joints_deg.items():
        ticks = v * ENCODER_TICKS_PER_DEG + (rng.normal(0.0, noise_ticks) if noise_ticks > 0 else 0.0)
        out[name] = round(ticks) / ENCODER_TICKS_PER_DEG
    return out


class PoseSampler:
    """Random humanoid poses (encoder angles, deg) that look at a given block position, one after the
    other from one generator (the collection's :class:`controller.placement.PoseSampler` instead draws
    each from a counter-based stream and checks the view)."""

    def __init__(self, spec: PoseSpec, rng: np.random.Generator, geom: desc.HumanoidGeometry = desc.NOMINAL_HUMANOID):
        spec.validate()
        self.spec = spec
        self.rng = rng
        self.geom = geom

    def sample(self, block_root: np.ndarray) -> dict[str, float]:
        s, rng = self.spec, self.rng
        base = s.draw_torso(rng)
        base.update(s.arm_deg)
        fixation, share, jitter = s.draw_gaze(rng, block_root)
        pose = look_at(self.geom, base, fixation, share, jitter)
        desc.check_joint_limits(pose)
        return pose
