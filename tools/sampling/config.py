"""The direct sampler's configuration: how many samples and reference points, how poses are drawn,
the noise; the dataset's fixed scaling limits and the columns it writes besides the features.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from calibrationless.dataset.format import PLACER_TARGET_COLUMNS
from calibrationless.features import IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX, JOINT_NAMES, ScalingLimits
from controller.placement import PlacementError, PoseRanges
from drivers import description as desc

ENCODER_TICKS_PER_DEG = 2**16 / 360.0  # 182.044: every head and torso joint of a current iCub

# Left arm out of the way: hanging beside the torso, inside the real limits.
ARM_REST_DEG: dict[str, float] = {
    "l_shoulder_pitch": 0.0,
    "l_shoulder_roll": 15.0,
    "l_shoulder_yaw": 0.0,
    "l_elbow": 20.0,
    "l_wrist_prosup": 0.0,
    "l_wrist_pitch": 0.0,
    "l_wrist_yaw": 0.0,
}

INSTANCE_FILE = "robot_instance.json"  # the true robot, saved beside samples.csv (for oracles)
TRUTH_FILE = "truth.csv"  # the true block centre (root frame) of every row, for scoring only
PLACER_TARGET_NAMES: tuple[str, ...] = PLACER_TARGET_COLUMNS
PLACER_MOTOR_COLUMNS: tuple[str, ...] = tuple(f"{n}_deg" for n in desc.KATANA_MOTOR_NAMES)  # encoder readings
LABEL_SOURCE = "placer motor encoders through the nominal Katana kinematics"
_TARGET_MARGIN_M = 0.05  # target scaling limits: the workspace box plus this on every side


class SamplerError(ValueError):
    """Bad sampler input (a range outside the joint limits, a block outside the workspace, ...)."""


def sim_scaling(
    workspace_min_m: Sequence[float] = desc.NOMINAL_LAYOUT.block_workspace_min_m,
    workspace_max_m: Sequence[float] = desc.NOMINAL_LAYOUT.block_workspace_max_m,
    name: str = "sim",
) -> ScalingLimits:
    """Scaling limits for simulated data: the image size, the real robot's joint limits, and the
    reference-point workspace plus a margin (fixed limits, as the paper's Table I)."""
    img_max = (IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX) * 3
    lim = desc.HUMANOID_JOINT_LIMITS_DEG
    return ScalingLimits(
        name=name,
        feature_min=(0.0,) * 12 + tuple(lim[j][0] for j in JOINT_NAMES),
        feature_max=tuple(float(v) for v in img_max * 2) + tuple(lim[j][1] for j in JOINT_NAMES),
        target_min_m=tuple(float(v) - _TARGET_MARGIN_M for v in workspace_min_m),  # type: ignore[arg-type]
        target_max_m=tuple(float(v) + _TARGET_MARGIN_M for v in workspace_max_m),  # type: ignore[arg-type]
    )


SIM_SCALING = sim_scaling()


@dataclass(frozen=True)
class PoseSpec(PoseRanges):
    """How the direct sampler draws the humanoid's poses: :class:`PoseRanges` (torso, neck roll,
    fixation and neck share) plus the left arm's fixed pose."""

    arm_deg: Mapping[str, float] = field(default_factory=lambda: dict(ARM_REST_DEG))

    def validate(self) -> None:
        try:
            self.validate_ranges(desc.HUMANOID_JOINT_LIMITS_DEG)
        except PlacementError as exc:
            raise SamplerError(str(exc)) from None
        for name in self.arm_deg:
            if name not in desc.ARM_JOINT_NAMES:
                raise SamplerError(f"arm pose: '{name}' is not a left-arm joint")
        try:
            desc.check_joint_limits(self.arm_deg)
        except desc.KinematicsError as exc:
            raise SamplerError(f"arm pose: {exc}") from None


@dataclass(frozen=True)
class SamplerConfig:
    samples: int
    rps: int
    seed: int = 0
    renderer: str = "tiny"  # "tiny", "egl" or "auto"
    pose: PoseSpec = field(default_factory=PoseSpec)
    workspace_min_m: tuple[float, float, float] | None = None  # default: the layout's block workspace
    workspace_max_m: tuple[float, float, float] | None = None
    reference_points_m: tuple[tuple[float, float, float], ...] | None = None  # explicit RPs (root frame)
    placement: str = "coverage"  # "coverage" (farthest-point) or "random"
    encoder_noise_ticks: float = 1.0  # normal noise before quantisation
    image_noise_std: float = 2.0  # renderer sensor noise (grey levels)
    max_attempts_per_sample: int = 20  # an RP that yields no sample in this many poses is replaced
    parallel: bool = False  # render the right eye in a worker process (faster on 2 cores)

    def workspace(self, layout: desc.WorkcellLayout) -> tuple[np.ndarray, np.ndarray]:
        lo = np.asarray(self.workspace_min_m if self.workspace_min_m is not None else layout.block_workspace_min_m)
        hi = np.asarray(self.workspace_max_m if self.workspace_max_m is not None else layout.block_workspace_max_m)
        return lo.astype(float), hi.astype(float)

    def validate(self, layout: desc.WorkcellLayout) -> None:
        if self.samples < 1:
            raise SamplerError(f"samples must be >= 1 (got {self.samples})")
        if self.rps < 1:
            raise SamplerError(f"rps must be >= 1 (got {self.rps})")
        if self.rps > self.samples:
            raise SamplerError(f"rps ({self.rps}) must not exceed samples ({self.samples})")
        if self.renderer not in ("tiny", "egl", "auto"):
            raise SamplerError(f"renderer must be 'tiny', 'egl' or 'auto' (got {self.renderer!r})")
        if self.placement not in ("coverage", "random"):
            raise SamplerError(f"placement must be 'coverage' or 'random' (got {self.placement!r})")
        if self.encoder_noise_ticks < 0 or self.image_noise_std < 0:
            raise SamplerError("encoder_noise_ticks and image_noise_std must be >= 0")
        if self.max_attempts_per_sample < 1:
            raise SamplerError("max_attempts_per_sample must be >= 1")
        self.pose.validate()
        lo, hi = self.workspace(layout)
        wlo, whi = np.asarray(layout.block_workspace_min_m), np.asarray(layout.block_workspace_max_m)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(lo >= hi):
            raise SamplerError(f"workspace box {lo.tolist()} .. {hi.tolist()} m is empty (need min < max per axis)")
        if np.any(lo < wlo - 1e-9) or np.any(hi > whi + 1e-9):
            raise SamplerError(
                f"workspace box {lo.tolist()} .. {hi.tolist()} m leaves the block workspace "
                f"{wlo.tolist()} .. {whi.tolist()} m"
            )
        if self.reference_points_m is not None:
            if len(self.reference_points_m) != self.rps:
                raise SamplerError(f"{len(self.reference_points_m)} reference points given, rps is {self.rps}")
            for i, p in enumerate(self.reference_points_m):
                p = np.asarray(p, dtype=float)
                if p.shape != (3,) or not np.all(np.isfinite(p)):
                    raise SamplerError(f"reference point {i}: need 3 finite coordinates")
                if np.any(p < lo) or np.any(p > hi):
                    raise SamplerError(
                        f"reference point {i} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is outside the workspace "
                        f"{lo.tolist()} .. {hi.tolist()} m"
                    )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pose"]["arm_deg"] = dict(self.pose.arm_deg)
        return d
