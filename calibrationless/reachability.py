"""Reachability: is the object within the arm's reach, from the same 21 features?

More in ``docs/modules.md`` (section ``calibrationless.reachability``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from calibrationless.features import FEATURE_NAMES, ScalingLimits
from calibrationless.model import MLPHead
from calibrationless.modelfile import (
    ModelFileError,
    check_feature_layout,
    decode_heads,
    encode_heads,
    read_document,
    require,
    write_document,
)
from calibrationless.runtime import _CHUNK_MAC, _affine_fit, _resolve_transform, compile_heads, feature_rows

DEFAULT_RADIUS_M = 0.60


# ---------------------------------------------------------------------------------------------
# labels


class Labeller(Protocol):
    """Turns a dataset into 0/1 reachability labels; ``describe()`` is stored in the model file."""

    def __call__(self, dataset) -> np.ndarray: ...

    def describe(self) -> dict: ...


@dataclass(frozen=True)
class DistanceLabeller:
    """Reachable when the target lies closer than ``radius_m`` to ``centre_m`` (target frame)."""

    centre_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = DEFAULT_RADIUS_M

    def __post_init__(self) -> None:
        if len(self.centre_m) != 3 or not all(np.isfinite(self.centre_m)):
            raise ValueError(f"reachability centre must be 3 finite numbers, got {self.centre_m!r}")
        if not (np.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"reachability radius must be positive, got {self.radius_m!r}")

    def labels_for_targets(self, targets_m: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(np.asarray(targets_m, dtype=np.float64) - np.asarray(self.centre_m), axis=1)
        return (d < self.radius_m).astype(np.float64)

    def __call__(self, dataset) -> np.ndarray:
        return self.labels_for_targets(dataset.targets_m)

    def describe(self) -> dict:
        return {"kind": "distance", "centre_m": [float(c) for c in self.centre_m], "radius_m": float(self.radius_m)}


@dataclass(frozen=True)
class ColumnLabeller:
    """The dataset's ``reachable`` column (1/0); refuses rows without a label."""

    def __call__(self, dataset) -> np.ndarray:
        r = np.asarray(dataset.reachable, dtype=np.float64)
        missing = int(np.count_nonzero(~np.isfinite(r)))
        if missing:
            raise ValueError(f"{dataset.source or 'dataset'}: {missing} of {r.size} rows have no 'reachable' label")
        bad = ~np.isin(r, (0.0, 1.0))
        if bad.any():
            raise ValueError(f"{dataset.source or 'dataset'}: 'reachable' must be 0 or 1 (row {int(np.argmax(bad))})")
        return r

    def describe(self) -> dict:
        return {"kind": "dataset_column", "column": "reachable"}


# ---------------------------------------------------------------------------------------------
# metrics


def classification_metrics(prob: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> dict:
    """Accuracy, precision, recall (and F1, the confusion counts) of ``prob >= threshold``.

    Precision is 0 when nothing is predicted reachable, recall 0 when nothing is reachable
    (the counts say which).
    """
    p = np.asarray(prob, dtype=np.float64).reshape(-1)
    y = np.asarray(labels, dtype=np.float64).reshape(-1) >= 0.5
    if p.shape != y.shape:
        raise ValueError(f"metrics: {p.size} probabilities for {y.size} labels")
    pred = p >= threshold
    tp = int(np.count_nonzero(pred & y))
    fp = int(np.count_nonzero(pred & ~y))
    fn = int(np.count_nonzero(~pred & y))
    tn = int(np.count_nonzero(~pred & ~y))
    n = max(1, p.size)
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {
        "accuracy": (tp + tn) / n,
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "tp": tp,
        "fp": fp,
        "tn": tn,
        "fn": fn,
        "n": int(p.size),
        "positive_rate": float(np.count_nonzero(y)) / n,
        "threshold": float(threshold),
    }


# ---------------------------------------------------------------------------------------------
# model, training, runtime


@dataclass
class ReachabilityModel:
    """One or more 21-H-1 sigmoid-output nets; the probability is their mean."""

    members: list[MLPHead]
    scaling: ScalingLimits
    input_transform: str = "scaled21"
    threshold: float = 0.5
    labels: dict = field(default_factory=dict)  # Labeller.describe()
    recipe: dict = field(default_factory=dict)
    data_fingerprint: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.members:
            raise ValueError("ReachabilityModel: at least one member")
        for h in self.members:
            if tuple(h.axes) != (0,):
                raise ValueError("ReachabilityModel: every member has one output (axes (0,))")
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"ReachabilityModel: threshold must lie in (0, 1), got {self.threshold}")


def train_reachability(
    features_raw: np.ndarray,
    labels: np.ndarray,
    scaling: ScalingLimits,
    *,
    hidden: int = 10,
    runs: int = 1,
    seed: int = 0,
    epochs: int = 2000,
    lr: float = 0.35,
    momentum: float = 0.1,
    input_transform: str = "scaled21",
    labeller: dict | None = None,
    data_fingerprint: str = "",
    progress: bool = False,
) -> list[ReachabilityModel]:
    """The paper's classifier trained ``runs`` times (one ``ReachabilityModel`` per run)."""
    from calibrationless.train.online import train_online_backprop  # torch-free, but keep the runtime light

    f = np.asarray(features_raw, dtype=np.float64)
    y = np.asarray(labels, dtype=np.float64).reshape(-1)
    if f.ndim != 2 or f.shape[1] != len(scaling.feature_names):
        raise ValueError(f"reachability: features must have shape (N, {len(scaling.feature_names)}), got {f.shape}")
    if y.shape[0] != f.shape[0]:
        raise ValueError(f"reachability: {y.shape[0]} labels for {f.shape[0]} samples")
    if not np.all(np.isin(y, (0.0, 1.0))):
        raise ValueError("reachability: labels must be 0 or 1")
    X = np.asarray(_resolve_transform(input_transform)(f, scaling), dtype=np.float64)
    heads = train_online_backprop(
        X,
        y[:, None],
        hidden=hidden,
        output_activation="sigmoid",
        runs=runs,
        seed=seed,
        epochs=epochs,
        lr=lr,
        momentum=momentum,
        progress=progress,
    )
    recipe = {
        "name": "paper-reachability",
        "hidden": [int(hidden)],
        "activation": "sigmoid",
        "output_activation": "sigmoid",
        "engine": "online",
        "epochs": int(epochs),
        "lr": float(lr),
        "momentum": float(momentum),
        "seed": int(seed),
    }
    out = []
    for r, h in enumerate(heads):
        member = MLPHead(axes=(0,), weights=h.weights, biases=h.biases, activations=h.activations)
        out.append(
            ReachabilityModel(
                members=[member],
                scaling=scaling,
                input_transform=input_transform,
                labels=dict(labeller or {}),
                recipe={**recipe, "run": r},
                data_fingerprint=data_fingerprint,
                meta={"n_train": int(f.shape[0]), "positive_rate": float(y.mean())},
            )
        )
    return out


def combine(models: list[ReachabilityModel]) -> ReachabilityModel:
    """All runs' nets as one model whose probability is their mean."""
    first = models[0]
    return ReachabilityModel(
        members=[h for m in models for h in m.members],
        scaling=first.scaling,
        input_transform=first.input_transform,
        threshold=first.threshold,
        labels=first.labels,
        recipe={**first.recipe, "run": "all", "runs": len(models)},
        data_fingerprint=first.data_fingerprint,
        meta=first.meta,
    )


class Reachability:
    """Numpy runtime for a ``ReachabilityModel``: ``predict_proba`` (N, 21) raw features -> (N,)."""

    def __init__(self, model: ReachabilityModel, source: str = "") -> None:
        self.model = model
        self.source = source
        scaling = model.scaling
        self.n_features = len(scaling.feature_names)
        fmin, fmax, _, _ = scaling._arrays()
        self._fmin, self._fmax = fmin, fmax
        transform = _resolve_transform(model.input_transform)
        affine = _affine_fit(transform, scaling)
        self._transform: Callable | None = None if affine is not None else transform
        members = [[h] for h in model.members]
        self._groups, self._perm = compile_heads(members, affine, np.ones(1), np.zeros(1))
        self.n_members = len(members)
        widest = max(g.macs_per_row() for g in self._groups)
        self._chunk_rows = int(np.clip(_CHUNK_MAC // widest, 16, 4096))

    @classmethod
    def from_model(cls, model: ReachabilityModel) -> Reachability:
        return cls(model)

    @classmethod
    def load(cls, path: str | os.PathLike, feature_names: tuple[str, ...] = FEATURE_NAMES) -> Reachability:
        return cls(load_reachability(path, feature_names), source=str(path))

    def save(self, path: str | os.PathLike) -> Path:
        return save_reachability(path, self.model)

    @property
    def threshold(self) -> float:
        return self.model.threshold

    def _as_rows(self, features) -> np.ndarray:
        return feature_rows(features, self.n_features)

    def predict_proba(self, features) -> np.ndarray:
        """Probability of "reachable" per row, (N,)."""
        x = self._as_rows(features)
        out = np.empty(x.shape[0])
        rows = self._chunk_rows  # chunks: see calibrationless.runtime._CHUNK_MAC
        with np.errstate(over="ignore", invalid="ignore"):
            for s in range(0, x.shape[0], rows):
                xc = x[s : s + rows]
                if self._transform is not None:
                    xc = np.asarray(self._transform(xc, self.model.scaling), dtype=np.float64)
                parts = [g.forward(xc) for g in self._groups]
                cols = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
                if self._perm is not None:
                    cols = cols[:, self._perm]
                out[s : s + rows] = cols.mean(axis=1)
        return out

    def predict(self, features, threshold: float | None = None) -> np.ndarray:
        """(N,) bool: reachable."""
        return self.predict_proba(features) >= (self.threshold if threshold is None else threshold)

    def extrapolated(self, features) -> np.ndarray:
        x = self._as_rows(features)
        return ~((x >= self._fmin) & (x <= self._fmax)).all(axis=1)


# ---------------------------------------------------------------------------------------------
# files


def save_reachability(path: str | os.PathLike, model: ReachabilityModel) -> Path:
    layout, arrays = encode_heads("r.", model.members)
    header = {
        "feature_names": list(model.scaling.feature_names),
        "scaling": model.scaling.to_dict(),
        "input_transform": model.input_transform,
        "threshold": float(model.threshold),
        "labels": model.labels,
        "recipe": model.recipe,
        "data_fingerprint": model.data_fingerprint,
        "meta": model.meta,
        "members": layout,
    }
    return write_document(path, "reachability", header, arrays)


def load_reachability(path: str | os.PathLike, feature_names: tuple[str, ...] = FEATURE_NAMES) -> ReachabilityModel:
    doc = read_document(path, expect_kind="reachability")
    src, h = doc.path, doc.header
    try:
        scaling = ScalingLimits.from_dict(require(src, h, "scaling", dict))
    except ModelFileError:
        raise
    except ValueError as exc:
        raise ModelFileError(f"{src}: {exc}") from None
    if list(scaling.feature_names) != require(src, h, "feature_names", list):
        raise ModelFileError(f"{src}: the scaling limits and the header name different features")
    check_feature_layout(src, scaling.feature_names, feature_names)
    members = decode_heads(src, require(src, h, "members", list), doc.arrays, 1)
    try:
        model = ReachabilityModel(
            members=members,
            scaling=scaling,
            input_transform=require(src, h, "input_transform", str),
            threshold=float(require(src, h, "threshold", (int, float))),
            labels=require(src, h, "labels", dict),
            recipe=require(src, h, "recipe", dict),
            data_fingerprint=require(src, h, "data_fingerprint", str),
            meta=require(src, h, "meta", dict),
        )
        _resolve_transform(model.input_transform)
    except ModelFileError:
        raise
    except ValueError as exc:
        raise ModelFileError(f"{src}: {exc}") from None
    return model


def run_reachability(
    dataset,
    labeller: Labeller,
    scaling: ScalingLimits,
    split,
    *,
    runs: int = 1,
    seed: int = 0,
    epochs: int = 2000,
    hidden: int = 10,
    progress: bool = False,
) -> tuple[ReachabilityModel, dict]:
    """Train on ``split.train``, score on ``split.test``: the combined model and a metrics dict
    (per run: mean, min and max of accuracy, precision, recall; and the combined model's)."""
    labels = np.asarray(labeller(dataset), dtype=np.float64)
    tr, te = np.asarray(split.train), np.asarray(split.test)
    train_ds = dataset.subset(tr)
    models = train_reachability(
        train_ds.features,
        labels[tr],
        scaling,
        hidden=hidden,
        runs=runs,
        seed=seed,
        epochs=epochs,
        labeller=labeller.describe(),
        data_fingerprint=train_ds.fingerprint(),
        progress=progress,
    )
    per_run = [classification_metrics(Reachability(m).predict_proba(dataset.features[te]), labels[te]) for m in models]
    combined = combine(models)
    metrics: dict = {
        "labels": labeller.describe(),
        "split": getattr(split, "kind", "?"),
        "seed": int(seed),
        "runs": int(runs),
        "epochs": int(epochs),
        "n_train": int(tr.size),
        "n_test": int(te.size),
        "positive_rate_train": float(labels[tr].mean()) if tr.size else float("nan"),
        "positive_rate_test": float(labels[te].mean()) if te.size else float("nan"),
        "combined": classification_metrics(Reachability(combined).predict_proba(dataset.features[te]), labels[te]),
    }
    for key in ("accuracy", "precision", "recall"):
        vals = [m[key] for m in per_run]
        metrics[key] = float(np.mean(vals))
        metrics[f"{key}_min"] = float(np.min(vals))
        metrics[f"{key}_max"] = float(np.max(vals))
    combined.meta = {**combined.meta, "metrics": metrics}
    return combined, metrics
