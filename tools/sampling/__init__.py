"""The direct sampler behind ``sim-dataset``, ``bench sim`` and ``bench reach``: stereo detections,
encoder readings and labels straight from a simulated world, bypassing the device buses; the
poses and placements use the nominal robot description's solvers, as a controller would.

``config`` (what to sample), ``poses`` (humanoid poses, encoder readings), ``placer`` (reference
points and labels), ``direct`` (the run that writes a dataset folder), ``marker`` (the hand marker
shown at given poses). The world's truth is written to ``truth.csv`` for scoring only.
"""

from __future__ import annotations

from tools.sampling.config import (
    ARM_REST_DEG,
    ENCODER_TICKS_PER_DEG,
    INSTANCE_FILE,
    LABEL_SOURCE,
    PLACER_MOTOR_COLUMNS,
    PLACER_TARGET_NAMES,
    SIM_SCALING,
    TRUTH_FILE,
    PoseSpec,
    SamplerConfig,
    SamplerError,
    sim_scaling,
)
from tools.sampling.direct import (
    SamplerReport,
    run_sampler,
)
from tools.sampling.marker import (
    MarkerView,
    observe_hand_marker,
)
from tools.sampling.placer import (
    default_registration,
    draw_reference_points,
    placer_command,
    placer_label,
    reachable,
)
from tools.sampling.poses import (
    PoseSampler,
    quantise_encoders,
)

__all__ = [
    "ARM_REST_DEG",
    "ENCODER_TICKS_PER_DEG",
    "INSTANCE_FILE",
    "LABEL_SOURCE",
    "MarkerView",
    "PLACER_MOTOR_COLUMNS",
    "PLACER_TARGET_NAMES",
    "PoseSampler",
    "PoseSpec",
    "SIM_SCALING",
    "SamplerConfig",
    "SamplerError",
    "SamplerReport",
    "TRUTH_FILE",
    "default_registration",
    "draw_reference_points",
    "observe_hand_marker",
    "placer_command",
    "placer_label",
    "quantise_encoders",
    "reachable",
    "run_sampler",
    "sim_scaling",
]
