"""A localiser pretrained on many simulated robots, adapted to a new robot with a few samples:
``pretrain``, ``adapt`` (the way chosen by reference-point-fold CV inside the samples) and
``recommend`` (adapted model or identified kinematics, chosen the same way)."""

from calibrationless.pretrain.adapt import (
    CANDIDATES,
    Adaptation,
    AdaptCandidate,
    AdaptConfig,
    adapt,
    adapt_last_layer,
    fine_tune,
)
from calibrationless.pretrain.pretrain import PRETRAIN_RECIPE, concat_datasets, pretrain, recipe_of
from calibrationless.pretrain.recommend import Recommendation, recommend

__all__ = [
    "CANDIDATES",
    "PRETRAIN_RECIPE",
    "AdaptCandidate",
    "AdaptConfig",
    "Adaptation",
    "Recommendation",
    "adapt",
    "adapt_last_layer",
    "concat_datasets",
    "fine_tune",
    "pretrain",
    "recipe_of",
    "recommend",
]
