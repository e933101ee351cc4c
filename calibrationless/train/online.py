"""The paper's engine: exact online back-propagation with momentum, many small networks side by side.
numpy and BLAS only (no torch); every network on its own is trained exactly by the paper's rule.

More in ``docs/modules.md`` (section ``calibrationless.train.online``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from calibrationless.model import MLPHead


def _net_rng(seed: int, run: int, column: int) -> np.random.Generator:
    # one stream per network, independent of how many runs/columns are trained together
    return np.random.default_rng([int(seed), int(run), int(column), 0x5EED])


def _order_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), 0x0DE5])


def _online_core(
    X: np.ndarray,
    T: np.ndarray,
    hidden_sizes: Sequence[int],
    init_params: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    output_sigmoid: bool,
    order_rng: np.random.Generator,
    epochs: int,
    lr: float,
    momentum: float,
    progress: bool = False,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Online backprop of ``len(hidden_sizes)`` 1-output sigmoid-hidden nets on shared inputs.

    ``X`` (N, d); ``T`` (N, n_nets): net j learns column j. ``init_params[j]`` = (W1 (d, H_j),
    b1 (H_j,), W2 (H_j, 1), b2 (1,)). Returns the trained parameters in the same layout.
    """
    from scipy.linalg.blas import dger
    from scipy.special import expit

    X = np.ascontiguousarray(X, dtype=np.float64)
    T = np.ascontiguousarray(T, dtype=np.float64)
    n_samples, d = X.shape
    n_nets = len(hidden_sizes)
    if T.shape != (n_samples, n_nets):
        raise ValueError(f"online backprop: targets shape {T.shape}, expected {(n_samples, n_nets)}")
    d1 = d + 1
    hs = np.asarray(hidden_sizes, dtype=np.int64)
    if np.any(hs < 1):
        raise ValueError("online backprop: hidden sizes must be >= 1")
    starts = np.concatenate([[0], np.cumsum(hs)[:-1]])
    h_tot = int(hs.sum())
    unit_net = np.repeat(np.arange(n_nets), hs)

    # one flat parameter vector with views: W1 (d+1, H_tot) incl. the hidden biases as the last
    # row (the input gets a constant 1), W2 (H_tot,), b2 (n_nets,); momentum buffer alike.
    n_w1 = d1 * h_tot
    params = np.empty(n_w1 + h_tot + n_nets)
    W1 = params[:n_w1].reshape(d1, h_tot)
    W2 = params[n_w1 : n_w1 + h_tot]
    b2 = params[n_w1 + h_tot :]
    for j, (w1, b1, w2, bo) in enumerate(init_params):
        sl = slice(starts[j], starts[j] + hs[j])
        W1[:d, sl] = w1
        W1[d, sl] = b1
        W2[sl] = np.asarray(w2).reshape(-1)
        b2[j] = np.asarray(bo).reshape(-1)[0]
    mv = np.zeros_like(params)
    mv_w1_t = mv[:n_w1].reshape(d1, h_tot).T  # Fortran-ordered (H_tot, d+1) view for BLAS dger
    mv_w2 = mv[n_w1 : n_w1 + h_tot]
    mv_b2 = mv[n_w1 + h_tot :]

    xa = np.ones((n_samples, d1))
    xa[:, :d] = X
    h = np.empty(h_tot)
    hw = np.empty(h_tot)
    s = np.empty(h_tot)
    eu = np.empty(h_tot)
    tmp = np.empty(h_tot)
    y = np.empty(n_nets)
    e = np.empty(n_nets)
    dy = np.empty(n_nets)
    xe = np.empty_like(xa)
    uniform = bool(np.all(hs == hs[0]))
    if uniform:
        s_nh = s.reshape(n_nets, hs[0])
        h_nh = h.reshape(n_nets, hs[0])
        tmp_nh = tmp.reshape(n_nets, hs[0])
        e_col = e[:, None]
    te = np.empty_like(T)

    # A momentum entry whose gradient is exactly zero (a saturated unit, a zero input) decays by
    # `momentum` every step and soon passes through the subnormal range, where every arithmetic
    # operation on it is many times slower. Entries below 1e-200 are set to zero every 64 steps:
    # from there they cannot reach the subnormals (1e-308) before the next check, and at that size
    # they no longer change any weight (|w| >> 1e-184), so the trained weights are the same.
    mv_abs = np.empty_like(mv)
    mv_tiny = np.empty(mv.shape, dtype=bool)

    # dger must update the momentum buffer in place (it does for a Fortran-ordered float64 array)
    probe = dger(0.0, s, xa[0], a=mv_w1_t, overwrite_a=1)
    if not np.shares_memory(probe, mv):
        raise RuntimeError("online backprop: BLAS dger did not update in place")

    epoch_iter = range(epochs)
    if progress:
        from tqdm import tqdm

        epoch_iter = tqdm(epoch_iter, desc=f"online backprop ({n_nets} nets)", unit="epoch")
    for _ in epoch_iter:
        perm = order_rng.permutation(n_samples)
        np.take(xa, perm, axis=0, out=xe)
        np.take(T, perm, axis=0, out=te)
        for t in range(n_samples):
            x = xe[t]
            np.dot(x, W1, out=h)
            expit(h, out=h)
            np.multiply(h, W2, out=hw)
            np.add.reduceat(hw, starts, out=y)
            np.add(y, b2, out=y)
            if output_sigmoid:
                expit(y, out=y)
            np.subtract(te[t], y, out=e)
            np.multiply(e, lr, out=e)
            if output_sigmoid:
                np.subtract(1.0, y, out=dy)
                np.multiply(dy, y, out=dy)
                np.multiply(e, dy, out=e)
            # hidden deltas (before any weight changes): (1 - h) h W2 e
            np.subtract(1.0, h, out=s)
            np.multiply(s, hw, out=s)
            if uniform:
                # every net has H units: broadcast its error over a (n_nets, H) view
                np.multiply(s_nh, e_col, out=s_nh)
                np.multiply(h_nh, e_col, out=tmp_nh)
            else:
                np.take(e, unit_net, out=eu)
                np.multiply(s, eu, out=s)
                np.multiply(h, eu, out=tmp)
            # v = momentum v + lr * gradient; w += v
            np.multiply(mv, momentum, out=mv)
            dger(1.0, s, x, a=mv_w1_t, overwrite_a=1)
            np.add(mv_w2, tmp, out=mv_w2)
            np.add(mv_b2, e, out=mv_b2)
            np.add(params, mv, out=params)
            if t & 63 == 63:
                np.abs(mv, out=mv_abs)
                np.less(mv_abs, 1e-200, out=mv_tiny)
                np.copyto(mv, 0.0, where=mv_tiny)
        if not np.all(np.isfinite(params[:: max(1, params.size // 64)])):
            raise FloatingPointError("online backprop diverged (non-finite weights)")

    out = []
    for j in range(n_nets):
        sl = slice(starts[j], starts[j] + hs[j])
        out.append((W1[:d, sl].copy(), W1[d, sl].copy(), W2[sl].copy()[:, None], b2[j : j + 1].copy()))
    return out


# Hidden units per engine call. Up to here one step's rank-1 update stays a single-threaded BLAS
# call of a few microseconds; far above it (4650 units, the whole hidden-size sweep) BLAS hands
# the update to its thread pool and a step cost milliseconds on a busy machine. More networks are
# trained in consecutive calls; each call replays the same per-epoch sample orders (a fresh order
# stream from the seed), so a network's weights do not depend on how the calls are cut.
_CHUNK_UNITS = 320


def _online_chunked(
    X: np.ndarray,
    T: np.ndarray,
    hidden_sizes: Sequence[int],
    init_params: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    output_sigmoid: bool,
    seed: int,
    epochs: int,
    lr: float,
    momentum: float,
    progress: bool = False,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    chunks: list[list[int]] = [[]]
    units = 0
    for j, h in enumerate(hidden_sizes):
        if chunks[-1] and units + h > _CHUNK_UNITS:
            chunks.append([])
            units = 0
        chunks[-1].append(j)
        units += h
    out: list = [None] * len(hidden_sizes)
    for idx in chunks:
        trained = _online_core(
            X,
            T[:, idx],
            [hidden_sizes[j] for j in idx],
            [init_params[j] for j in idx],
            output_sigmoid=output_sigmoid,
            order_rng=_order_rng(seed),
            epochs=epochs,
            lr=lr,
            momentum=momentum,
            progress=progress,
        )
        for j, p in zip(idx, trained, strict=True):
            out[j] = p
    return out


def _pybrain_init(gen: np.random.Generator, d: int, hidden: int, init: str):
    from calibrationless.nets import init_layer

    w1, b1 = init_layer(gen, init, d, hidden)
    w2, b2 = init_layer(gen, init, hidden, 1)
    return w1, b1, w2, b2


def train_online_backprop(
    X_scaled: np.ndarray,
    Y_scaled: np.ndarray,
    hidden: int,
    output_activation: str = "linear",
    runs: int = 1,
    seed: int = 0,
    epochs: int = 2000,
    lr: float = 0.35,
    momentum: float = 0.1,
    init: str = "pybrain",
    progress: bool = False,
) -> list[MLPHead]:
    """The paper's engine: per output column a d-``hidden``-1 net, sigmoid hidden layer.

    ``X_scaled`` (N, d), ``Y_scaled`` (N, k) (a (N,) vector is one column). Trains ``runs * k`` nets
    at once and returns them run-major: ``[run0 col0, run0 col1, ..., run1 col0, ...]``; each head's
    ``axes`` is ``(col,)``. ``output_activation`` 'linear' (the authors' nets) or 'sigmoid' (targets
    must then lie in (0, 1), e.g. 0/1 labels).
    """
    X = np.asarray(X_scaled, dtype=np.float64)
    Y = np.asarray(Y_scaled, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ValueError(f"online backprop: X {X.shape} and Y {Y.shape} must be (N, d) and (N, k)")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("online backprop: inputs or targets contain NaN or infinite values")
    if output_activation not in ("linear", "sigmoid"):
        raise ValueError(f"online backprop: output_activation must be 'linear' or 'sigmoid', not {output_activation!r}")
    if runs < 1 or epochs < 0 or hidden < 1:
        raise ValueError("online backprop: runs >= 1, hidden >= 1 and epochs >= 0 required")
    k = Y.shape[1]
    d = X.shape[1]
    inits, cols = [], []
    for r in range(runs):
        for c in range(k):
            inits.append(_pybrain_init(_net_rng(seed, r, c), d, hidden, init))
            cols.append(c)
    trained = _online_chunked(
        X,
        Y[:, cols],
        [hidden] * len(cols),
        inits,
        output_sigmoid=output_activation == "sigmoid",
        seed=seed,
        epochs=epochs,
        lr=lr,
        momentum=momentum,
        progress=progress,
    )
    return [
        MLPHead(axes=(c,), weights=[w1, w2], biases=[b1, b2], activations=["sigmoid", output_activation])
        for (w1, b1, w2, b2), c in zip(trained, cols, strict=True)
    ]
