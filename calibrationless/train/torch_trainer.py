"""The torch trainer of the better recipes: many full-batch networks at once (``BatchedMLP``).

Adam or L-BFGS on squared or Huber loss, optional standardisation folded back into the heads, ensembles
and Bayesian-bootstrap members; the heads it returns are plain numpy ``MLPHead``s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from calibrationless.model import MLPHead
from calibrationless.train.recipes import Recipe


def _torch_threads() -> None:
    import torch

    # These problems are tiny (a few hundred samples, small matrices): one thread is as fast as
    # two on an idle machine, and on a busy 2-core machine extra threads spin against each other
    # (measured: 4 ms per Adam step with 1 thread against 125 ms with 2 under load).
    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def _train_torch(recipe: Recipe, X: np.ndarray, T: np.ndarray, n_models: int, seed: int, epochs: int, progress: bool,
                 init_heads: list[MLPHead] | None = None):
    """Train ``n_models * ensemble`` members (x3 nets when per axis) at once; returns heads per model.

    ``init_heads`` (one per net, in training order): continue from these weights instead of a fresh
    initialisation (no standardisation then: the heads already read the transform's output; inputs
    whose first-layer weights are all zero stay pinned unless they vary in these samples)."""
    import torch

    from calibrationless.nets import BatchedMLP

    _torch_threads()
    n, d = X.shape
    k = T.shape[1]
    members = n_models * recipe.ensemble
    n_out = 1 if recipe.per_axis else k
    n_nets = members * (k if recipe.per_axis else 1)
    torch.manual_seed(seed)
    sizes = [d, *recipe.hidden, n_out]
    acts = [recipe.activation] * len(recipe.hidden) + [recipe.output_activation]
    # Standardising inputs and targets (statistics of this training set) conditions the problem and
    # makes one weight decay fit every input; the affine maps are folded into the first and last
    # layers afterwards, so the heads read the transform's output and write the target scaling.
    # An input that does not vary over the training set (a joint held still while collecting)
    # carries no information; its weights stay zero so that noise on it later changes nothing.
    keep = X.std(axis=0) > 1e-3 if recipe.drop_constant_inputs else np.ones(d, dtype=bool)
    if init_heads is not None:
        keep = np.any(np.stack([h.weights[0] for h in init_heads]) != 0.0, axis=(0, 2))
        if recipe.drop_constant_inputs:  # an input still in the first samples that varies now is learnt from
            keep |= X.std(axis=0) > 1e-3
    x_mu, x_sd = np.zeros(d), np.ones(d)
    t_mu, t_sd = np.zeros(k), np.ones(k)
    if recipe.standardize and init_heads is None:
        x_mu, x_sd = X.mean(axis=0), X.std(axis=0)
        flat = x_sd < 1e-3  # (nearly) constant inputs: leave them as they are
        x_mu[flat], x_sd[flat] = 0.0, 1.0
        if recipe.output_activation == "linear":
            t_mu, t_sd = T.mean(axis=0), np.maximum(T.std(axis=0), 1e-6)
    # float32 is twice as fast here and ample for training; the heads are handed over as float64
    dtype = torch.float32
    if init_heads is not None:
        if len(init_heads) != n_nets:
            raise ValueError(f"recipe {recipe.name}: resuming needs {n_nets} networks, the model has {len(init_heads)}")
        net = BatchedMLP.from_heads(init_heads, dtype=dtype)
    else:
        net = BatchedMLP(n_nets, sizes, acts, init=recipe.init, seed=seed, dtype=dtype)
    xt = torch.as_tensor((X - x_mu) / x_sd * keep, dtype=dtype)
    tt = torch.as_tensor((T - t_mu) / t_sd, dtype=dtype)
    delta = torch.as_tensor(recipe.huber_delta / t_sd, dtype=dtype)  # per axis, in the training units
    if recipe.per_axis:
        target = tt.T.repeat(members, 1).unsqueeze(-1)  # (n_nets, N, 1), net i learns axis i % k
        delta = delta.repeat(members)[:, None, None]
    else:
        target = tt.unsqueeze(0).expand(n_nets, -1, -1)
    gen = torch.Generator().manual_seed(int(seed))
    sample_w = None
    if recipe.bootstrap:
        # Bayesian bootstrap: every member (all of its nets) sees the samples with its own random
        # weights, so the members differ by data as well as by initial weights
        draws = torch.empty((members, n), dtype=dtype).exponential_(1.0, generator=gen)
        draws = draws / draws.mean(dim=1, keepdim=True)
        sample_w = draws.repeat_interleave(n_nets // members, dim=0).unsqueeze(-1)

    def loss_fn() -> torch.Tensor:
        x_in = xt
        if recipe.input_noise > 0:
            x_in = xt.unsqueeze(0) + recipe.input_noise * torch.randn((n_nets, *xt.shape), generator=gen, dtype=dtype)
        r = net(x_in) - target
        if recipe.loss == "huber":
            a = r.abs()
            per = torch.where(a <= delta, 0.5 * r * r, delta * (a - 0.5 * delta))
        else:
            per = r.pow(2)
        if sample_w is not None:
            per = per * sample_w
        data = per.mean(dim=(1, 2))
        return (data + recipe.weight_decay * net.l2_penalty()).sum()

    it = range(epochs)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"{recipe.name} ({n_nets} nets)", unit="step")
    if recipe.optimizer == "adam":
        opt = torch.optim.Adam(net.parameters(), lr=recipe.lr)
        for step in it:
            frac = step / max(1, epochs - 1)
            for g in opt.param_groups:
                g["lr"] = recipe.lr_final + 0.5 * (recipe.lr - recipe.lr_final) * (1 + math.cos(math.pi * frac))
            opt.zero_grad(set_to_none=True)
            loss = loss_fn()
            loss.backward()
            opt.step()
    elif recipe.optimizer == "lbfgs":
        opt = torch.optim.LBFGS(
            net.parameters(), lr=recipe.lr, max_iter=20, history_size=50, line_search_fn="strong_wolfe"
        )

        def closure():
            opt.zero_grad(set_to_none=True)
            loss = loss_fn()
            loss.backward()
            return loss

        for _ in it:
            opt.step(closure)
    else:
        raise ValueError(f"recipe {recipe.name}: unknown optimizer '{recipe.optimizer}'")
    if not all(torch.isfinite(p).all() for p in net.parameters()):
        raise FloatingPointError(f"recipe {recipe.name}: training diverged")

    models = []
    heads = net.to_heads(axes=(0,) if recipe.per_axis else tuple(range(k)))
    for i, h in enumerate(heads):
        cols = [i % k] if recipe.per_axis else list(range(k))
        # trained on (x - mu) / sd * keep
        gain = keep / x_sd
        h.biases[0] = h.biases[0] - (x_mu * gain) @ h.weights[0]
        h.weights[0] = h.weights[0] * gain[:, None]
        h.weights[-1] = h.weights[-1] * t_sd[cols][None, :]
        h.biases[-1] = h.biases[-1] * t_sd[cols] + t_mu[cols]
    for m in range(n_models):
        mem = []
        for e in range(recipe.ensemble):
            i = m * recipe.ensemble + e
            if recipe.per_axis:
                grp = heads[i * k : (i + 1) * k]
                mem.append([dataclasses.replace(h, axes=(a,)) for a, h in enumerate(grp)])
            else:
                mem.append([heads[i]])
        models.append(mem)
    return models
