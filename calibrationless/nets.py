"""Torch models for the localiser: many small MLPs trained at once as one batched model.

More in ``docs/modules.md`` (section ``calibrationless.nets``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from calibrationless.model import ACTIVATIONS, MLPHead

INIT_SCHEMES = ("pybrain", "xavier", "kaiming", "lecun")


def torch_activation(name: str, x: torch.Tensor) -> torch.Tensor:
    if name == "linear":
        return x
    if name == "sigmoid":
        return torch.sigmoid(x)
    if name == "tanh":
        return torch.tanh(x)
    if name == "relu":
        return torch.relu(x)
    if name == "silu":
        return torch.nn.functional.silu(x)
    if name == "softplus":
        return torch.nn.functional.softplus(x)
    raise ValueError(f"unknown activation '{name}' (known: {', '.join(ACTIVATIONS)})")


def init_layer(
    gen: np.random.Generator, scheme: str, n_in: int, n_out: int, shape_prefix: tuple[int, ...] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Weights ``(*prefix, n_in, n_out)`` and biases ``(*prefix, n_out)`` (float64) by ``scheme``."""
    wshape = (*shape_prefix, n_in, n_out)
    bshape = (*shape_prefix, n_out)
    if scheme == "pybrain":
        return gen.standard_normal(wshape), gen.standard_normal(bshape)
    if scheme == "xavier":
        a = math.sqrt(6.0 / (n_in + n_out))
        return gen.uniform(-a, a, wshape), np.zeros(bshape)
    if scheme == "kaiming":
        return gen.standard_normal(wshape) * math.sqrt(2.0 / n_in), np.zeros(bshape)
    if scheme == "lecun":
        return gen.standard_normal(wshape) * math.sqrt(1.0 / n_in), np.zeros(bshape)
    raise ValueError(f"unknown init scheme '{scheme}' (known: {', '.join(INIT_SCHEMES)})")


class BatchedMLP(nn.Module):
    """``n_nets`` MLPs of sizes ``sizes`` = [n_in, h1, ..., n_out] evaluated together.

    ``forward(x)`` takes ``(N, n_in)`` (every net sees the same inputs) or ``(n_nets, N, n_in)``
    and returns ``(n_nets, N, n_out)``.
    """

    def __init__(
        self,
        n_nets: int,
        sizes: Sequence[int],
        activations: Sequence[str],
        init: str = "xavier",
        seed: int = 0,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        if len(sizes) < 2 or len(activations) != len(sizes) - 1:
            raise ValueError("BatchedMLP: need len(activations) == len(sizes) - 1 >= 1")
        for a in activations:
            if a not in ACTIVATIONS:
                raise ValueError(f"BatchedMLP: unknown activation '{a}'")
        self.n_nets = int(n_nets)
        self.sizes = tuple(int(s) for s in sizes)
        self.activations = tuple(activations)
        self.init = init
        gen = np.random.default_rng(seed)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for n_in, n_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            w, b = init_layer(gen, init, n_in, n_out, (self.n_nets,))
            self.weights.append(nn.Parameter(torch.as_tensor(w, dtype=dtype)))
            self.biases.append(nn.Parameter(torch.as_tensor(b[:, None, :], dtype=dtype)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.n_nets, -1, -1)
        h = x
        for w, b, a in zip(self.weights, self.biases, self.activations, strict=True):
            h = torch_activation(a, torch.baddbmm(b, h, w))
        return h

    def l2_penalty(self) -> torch.Tensor:
        """Sum of squared weights (biases excluded) per net, shape (n_nets,)."""
        return sum(w.pow(2).sum(dim=(1, 2)) for w in self.weights)

    @torch.no_grad()
    def to_heads(self, axes: Sequence[int]) -> list[MLPHead]:
        """One numpy ``MLPHead`` per net, each producing the target axes ``axes``."""
        heads = []
        for n in range(self.n_nets):
            heads.append(
                MLPHead(
                    axes=tuple(int(a) for a in axes),
                    weights=[w[n].detach().cpu().double().numpy().copy() for w in self.weights],
                    biases=[b[n, 0].detach().cpu().double().numpy().copy() for b in self.biases],
                    activations=list(self.activations),
                )
            )
        return heads

    @classmethod
    def from_heads(cls, heads: Sequence[MLPHead], dtype: torch.dtype = torch.float64) -> BatchedMLP:
        """Stack heads of identical shape and activations into one batched model."""
        if not heads:
            raise ValueError("BatchedMLP.from_heads: no heads")
        first = heads[0]
        sizes = [first.weights[0].shape[0]] + [w.shape[1] for w in first.weights]
        for h in heads:
            if [h.weights[0].shape[0]] + [w.shape[1] for w in h.weights] != sizes or h.activations != first.activations:
                raise ValueError("BatchedMLP.from_heads: heads differ in shape or activations")
        model = cls(len(heads), sizes, first.activations, init="xavier", seed=0, dtype=dtype)
        with torch.no_grad():
            for k in range(len(sizes) - 1):
                model.weights[k].copy_(torch.as_tensor(np.stack([h.weights[k] for h in heads]), dtype=dtype))
                model.biases[k].copy_(torch.as_tensor(np.stack([h.biases[k] for h in heads])[:, None, :], dtype=dtype))
        return model
