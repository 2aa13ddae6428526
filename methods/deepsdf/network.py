"""The DeepSDF auto-decoder S_theta(x, z) -> R^4 with Lipschitz-bounded layers (Liu et al. 2022).

Every linear layer i carries a trainable c_i and uses the weights
W_hat = W * min(1, softplus(c_i) / absrowsum(W)) row by row, so that the infinity norm of
W_hat (the largest absolute row sum) is at most softplus(c_i); the training loss adds
alpha * prod_i softplus(c_i), a bound on the network's Lipschitz constant (tanh is 1-Lipschitz).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F


@dataclass(frozen=True)
class Architecture:
    """Sizes of the network; the defaults are the paper's (5 x 256, tanh, latent 64, 4 outputs)."""

    latent_dim: int = 64
    hidden: int = 256
    n_layers: int = 5
    n_out: int = 4
    coord_dim: int = 3

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def dims(self) -> list[tuple[int, int]]:
        """(in, out) of every linear layer, input layer first, output layer last."""
        sizes = [self.coord_dim + self.latent_dim] + [self.hidden] * self.n_layers + [self.n_out]
        return list(zip(sizes[:-1], sizes[1:]))


class LipschitzLinear(nn.Module):
    """A linear layer whose rows are rescaled to absolute row sum <= softplus(c) (Liu et al. 2022)."""

    def __init__(self, n_in: int, n_out: int, generator: torch.Generator | None = None):
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        w = (torch.rand(n_out, n_in, generator=generator) * 2 - 1) * bound
        b = (torch.rand(n_out, generator=generator) * 2 - 1) * bound
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(b)
        # Start with the bound equal to the initial infinity norm (Liu et al.): softplus(c) = max row sum.
        init = float(w.abs().sum(dim=1).max())
        self.c = nn.Parameter(torch.tensor(init + math.log(-math.expm1(-init)), dtype=torch.float32))

    def lipschitz_bound(self) -> torch.Tensor:
        return F.softplus(self.c)

    def effective_weight(self) -> torch.Tensor:
        """W_hat = W * min(1, softplus(c) / absrowsum(W)), row by row."""
        rowsum = self.weight.abs().sum(dim=1, keepdim=True)
        scale = torch.clamp(self.lipschitz_bound() / rowsum.clamp_min(1e-12), max=1.0)
        return self.weight * scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(x, self.effective_weight(), self.bias)


class SDFNet(nn.Module):
    """S_theta(x_norm, z): concat(x, z) -> n_layers x (Lipschitz linear + tanh) -> linear -> n_out.

    `forward(x (K,3), z (D,) or (B,D))` returns (K, n_out) or (B, K, n_out); the first layer is
    split into its coordinate and latent columns so a batch of latents shares the x-part.
    `forward_pairs(x (N,3), z (N,D))` evaluates one latent per point (training).
    """

    def __init__(self, arch: Architecture = Architecture(), seed: int = 0):
        super().__init__()
        self.arch = arch
        gen = torch.Generator().manual_seed(int(seed))
        self.layers = nn.ModuleList(LipschitzLinear(i, o, gen) for i, o in arch.dims)

    def lipschitz_product(self) -> torch.Tensor:
        """prod_i softplus(c_i), the term that (2) multiplies by alpha."""
        return torch.stack([layer.lipschitz_bound() for layer in self.layers]).prod()

    def _trunk(self, h: torch.Tensor) -> torch.Tensor:
        for layer in self.layers[1:-1]:
            h = torch.tanh(layer(h))
        return self.layers[-1](h)

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        if x.ndim != 2 or x.shape[1] != self.arch.coord_dim:
            raise ValueError(f"x must have shape (K, {self.arch.coord_dim}), got {tuple(x.shape)}")
        if z.shape[-1] != self.arch.latent_dim or z.ndim not in (1, 2):
            raise ValueError(f"z must have shape ({self.arch.latent_dim},) or (B, {self.arch.latent_dim}), "
                             f"got {tuple(z.shape)}")
        first = self.layers[0]
        w = first.effective_weight()
        d = self.arch.coord_dim
        hx = x @ w[:, :d].T + first.bias  # (K, H)
        hz = z @ w[:, d:].T  # (H,) or (B, H)
        h = hx + hz if z.ndim == 1 else hx[None, :, :] + hz[:, None, :]
        return self._trunk(torch.tanh(h))

    def forward_pairs(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """One latent per point: x (N, 3), z (N, D) -> (N, n_out)."""
        return self._trunk(torch.tanh(self.layers[0](torch.cat([x, z], dim=1))))

    def effective_params(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(W_hat, b) of every layer as float32 numpy arrays (what the JAX twin uses)."""
        with torch.no_grad():
            return [(layer.effective_weight().numpy().astype(np.float32).copy(),
                     layer.bias.numpy().astype(np.float32).copy()) for layer in self.layers]

    def flops_per_point(self) -> int:
        """Multiply-adds x 2 of one forward evaluation at one point (for the benchmark's roofline)."""
        return int(sum(2 * i * o for i, o in self.arch.dims))
