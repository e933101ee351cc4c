"""Seeded train/test splits: ``random`` (by sample, as the paper) and ``rp`` (whole reference points)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPLITS = ("random", "rp")


@dataclass(frozen=True)
class Split:
    kind: str
    seed: int
    train: np.ndarray
    test: np.ndarray


def rp_ids_from_targets(targets_m: np.ndarray, tol_m: float = 1e-6) -> np.ndarray:
    """Reference-point id per sample: samples with identical targets share an id (first-seen order)."""
    scaled = np.asarray(targets_m, dtype=np.float64) / tol_m
    if not np.all(np.abs(scaled) < 2.0**62):  # beyond int64 keys (or not finite): ids would merge
        raise ValueError(f"rp_ids_from_targets: targets must be finite and below {tol_m * 2.0**62:g} m")
    keys = np.round(scaled).astype(np.int64)
    ids: dict[tuple[int, ...], int] = {}
    out = np.empty(keys.shape[0], dtype=np.int64)
    for i, k in enumerate(map(tuple, keys)):
        out[i] = ids.setdefault(k, len(ids))
    return out


def make_split(kind: str, n_or_rp: np.ndarray | int, seed: int, test_fraction: float = 0.2) -> Split:
    """``kind='random'``: pass the sample count. ``kind='rp'``: pass the rp_id array."""
    rng = np.random.default_rng(seed)
    if kind == "random":
        n = int(n_or_rp) if np.isscalar(n_or_rp) else len(n_or_rp)
        perm = rng.permutation(n)
        n_test = int(round(test_fraction * n))
        return Split(kind, seed, np.sort(perm[n_test:]), np.sort(perm[:n_test]))
    if kind == "rp":
        rp = np.asarray(n_or_rp)
        groups = np.unique(rp)
        perm = rng.permutation(groups)
        n_test = max(1, int(round(test_fraction * groups.size)))
        test_groups = perm[:n_test]
        is_test = np.isin(rp, test_groups)
        return Split(kind, seed, np.flatnonzero(~is_test), np.flatnonzero(is_test))
    raise ValueError(f"unknown split '{kind}' (known: {', '.join(SPLITS)})")
