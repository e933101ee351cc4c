"""Training recipes: the paper's recipe exactly, and better ones, each a frozen ``Recipe``.

More in ``docs/modules.md`` (section ``calibrationless.train.recipes``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class Recipe:
    """A training recipe: model shape, inputs, optimiser and its hyperparameters."""

    name: str
    description: str
    engine: str  # "online": the paper's exact per-sample back-propagation (numpy); "torch": full batch
    per_axis: bool  # one network per target axis (the paper), or one network for all three
    hidden: tuple[int, ...]
    activation: str = "sigmoid"
    output_activation: str = "linear"
    input_transform: str = "scaled21"
    init: str = "pybrain"
    epochs: int = 2000
    lr: float = 0.35
    momentum: float = 0.1
    optimizer: str = "sgd-online"  # torch engine: "adam" or "lbfgs"
    weight_decay: float = 0.0  # L2 penalty on weights (biases free), per sample, torch engine
    ensemble: int = 1  # members per model; >1 gives an uncertainty per estimate
    loss: str = "mse"  # torch engine: "mse" or "huber"
    huber_delta: float = 0.02  # in scaled target units ([-1, 1] over the target limits)
    lr_final: float = 1e-4  # torch engine: cosine decay from lr to lr_final
    standardize: bool = False  # torch engine: train on standardised inputs/targets, folded back into the heads
    input_noise: float = 0.0  # torch engine: std of Gaussian noise on standardised inputs while training
    drop_constant_inputs: bool = False  # torch engine: pin the weights of inputs that never vary to zero
    bootstrap: bool = False  # torch engine: each member weighs the samples by its own Exp(1) draws
    notes: str = ""

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d


PAPER = Recipe(
    name="paper",
    description="the paper exactly: per axis 21-10-1, sigmoid hidden, linear output, online backprop "
    "lr 0.35 momentum 0.1, 2000 epochs, PyBrain N(0,1) init",
    engine="online",
    per_axis=True,
    hidden=(10,),
)

PAPER_SIGMOID_OUT = dataclasses.replace(
    PAPER,
    name="paper-sigmoid-out",
    description="the paper with the sigmoid output unit of its text (targets mapped to [0, 1] for training)",
    output_activation="sigmoid",
)

_TORCH_BASE = Recipe(
    name="mlp-adam",
    description="one 21-64-64-3 tanh net for all three axes, Adam full batch (cosine lr 1e-2 -> 1e-4), "
    "3000 steps, L2 1e-5, squared error",
    engine="torch",
    per_axis=False,
    hidden=(64, 64),
    activation="tanh",
    init="xavier",
    epochs=3000,
    lr=1e-2,
    optimizer="adam",
    weight_decay=1e-5,
)

RECIPES: dict[str, Recipe] = {
    r.name: r
    for r in (
        PAPER,
        PAPER_SIGMOID_OUT,
        _TORCH_BASE,
        dataclasses.replace(
            _TORCH_BASE,
            name="stereo-ensemble",
            description="5 members of 23-64-64-3 tanh on the 21 values plus the stereo disparity, Huber "
            "loss (delta 0.04 of the half target range, 10-17 mm), L2 1e-5, still joints pinned, Adam 3000 steps",
            input_transform="stereo",
            loss="huber",
            huber_delta=0.04,
            drop_constant_inputs=True,
            ensemble=5,
        ),
        dataclasses.replace(
            _TORCH_BASE,
            name="edge-ensemble",
            description="12 members of 27-64-64-3 tanh on the 21 values, disparity and border-cut "
            "corrections (transform stereo_edge), Huber loss (delta 12-21 mm), L2 1e-5, still joints pinned, "
            "Adam 6000 steps",
            input_transform="stereo_edge",
            loss="huber",
            huber_delta=0.05,
            drop_constant_inputs=True,
            ensemble=12,
            epochs=6000,
        ),
    )
}

BEST = "edge-ensemble"
# hand-made choices behind the recipes, with the data they were made on (see the module docstring)
OFFLINE_CHOICES = {
    "choices": ["recipe shapes and steps", "huber_delta of stereo-ensemble (0.04) and edge-ensemble (0.05)",
                "BEST = edge-ensemble"],
    "made_on": "authors' dataset icub-katana-2012/thingtolearn.csv, random and rp splits, seeds 0-2",
    "overlaps_reported_test_sets": True,
}


def resolve_recipe(name: str | Recipe) -> Recipe:
    """A recipe by name; ``best`` is an alias for ``BEST``."""
    if isinstance(name, Recipe):
        return name
    key = BEST if name == "best" else name
    try:
        return RECIPES[key]
    except KeyError:
        raise ValueError(f"unknown recipe '{name}' (known: best, {', '.join(RECIPES)})") from None
