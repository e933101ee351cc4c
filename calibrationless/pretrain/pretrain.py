"""Pretraining: one localiser over the samples of many robot instances (none of them the robot it
will be adapted to), so that it starts from what every robot of the family shares.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence

import numpy as np

from calibrationless import train
from calibrationless.dataset import Dataset
from calibrationless.features import ScalingLimits
from calibrationless.model import LocaliserModel

log = logging.getLogger(__name__)

# One multi-output net on the 21 values plus the stereo disparity (the stereo recipe's inputs), a
# small ensemble for an uncertainty, Huber loss; more data than any one robot gives, so more steps.
PRETRAIN_RECIPE = dataclasses.replace(
    train.RECIPES["stereo-ensemble"],
    name="pretrain-stereo",
    description="pretrained over many robots: 3 members of 23-64-64-3 tanh (21 values + disparity), Huber, "
    "L2 1e-5, still joints pinned, Adam 3000 steps",
    ensemble=3,
)


def recipe_of(model: LocaliserModel) -> train.Recipe:
    """The ``Recipe`` a model records (to continue training it)."""
    rec = model.recipe if isinstance(model.recipe, dict) else {}
    fields = {f.name for f in dataclasses.fields(train.Recipe)}
    required = {f.name for f in dataclasses.fields(train.Recipe) if f.default is dataclasses.MISSING}
    missing = sorted(required - set(rec))
    if missing:
        raise ValueError(f"the model records no complete recipe (missing {', '.join(missing)})")
    kw = {k: v for k, v in rec.items() if k in fields}
    kw["hidden"] = tuple(int(h) for h in kw["hidden"])
    return train.Recipe(**kw)


def concat_datasets(datasets: Sequence[Dataset]) -> Dataset:
    """The samples of several datasets as one; reference point ids made distinct per dataset, the
    dataset index kept as the ``instance`` diagnostic."""
    if not datasets:
        raise ValueError("pretrain: no datasets")
    rp, offset = [], 0
    for ds in datasets:
        rp.append(np.asarray(ds.rp_id, dtype=np.int64) + offset)
        offset += int(np.max(ds.rp_id)) + 1 if len(ds) else 0
    inst = np.concatenate([np.full(len(ds), float(i)) for i, ds in enumerate(datasets)])
    return Dataset(
        features=np.concatenate([d.features for d in datasets]),
        targets_m=np.concatenate([d.targets_m for d in datasets]),
        rp_id=np.concatenate(rp),
        sample_id=np.arange(sum(len(d) for d in datasets)),
        t_s=np.concatenate([d.t_s for d in datasets]),
        reachable=np.concatenate([d.reachable for d in datasets]),
        diagnostics={"instance": inst},
        meta={**datasets[0].meta, "instances": len(datasets)},
        source="+".join(d.source for d in datasets if d.source),
    )


def pretrain(datasets: Sequence[Dataset], scaling: ScalingLimits, recipe: train.Recipe | str = PRETRAIN_RECIPE,
             seed: int = 0, epochs: int | None = None, progress: bool = False) -> LocaliserModel:
    """One model trained on the samples of every dataset (each one robot instance)."""
    ds = concat_datasets(datasets)
    frames = {str(d.meta.get("label_frame", d.meta.get("frame", "root"))) for d in datasets}
    if len(frames) > 1:
        raise ValueError(f"pretrain: the datasets' targets are in different frames ({', '.join(sorted(frames))})")
    model = train.fit(recipe, ds.features, ds.targets_m, scaling, seed=seed, epochs=epochs, progress=progress)[0]
    model.meta = {**model.meta, "pretrained": {"instances": len(datasets), "samples": len(ds),
                                               "reference_points": ds.n_reference_points,
                                               "frame": frames.pop()}}
    log.info("pretrained on %d instances, %d samples", len(datasets), len(ds))
    return model
