"""Adapting a pretrained localiser to a new robot with K samples: as is, last layer refitted, an input
and output correction, or fine-tuned; the lowest error over folds of whole reference points of the K
samples wins (the test data take no part). More in ``docs/transfer.md``."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from calibrationless import train
from calibrationless.features import AXES
from calibrationless.model import LocaliserModel, MLPHead, activate
from calibrationless.pretrain.correction import correct_inputs
from calibrationless.pretrain.pretrain import recipe_of
from calibrationless.transforms import apply_transform

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AdaptCandidate:
    """One way to adapt: ``pretrained`` (as is), ``last-layer`` (ridge ``ridge``), ``inputs`` (input and
    output offsets and gains, L2 ``ridge``, ``epochs`` Adam steps from ``lr``), ``finetune`` (``epochs``
    Adam steps from ``lr``) or ``scratch`` (the pretrained recipe trained afresh)."""

    name: str
    kind: str
    ridge: float = 1.0
    lr: float = 1e-3
    epochs: int = 300


CANDIDATES: tuple[AdaptCandidate, ...] = (
    AdaptCandidate("pretrained", "pretrained"),
    AdaptCandidate("last-layer-0.1", "last-layer", ridge=0.1),
    AdaptCandidate("last-layer-1", "last-layer", ridge=1.0),
    AdaptCandidate("last-layer-10", "last-layer", ridge=10.0),
    AdaptCandidate("inputs-0.01", "inputs", ridge=0.01, lr=1e-2, epochs=300),
    AdaptCandidate("inputs-0.1", "inputs", ridge=0.1, lr=1e-2, epochs=300),
    AdaptCandidate("inputs-1", "inputs", ridge=1.0, lr=1e-2, epochs=300),
    AdaptCandidate("finetune-3e-4", "finetune", lr=3e-4, epochs=300),
    AdaptCandidate("finetune-1e-3", "finetune", lr=1e-3, epochs=300),
)
KINDS = ("pretrained", "last-layer", "inputs", "finetune", "scratch")


@dataclass(frozen=True)
class AdaptConfig:
    candidates: tuple[AdaptCandidate, ...] = CANDIDATES
    folds: int = 3
    seed: int = 0
    scratch_epochs: int | None = None  # steps of a ``scratch`` candidate (default the recipe's)


@dataclass
class Adaptation:
    model: LocaliserModel
    choice: str
    cv_mae_mm: dict[str, dict[str, float]] = field(default_factory=dict)
    fold_pred_m: np.ndarray | None = None  # the chosen candidate's held-out-fold estimates (N, 3)


def _last_hidden(head: MLPHead, x: np.ndarray) -> np.ndarray:
    h = x
    for w, b, a in zip(head.weights[:-1], head.biases[:-1], head.activations[:-1], strict=True):
        h = activate(a, h @ w + b)
    return h


def adapt_last_layer(model: LocaliserModel, features_raw: np.ndarray, targets_m: np.ndarray,
                     ridge: float) -> LocaliserModel:
    """Every head's last (linear) layer refitted by ridge regression towards its pretrained weights,
    in the model's scaled target units: ``argmin |A th - T|^2 + ridge |th - th0|^2``, A = [h, 1]."""
    if any(h.activations[-1] != "linear" for m in model.members for h in m):
        raise ValueError("last-layer adaptation needs linear output layers")
    X = apply_transform(model.input_transform, np.asarray(features_raw, dtype=np.float64), model.scaling)
    T = model.scaling.scale_targets(np.asarray(targets_m, dtype=np.float64))
    members = []
    for heads in model.members:
        new = []
        for h in heads:
            a = np.column_stack([_last_hidden(h, X), np.ones(len(X))])
            th0 = np.vstack([h.weights[-1], h.biases[-1][None, :]])
            t = T[:, list(h.axes)]
            lhs = a.T @ a + ridge * np.eye(a.shape[1])
            th = th0 + np.linalg.solve(lhs, a.T @ (t - a @ th0))
            new.append(dataclasses.replace(h, weights=[*h.weights[:-1], th[:-1]], biases=[*h.biases[:-1], th[-1]]))
        members.append(new)
    return dataclasses.replace(model, members=members, calibration=None, meta=dict(model.meta))


def fine_tune(model: LocaliserModel, features_raw: np.ndarray, targets_m: np.ndarray, lr: float, epochs: int,
              seed: int = 0) -> LocaliserModel:
    """Every weight trained on, from the pretrained ones, by the model's own recipe."""
    rec = recipe_of(model)
    return train.fit(rec, features_raw, targets_m, model.scaling, seed=seed, epochs=epochs, init_model=model,
                     lr=lr)[0]


def _apply(cand: AdaptCandidate, model: LocaliserModel, f: np.ndarray, t: np.ndarray,
           cfg: AdaptConfig) -> LocaliserModel:
    if cand.kind == "pretrained":
        return model
    if cand.kind == "last-layer":
        return adapt_last_layer(model, f, t, cand.ridge)
    if cand.kind == "inputs":
        return correct_inputs(model, f, t, penalty=cand.ridge, steps=cand.epochs, lr=cand.lr, seed=cfg.seed)
    if cand.kind == "finetune":
        return fine_tune(model, f, t, cand.lr, cand.epochs, seed=cfg.seed)
    if cand.kind == "scratch":
        return train.fit(recipe_of(model), f, t, model.scaling, seed=cfg.seed, epochs=cfg.scratch_epochs)[0]
    raise ValueError(f"adaptation {cand.name}: unknown kind '{cand.kind}' (known: {', '.join(KINDS)})")


def rp_folds(rp_id: np.ndarray, folds: int, seed: int) -> list[np.ndarray]:
    """Sample indices of ``folds`` groups of whole reference points (at least 2 groups)."""
    groups = np.unique(rp_id)
    if groups.size < 2:
        raise ValueError(f"adaptation: need samples at 2 or more reference points, got {groups.size}")
    perm = np.random.default_rng(seed).permutation(groups)
    k = max(2, min(folds, groups.size))
    return [np.flatnonzero(np.isin(rp_id, part)) for part in np.array_split(perm, k)]


def mae_mm(pred_m: np.ndarray, truth_m: np.ndarray) -> dict[str, float]:
    err = np.abs(pred_m - truth_m) * 1000.0
    return {a: float(np.mean(err[:, i])) for i, a in enumerate(AXES)}


def mean_mm(m: dict[str, float]) -> float:
    return float(np.mean([m[a] for a in AXES]))


def cv_predictions(fit_fn, f: np.ndarray, t: np.ndarray, folds: Sequence[np.ndarray]) -> np.ndarray:
    """Held-out estimates of ``fit_fn(f_train, t_train) -> predictor`` over the folds."""
    pred = np.full_like(t, np.nan)
    every = np.arange(len(t))
    for test in folds:
        tr = np.setdiff1d(every, test)
        pred[test] = fit_fn(f[tr], t[tr])(f[test])
    return pred


def adapt(model: LocaliserModel, features_raw: np.ndarray, targets_m: np.ndarray, rp_id: np.ndarray,
          cfg: AdaptConfig | None = None) -> Adaptation:
    """The pretrained ``model`` adapted to these samples: every candidate scored over folds of whole
    reference points, the lowest mean-of-axes MAE refitted on all of them."""
    cfg = cfg or AdaptConfig()
    if not cfg.candidates:
        raise ValueError("adaptation: no candidates")
    f = np.asarray(features_raw, dtype=np.float64)
    t = np.asarray(targets_m, dtype=np.float64)
    train._check_xy(f, t)
    folds = rp_folds(np.asarray(rp_id), cfg.folds, cfg.seed)
    cv: dict[str, dict[str, float]] = {}
    preds: dict[str, np.ndarray] = {}
    for cand in cfg.candidates:
        def fit_fn(ff, tt, cand=cand):
            m = _apply(cand, model, ff, tt, cfg)
            return lambda x: train.predict(m, x)[0]

        preds[cand.name] = cv_predictions(fit_fn, f, t, folds)
        cv[cand.name] = mae_mm(preds[cand.name], t)
    choice = min(cfg.candidates, key=lambda c: mean_mm(cv[c.name]))
    adapted = _apply(choice, model, f, t, cfg)
    adapted.meta = {
        **adapted.meta,
        "adapted": {"choice": choice.name, "candidate": dataclasses.asdict(choice), "n_samples": int(len(t)),
                    "reference_points": int(np.unique(rp_id).size), "cv_folds": len(folds),
                    "cv_mae_mm": cv, "pretrained_fingerprint": model.data_fingerprint,
                    "pretrained": model.meta.get("pretrained", {})},
    }
    log.info("adaptation: chose %s (cv MAE %s)", choice.name,
             ", ".join(f"{c} {mean_mm(m):.2f}" for c, m in cv.items()))
    return Adaptation(adapted, choice.name, cv, preds[choice.name])
