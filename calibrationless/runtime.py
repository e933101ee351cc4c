"""The numpy-only localiser runtime: raw features in (the model's feature set), the object's position in metres out.
``Localiser.load(path)`` reads a model file (``calibrationless.modelfile``; no pickle, nothing in the
file is executed) and ``predict`` answers in microseconds. This module never imports torch.

More in ``docs/modules.md`` (section ``calibrationless.runtime``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibrationless.features import FEATURE_NAMES, FeatureSet, ScalingLimits
from calibrationless.model import LocaliserModel, MLPHead, activate
from calibrationless.modelfile import ModelFileError, check_feature_layout, load_localiser, save_localiser

__all__ = ["Estimate", "Localiser", "ModelFileError", "compile_heads"]

# ensemble spread: sample standard deviation over members (ddof 1), as the training side reports it
STD_DDOF = 1
# Batched prediction runs in row chunks sized so that no single matrix product exceeds this many
# multiply-adds: OpenBLAS runs such products on the calling thread, whereas above it (262144) it
# wakes its worker threads for every product, which on a busy machine costs a scheduler time slice
# per call (measured: 0.03 ms -> 0.5 ms for one 420x21x30 product). Chunks also keep the hidden
# activations in cache. Both cores are used by handing halves of the chunks to two threads.
_CHUNK_MAC = 262144
_CHUNK_ROWS_MIN = 16
_CHUNK_ROWS_MAX = 4096
_THREADS_MIN_CHUNKS = 8
# a block-diagonal layer is used when it costs at most this many times the dense work ...
_BLOCK_WASTE = 4.0
# ... or when its matrix is this small anyway (then call overhead dominates)
_BLOCK_SMALL = 4096
# single-vector path: block-diagonal matrices up to this many elements (a 1-row product over them
# costs less than the per-call overhead of a stacked product)
_SINGLE_BLOCK_SMALL = 16384


@dataclass
class Estimate:
    """Positions (N, 3) in metres, their ensemble spread (None for a single network), and a flag per
    row that is True where any feature lies outside the model's scaling limits (or is not finite).

    ``sigma_m`` (N, 3) is the calibrated per-axis standard error and ``radius_m`` (N,) the sphere
    holding the model's ``radius_level`` of errors, for a model with a calibration (else None)."""

    position_m: np.ndarray
    std_m: np.ndarray | None
    extrapolated: np.ndarray
    sigma_m: np.ndarray | None = None
    radius_m: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------
# compilation of heads into fused layers


@dataclass
class _Head:
    """One head after folding: takes the (raw or transformed) input, outputs its columns in metres
    after ``post_scale * act_L(...) + post_offset``."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    acts: list[str]
    post_scale: np.ndarray | None
    post_offset: np.ndarray | None
    columns: list[tuple[int, int]]  # (member, axis) of each output


def _fold_head(
    head: MLPHead,
    member: int,
    affine_in: tuple[np.ndarray, np.ndarray] | None,
    out_scale: np.ndarray,
    out_offset: np.ndarray,
) -> _Head:
    ws = [np.array(w, dtype=np.float64) for w in head.weights]
    bs = [np.array(b, dtype=np.float64) for b in head.biases]
    acts = list(head.activations)
    if affine_in is not None:
        a_mat, c_vec = affine_in  # transformed = raw @ a_mat + c_vec
        bs[0] = c_vec @ ws[0] + bs[0]
        ws[0] = a_mat @ ws[0]
    # sigmoid hidden layers -> tanh with the halving folded in on both sides
    for k in range(len(ws) - 1):
        if acts[k] == "sigmoid":
            ws[k] = 0.5 * ws[k]
            bs[k] = 0.5 * bs[k]
            acts[k] = "tanh"
            bs[k + 1] = bs[k + 1] + 0.5 * ws[k + 1].sum(axis=0)
            ws[k + 1] = 0.5 * ws[k + 1]
    axes = list(head.axes)
    scale = out_scale[axes].copy()
    offset = out_offset[axes].copy()
    last = len(ws) - 1
    if acts[last] == "sigmoid":
        ws[last] = 0.5 * ws[last]
        bs[last] = 0.5 * bs[last]
        acts[last] = "tanh"
        offset = offset + 0.5 * scale
        scale = 0.5 * scale
    post_scale: np.ndarray | None = scale
    post_offset: np.ndarray | None = offset
    if acts[last] == "linear":
        ws[last] = ws[last] * scale
        bs[last] = bs[last] * scale + offset
        post_scale = post_offset = None
    return _Head(ws, bs, acts, post_scale, post_offset, [(member, a) for a in axes])


def _apply_act(name: str, h: np.ndarray) -> np.ndarray:
    """Activation, in place where numpy allows it."""
    if name == "tanh":
        return np.tanh(h, out=h)
    if name == "linear":
        return h
    if name == "relu":
        return np.maximum(h, 0.0, out=h)
    return activate(name, h)


def _block_diag(mats: list[np.ndarray]) -> np.ndarray:
    rows = sum(m.shape[0] for m in mats)
    cols = sum(m.shape[1] for m in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for m in mats:
        out[r : r + m.shape[0], c : c + m.shape[1]] = m
        r += m.shape[0]
        c += m.shape[1]
    return out


def _block_chain(x: np.ndarray, weights: list[np.ndarray], biases: list[np.ndarray], acts: list[str]) -> np.ndarray:
    """One vector through dense layers (the single-estimate path: tanh in place, no temporaries)."""
    h = x
    for w, b, a in zip(weights, biases, acts, strict=True):
        h = h @ w
        h += b
        if a == "tanh":
            np.tanh(h, out=h)
        elif a != "linear":
            h = _apply_act(a, h)
    return h


class _Group:
    """Heads of equal depth and activations, evaluated together.

    ``mode == 'block'``: every layer is one 2-D matrix (first layer: heads side by side; later
    layers: block-diagonal). ``mode == 'stack'``: heads of identical shapes, layers as (G, in, out)
    stacks for one batched product each.
    """

    def __init__(self, heads: list[_Head], mode: str, dtype: np.dtype) -> None:
        self.mode = mode
        self.acts = heads[0].acts
        self.columns = [c for h in heads for c in h.columns]
        n_layers = len(self.acts)
        self.n_heads = len(heads)
        if mode == "block":
            self.weights = [np.concatenate([h.weights[0] for h in heads], axis=1)]
            self.weights += [_block_diag([h.weights[k] for h in heads]) for k in range(1, n_layers)]
            self.biases = [np.concatenate([h.biases[k] for h in heads]) for k in range(n_layers)]
        else:
            self.weights = [np.stack([h.weights[k] for h in heads]) for k in range(n_layers)]
            self.biases = [np.stack([h.biases[k] for h in heads])[:, None, :] for k in range(n_layers)]
            # single-vector path: the first layers side by side as one matrix
            self.w0_cat = np.ascontiguousarray(np.concatenate([h.weights[0] for h in heads], axis=1))
            self.b0_cat = np.concatenate([h.biases[0] for h in heads])
        self.weights = [np.ascontiguousarray(w, dtype=dtype) for w in self.weights]
        self.biases = [np.asarray(b, dtype=dtype) for b in self.biases]
        if mode == "stack":
            self.w0_cat = self.w0_cat.astype(dtype)
            self.b0_cat = self.b0_cat.astype(dtype)
        if heads[0].post_scale is None:
            self.post_scale = self.post_offset = None
        else:
            self.post_scale = np.concatenate([h.post_scale for h in heads]).astype(dtype)  # type: ignore[misc]
            self.post_offset = np.concatenate([h.post_offset for h in heads]).astype(dtype)  # type: ignore[misc]

    def macs_per_row(self) -> int:
        """Multiply-adds per input row of this group's largest single matrix product."""
        return max(int(np.prod(w.shape[-2:])) for w in self.weights)

    def forward(self, x: np.ndarray) -> np.ndarray:
        """(N, n_in) -> (N, n_columns)."""
        if self.mode == "block":
            h = x
            for w, b, a in zip(self.weights, self.biases, self.acts, strict=True):
                h = h @ w
                h += b
                h = _apply_act(a, h)
        else:
            h = np.matmul(x, self.weights[0])  # (G, N, h1): x broadcast over the stack
            h += self.biases[0]
            h = _apply_act(self.acts[0], h)
            for w, b, a in zip(self.weights[1:], self.biases[1:], self.acts[1:], strict=True):
                h = np.matmul(h, w)
                h += b
                h = _apply_act(a, h)
            h = np.moveaxis(h, 0, 1).reshape(x.shape[0], -1)  # (N, G * out)
        if self.post_scale is not None:
            h = h * self.post_scale
            h += self.post_offset
        return h

    def forward_one(self, x: np.ndarray) -> np.ndarray:
        """(n_in,) -> (n_columns,): the single-estimate fast path."""
        if self.mode == "block":
            h = _block_chain(x, self.weights, self.biases, self.acts)
        else:
            h = x @ self.w0_cat
            h += self.b0_cat
            h = _apply_act(self.acts[0], h).reshape(self.n_heads, 1, -1)
            for w, b, a in zip(self.weights[1:], self.biases[1:], self.acts[1:], strict=True):
                h = np.matmul(h, w)
                h += b
                h = _apply_act(a, h)
            h = h.reshape(-1)
        if self.post_scale is not None:
            h = h * self.post_scale
            h += self.post_offset
        return h


def _plan(heads: list[_Head], single: bool, dtype: np.dtype) -> list[_Group]:
    """Group heads and choose block or stack evaluation per group."""
    by_kind: dict[tuple, list[_Head]] = {}
    for h in heads:
        key = (tuple(h.acts), h.post_scale is None)
        by_kind.setdefault(key, []).append(h)
    groups: list[_Group] = []
    for hs in by_kind.values():
        n_layers = len(hs[0].acts)
        block_sizes = [
            sum(h.weights[k].shape[0] for h in hs) * sum(h.weights[k].shape[1] for h in hs)
            for k in range(1, n_layers)
        ]
        block_cost = sum(block_sizes)
        dense_cost = sum(h.weights[k].size for h in hs for k in range(1, n_layers))
        biggest = max(block_sizes, default=0)
        use_block = len(hs) == 1 or block_cost <= _BLOCK_WASTE * dense_cost
        use_block = use_block or biggest <= (_SINGLE_BLOCK_SMALL if single else _BLOCK_SMALL)
        if use_block:
            groups.append(_Group(hs, "block", dtype))
            continue
        # stacks need identical shapes: sub-group by shape signature
        by_shape: dict[tuple, list[_Head]] = {}
        for h in hs:
            by_shape.setdefault(tuple(w.shape for w in h.weights), []).append(h)
        for sub in by_shape.values():
            groups.append(_Group(sub, "block" if len(sub) == 1 else "stack", dtype))
    return groups


class _MeanPath:
    """The single-vector path with the ensemble mean folded into the last layer.

    When every output comes from one group whose last layer is linear, the mean over members
    (and the reordering of columns to axes) is a fixed linear map of that layer's outputs, so it
    is folded into the layer's weights: the last product yields the three mean coordinates.
    """

    def __init__(self, group: _Group, avg: np.ndarray) -> None:
        self.acts = group.acts
        n = len(group.acts)
        if group.mode == "block":
            self.mode = "block"
            self.weights = list(group.weights[:-1]) + [np.ascontiguousarray(group.weights[-1] @ avg)]
            self.biases = list(group.biases[:-1]) + [group.biases[-1] @ avg]
        else:
            self.mode = "stack"
            self.n_heads = group.n_heads
            w_last, b_last = group.weights[-1], group.biases[-1][:, 0, :]  # (G, h, o), (G, o)
            o = w_last.shape[2]
            per_head = [avg[g * o : (g + 1) * o] for g in range(group.n_heads)]
            self.w0_cat, self.b0_cat = group.w0_cat, group.b0_cat
            self.mid = list(zip(group.weights[1:-1], group.biases[1:-1], group.acts[1:-1], strict=True))
            self.w_last = np.ascontiguousarray(np.concatenate([w_last[g] @ per_head[g] for g in range(group.n_heads)]))
            self.b_last = sum(b_last[g] @ per_head[g] for g in range(group.n_heads))
        self.n_layers = n

    def forward_one(self, x: np.ndarray) -> np.ndarray:
        if self.mode == "block":
            return _block_chain(x, self.weights, self.biases, self.acts)
        h = x @ self.w0_cat
        h += self.b0_cat
        h = _apply_act(self.acts[0], h)
        if self.mid:
            h = h.reshape(self.n_heads, 1, -1)
            for w, b, a in self.mid:
                h = np.matmul(h, w)
                h += b
                h = _apply_act(a, h)
            h = h.reshape(-1)
        y = h @ self.w_last
        y += self.b_last
        return y


def compile_heads(
    members: list[list[MLPHead]],
    affine_in: tuple[np.ndarray, np.ndarray] | None,
    out_scale: np.ndarray,
    out_offset: np.ndarray,
    single: bool = False,
    dtype: np.dtype | type = np.float64,
) -> tuple[list[_Group], np.ndarray | None]:
    """Fused groups and the column permutation that orders their outputs as (member, axis)."""
    n_axes = out_scale.shape[0]
    heads = [_fold_head(h, i, affine_in, out_scale, out_offset) for i, m in enumerate(members) for h in m]
    groups = _plan(heads, single, np.dtype(dtype))
    cols = [c for g in groups for c in g.columns]
    position = {c: j for j, c in enumerate(cols)}
    perm = np.array([position[(i, a)] for i in range(len(members)) for a in range(n_axes)], dtype=np.intp)
    return groups, (None if np.array_equal(perm, np.arange(perm.size)) else perm)


def _available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


_POOLS: dict = {}


def _thread_pool(n: int):
    """A process-wide pool (created on first use, so importing the runtime stays light)."""
    pool = _POOLS.get(n)
    if pool is None:
        from concurrent.futures import ThreadPoolExecutor

        pool = _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="localiser")
    return pool


# ---------------------------------------------------------------------------------------------
# input transforms


def _affine_fit(fn, scaling: ScalingLimits) -> tuple[np.ndarray, np.ndarray] | None:
    """``(A, c)`` with ``fn(x) == x @ A + c`` for every x, or None when ``fn`` is not affine.

    Probed numerically: centre and one step per feature give A and c, then rows inside and well
    outside the limits must agree to rounding (a clipping transform fails outside the limits).
    """
    fmin, fmax, _, _ = scaling._arrays()
    centre = 0.5 * (fmin + fmax)
    step = 0.5 * (fmax - fmin)
    n = centre.size
    probes = np.vstack([centre, centre + np.diag(step)])
    with np.errstate(all="ignore"):
        try:
            out = np.asarray(fn(probes, scaling), dtype=np.float64)
        except (ValueError, ZeroDivisionError, FloatingPointError):
            return None
        if out.ndim != 2 or out.shape[0] != n + 1 or not np.all(np.isfinite(out)):
            return None
        c0 = out[0]
        a_mat = (out[1:] - c0) / step[:, None]
        c_vec = c0 - centre @ a_mat
        rng = np.random.default_rng(12345)
        check = centre + step * rng.uniform(-3.0, 3.0, size=(16, n))
        check[0] = fmin
        check[1] = fmax
        try:
            got = np.asarray(fn(check, scaling), dtype=np.float64)
        except (ValueError, ZeroDivisionError, FloatingPointError):
            return None
        want = check @ a_mat + c_vec
        if got.shape != want.shape or not np.all(np.isfinite(got)):
            return None
        tol = 1e-9 * (1.0 + np.abs(got).max())
        if not np.all(np.abs(got - want) <= tol):
            return None
    return a_mat, c_vec


def _resolve_transform(name: str):
    """The input transform by name; 'scaled21' (the plain scaling to [-1, 1]) is built in."""
    try:
        from calibrationless.transforms import INPUT_TRANSFORMS  # numpy only
    except ModuleNotFoundError as exc:
        if exc.name != "calibrationless.transforms":
            raise
        INPUT_TRANSFORMS = {}
    fn = INPUT_TRANSFORMS.get(name)
    if fn is None and name == "scaled21":
        return lambda x, s: s.scale_features(x)
    if fn is None:
        known = sorted({*INPUT_TRANSFORMS, "scaled21"})
        raise ValueError(f"unknown input transform '{name}' (known: {', '.join(known)})")
    return fn


# ---------------------------------------------------------------------------------------------


def feature_rows(features, n_features: int) -> np.ndarray:
    """``features`` as float64 rows (N, n_features); one vector is one row; another shape is refused in one line."""
    x = np.asarray(features, dtype=np.float64)
    if x.ndim == 1:
        x = x.reshape(1, -1)
    if x.ndim != 2 or x.shape[1] != n_features:
        raise ValueError(f"features: expected shape (N, {n_features}) or ({n_features},), got {x.shape}")
    return x


class Localiser:
    """A loaded localiser: ``predict`` (N, F) raw features (its ``feature_names``, the iCub's 21 by default)
    -> (N, 3) metres."""

    def __init__(
        self, model: LocaliserModel, source: str = "", batch_dtype: str = "float64", threads: int | None = None
    ) -> None:
        """``batch_dtype='float32'`` runs batched predictions in single precision (about twice as fast
        for wide models; errors of order 1e-7 of the target range); single vectors stay float64.
        ``threads``: threads for large batches (default: up to 2, the cores available)."""
        if batch_dtype not in ("float64", "float32"):
            raise ValueError(f"batch_dtype must be 'float64' or 'float32', not {batch_dtype!r}")
        self.threads = max(1, min(2, _available_cores())) if threads is None else max(1, int(threads))
        self.model = model
        self.source = source
        self._dtype = np.dtype(batch_dtype)
        scaling = model.scaling
        self.n_features = len(scaling.feature_names)
        self.n_members = len(model.members)
        fmin, fmax, tmin, tmax = scaling._arrays()
        self._fmin = fmin
        self._fmax = fmax
        out_scale = 0.5 * (tmax - tmin)
        out_offset = tmin + out_scale
        transform = _resolve_transform(model.input_transform)
        affine = _affine_fit(transform, scaling)
        self._transform = None if affine is not None else transform
        if affine is None:
            probe = np.asarray(transform(0.5 * (fmin + fmax)[None, :], scaling))
            n_in = probe.shape[1]
        else:
            n_in = affine[0].shape[1]
        for i, member in enumerate(model.members):
            for head in member:
                if head.weights[0].shape[0] != n_in:
                    raise ValueError(
                        f"member {i}: a head takes {head.weights[0].shape[0]} inputs, "
                        f"input transform '{model.input_transform}' gives {n_in}"
                    )
        self._groups, self._perm = compile_heads(
            model.members, affine, out_scale, out_offset, single=False, dtype=self._dtype
        )
        self._groups1, self._perm1 = compile_heads(model.members, affine, out_scale, out_offset, single=True)
        # single-vector path: columns -> mean per axis as one (columns, 3) map, folded where possible
        n_cols = 3 * self.n_members
        order = np.arange(n_cols) if self._perm1 is None else self._perm1
        avg = np.zeros((n_cols, 3))
        avg[order, np.arange(n_cols) % 3] = 1.0 / self.n_members
        self._avg1 = avg
        g0 = self._groups1[0]
        foldable = len(self._groups1) == 1 and g0.acts[-1] == "linear" and g0.post_scale is None
        self._mean1 = _MeanPath(g0, avg) if foldable else None
        # single estimate with its sigma: one (columns, 3 + columns) map gives the mean and every
        # column's deviation from its axis mean; the squared deviations, summed per axis and
        # scaled by the calibration (scale^2 / (members - 1)), give sigma^2 less its floor^2
        axis_of = np.zeros((3, n_cols))
        axis_of[np.arange(n_cols) % 3, order] = 1.0
        self._mean_dev1 = np.ascontiguousarray(np.hstack([avg, np.eye(n_cols) - avg @ axis_of]))
        cal = model.calibration
        scale2 = np.ones(3) if cal is None else cal.scale * cal.scale
        self._var1 = np.ascontiguousarray(axis_of.T * (scale2 / max(1, self.n_members - STD_DDOF)))
        self._floor2 = np.zeros(3) if cal is None else cal.floor_m * cal.floor_m
        widest = max(g.macs_per_row() for g in self._groups)
        self._chunk_rows = int(np.clip(_CHUNK_MAC // widest, _CHUNK_ROWS_MIN, _CHUNK_ROWS_MAX))

    # --- construction and files ---

    @classmethod
    def from_model(cls, model: LocaliserModel, batch_dtype: str = "float64", threads: int | None = None) -> Localiser:
        return cls(model, batch_dtype=batch_dtype, threads=threads)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        feature_names: tuple[str, ...] | None = FEATURE_NAMES,
        batch_dtype: str = "float64",
        threads: int | None = None,
    ) -> Localiser:
        """Read a model file; refuses another format version, a tampered file or a model trained on other
        features than the caller's ``feature_names`` (naming the difference; None: take the model's own)."""
        model = load_localiser(path, expected_features=feature_names)
        try:
            return cls(model, source=str(path), batch_dtype=batch_dtype, threads=threads)
        except ValueError as exc:
            raise ModelFileError(f"{path}: {exc}") from None

    def save(self, path: str | os.PathLike) -> Path:
        return save_localiser(path, self.model)

    # --- what the model is ---

    @property
    def is_ensemble(self) -> bool:
        return self.n_members > 1

    @property
    def scaling(self) -> ScalingLimits:
        return self.model.scaling

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(self.model.scaling.feature_names)

    @property
    def feature_set(self) -> FeatureSet:
        """The declared features (kinds, units, frames) the model was trained on."""
        return self.model.scaling.features

    def check_features(self, feature_names) -> None:
        """Refuse (``ModelFileError``, one line naming the difference) features other than the model's."""
        check_feature_layout(self.source or "model", self.feature_names, tuple(feature_names))

    @property
    def recipe(self) -> dict:
        return self.model.recipe

    @property
    def meta(self) -> dict:
        return self.model.meta

    @property
    def data_fingerprint(self) -> str:
        return self.model.data_fingerprint

    def check_robot(self, **expected) -> None:
        """Refuse a model recorded on another robot: each given key (``profile``, ``instance_seed``,
        ``instance_fingerprint``) must match the model's ``meta['robot']`` where the model records it."""
        robot = self.meta.get("robot") if isinstance(self.meta.get("robot"), dict) else {}
        for key, want in expected.items():
            if want is None or key not in robot:
                continue
            if robot[key] != want:
                raise ModelFileError(
                    f"{self.source or 'model'}: trained on robot {key} {robot[key]!r}, this robot has {want!r}"
                )

    # --- prediction ---

    def _as_rows(self, features) -> np.ndarray:
        return feature_rows(features, self.n_features)

    def _forward_chunk(self, xc: np.ndarray) -> np.ndarray:
        if self._transform is not None:
            xc = np.asarray(self._transform(xc, self.model.scaling), dtype=np.float64)
        xc = xc.astype(self._dtype, copy=False)
        parts = [g.forward(xc) for g in self._groups]
        cols = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
        return cols if self._perm is None else cols[:, self._perm]

    def _forward(self, x: np.ndarray) -> np.ndarray:
        """(N, n_features) raw -> (N, members, 3) metres."""
        n = x.shape[0]
        out = np.empty((n, self.n_members * 3))
        rows = self._chunk_rows
        starts = list(range(0, n, rows))

        def work(chunk_starts: list[int]) -> None:
            with np.errstate(over="ignore", invalid="ignore"):  # NaN rows stay NaN (and flagged), quietly
                for s in chunk_starts:
                    out[s : s + rows] = self._forward_chunk(x[s : s + rows])

        if self.threads > 1 and len(starts) >= _THREADS_MIN_CHUNKS:
            pool = _thread_pool(self.threads)
            k = -(-len(starts) // self.threads)
            for f in [pool.submit(work, starts[i : i + k]) for i in range(0, len(starts), k)]:
                f.result()
        else:
            work(starts)
        return out.reshape(n, self.n_members, 3)

    def predict_members(self, features) -> np.ndarray:
        """Every member's estimate, (N, members, 3) metres."""
        return self._forward(self._as_rows(features))

    def predict(self, features) -> np.ndarray:
        """(N, 21) or (21,) raw features -> (N, 3) metres (N = 1 for a single vector); the ensemble
        mean for an ensemble."""
        x = self._as_rows(features)
        if x.shape[0] == 1:
            return self.predict_one(x[0]).reshape(1, 3)
        y = self._forward(x)
        return y[:, 0, :] if self.n_members == 1 else y.mean(axis=1)

    def predict_one(self, features) -> np.ndarray:
        """One (21,) vector -> (3,) metres: the fast path for a control loop."""
        x = np.asarray(features, dtype=np.float64)
        if x.shape != (self.n_features,):
            raise ValueError(f"features: expected shape ({self.n_features},), got {x.shape}")
        if self._transform is not None:
            x = np.asarray(self._transform(x.reshape(1, -1), self.model.scaling), dtype=np.float64)[0]
        if self._mean1 is not None:
            return self._mean1.forward_one(x)
        groups = self._groups1
        cols = groups[0].forward_one(x) if len(groups) == 1 else np.concatenate([g.forward_one(x) for g in groups])
        return cols @ self._avg1

    def estimate_one(self, features) -> tuple[np.ndarray, np.ndarray | None]:
        """One (21,) vector -> position (3,) and calibrated sigma (3,) in metres, the control loop's
        fast path (sigma None for a model without a calibration)."""
        x = np.asarray(features, dtype=np.float64)
        if x.shape != (self.n_features,):
            raise ValueError(f"features: expected shape ({self.n_features},), got {x.shape}")
        if self.model.calibration is None:
            return self.predict_one(x), None
        if self._transform is not None:
            x = np.asarray(self._transform(x.reshape(1, -1), self.model.scaling), dtype=np.float64)[0]
        groups = self._groups1
        cols = groups[0].forward_one(x) if len(groups) == 1 else np.concatenate([g.forward_one(x) for g in groups])
        if self.n_members == 1:
            return cols @ self._avg1, np.sqrt(self._floor2)
        md = cols @ self._mean_dev1
        dev = md[3:]
        dev *= dev
        var = dev @ self._var1
        var += self._floor2
        return md[:3], np.sqrt(var, out=var)

    def predict_with_uncertainty(self, features) -> tuple[np.ndarray, np.ndarray]:
        """Ensemble mean and spread (standard deviation over members), both (N, 3) metres."""
        if self.n_members < 2:
            raise ValueError(
                f"{self.source or 'model'}: a single network has no uncertainty "
                f"(recipe '{self.recipe.get('name', '?')}' is not an ensemble); use predict()"
            )
        y = self.predict_members(features)
        return y.mean(axis=1), y.std(axis=1, ddof=STD_DDOF)

    def out_of_range(self, features) -> np.ndarray:
        """(N, 21) bool: True where a feature is outside its scaling limits or not finite."""
        x = self._as_rows(features)
        # written as "not inside" so that NaN counts as outside
        return ~((x >= self._fmin) & (x <= self._fmax))

    def extrapolated(self, features) -> np.ndarray:
        """(N,) bool: True for rows with any feature outside the scaling limits (or not finite)."""
        return self.out_of_range(features).any(axis=1)

    def predict_full(self, features) -> Estimate:
        """Position, spread (None for a single network) and the extrapolation flag, per row."""
        x = self._as_rows(features)
        y = self._forward(x)
        if self.n_members == 1:
            pos, std = y[:, 0, :], None
        else:
            pos, std = y.mean(axis=1), y.std(axis=1, ddof=STD_DDOF)
        sigma = radius = None
        cal = self.model.calibration
        if cal is not None:
            sigma = cal.sigma_m(std, x.shape[0])
            radius = cal.radius_m(sigma)
        return Estimate(position_m=pos, std_m=std, extrapolated=self.extrapolated(x), sigma_m=sigma, radius_m=radius)

    @property
    def is_calibrated(self) -> bool:
        return self.model.calibration is not None

    def predict_with_sigma(self, features) -> tuple[np.ndarray, np.ndarray]:
        """Position and calibrated per-axis sigma, both (N, 3) metres (the model must be calibrated)."""
        if self.model.calibration is None:
            raise ValueError(
                f"{self.source or 'model'}: no uncertainty calibration in this model "
                "(train with calibration folds, e.g. train-localiser --calibration-folds 5)"
            )
        est = self.predict_full(features)
        return est.position_m, est.sigma_m  # type: ignore[return-value]

    def __repr__(self) -> str:
        name = self.recipe.get("name", "?")
        return f"Localiser(recipe={name!r}, members={self.n_members}, transform={self.model.input_transform!r})"
