"""What the Pyro and NumPyro samplers share: parameters, results, chain starts, the fit.

Both engines sample the same potential (half of eq. 11, `methods.deepsdf.posterior`) over a flat
vector theta = z (D,) or, with noise inference, theta = (z, u) with zeta^2 = zeta2_max sigmoid(u).
"""

from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from shapeuq.core import salts
from shapeuq.core.params import param
from shapeuq.core.types import Context, Observation
from shapeuq.methods.deepsdf.map_method import CODE_DRAWS
from shapeuq.methods.deepsdf.posterior import JointNoisePosterior, TorchPosterior, zeta2_to_unconstrained
from shapeuq.methods.latent_method import (LatentParams, LatentPosteriorMethod, draws_reconstruction, misfit_for,
                                           split_noise)

INITS = (*CODE_DRAWS, "map")  # chain starts: draws of either prior, or MAPs started at data draws


@dataclass(frozen=True)
class MCMCParams(LatentParams):
    """The paper's HMC/NUTS settings (initial step 1, dual averaging, diagonal Welford mass matrix,
    target acceptance 0.8), with chains/warm-up/samples scaled down from the paper's 20 x (100 + 500)
    so that a cell runs in well under a minute on one core.

    init: chain starting points, "prior" or "data" draws, or "map" (see `initial_points`).
    """

    chains: int = param(4, minimum=1)
    warmup: int = param(100, minimum=0)
    samples: int = param(100, minimum=1)
    init: str = param("data", choices=INITS)
    target_accept: float = param(0.8, above=0.0, below=1.0)
    step_size: float = param(1.0, above=0.0)
    map_steps: int = param(200, minimum=1)
    map_lr: float = param(0.05, above=0.0)


@dataclass(frozen=True)
class HMCParams(MCMCParams):
    """HMC: a fixed trajectory length; steps = length / step size.

    The default is pi/2, not the engines' 2 pi: after mass-matrix adaptation the target is close
    to a unit Gaussian, whose Hamiltonian flow has period 2 pi, so 2 pi returns every chain to
    its start (measured: bulk ESS of 16 of 1600 draws in some directions); pi/2 is a quarter period.
    """

    trajectory_length: float = param(math.pi / 2, above=0.0)


@dataclass(frozen=True)
class NUTSParams(MCMCParams):
    """NUTS with multinomial sampling; trees of at most 2^max_tree_depth - 1 leapfrog steps."""

    max_tree_depth: int = param(10, minimum=1)


@dataclass
class SamplerResult:
    """Draws (chains, draws, P) float32 in the sampler's coordinates and the run's diagnostics."""

    samples: np.ndarray
    grad_evals: int
    warmup_s: float
    sampling_s: float
    accept_rate: float
    divergences: int
    step_size: float
    num_steps: np.ndarray  # (chains, draws) leapfrog steps per sampling iteration
    divergent: np.ndarray | None = None  # (chains, draws) bool: the iteration's trajectory diverged
    max_tree_depth: int | None = None  # NUTS: the depth cap (None for HMC)

    @property
    def tree_depth(self) -> np.ndarray:
        """(chains, draws) NUTS tree depth: a tree of n leapfrog steps has depth ceil(log2(n + 1))."""
        return np.ceil(np.log2(self.num_steps.astype(np.float64) + 1.0)).astype(np.int64)

    @property
    def tree_depth_mean(self) -> float:
        """Mean NUTS tree depth (see `tree_depth`)."""
        return float(np.mean(self.tree_depth))

    def diagnostics(self) -> dict[str, float]:
        """Scalars of the run; NUTS adds the fraction of draws whose tree reached the depth cap."""
        out = {
            "grad_evals": int(self.grad_evals),
            "warmup_s": float(self.warmup_s),
            "sampling_s": float(self.sampling_s),
            "accept_rate": float(self.accept_rate),
            "divergences": int(self.divergences),
            "step_size": float(self.step_size),
            "tree_depth_mean": self.tree_depth_mean,
            "num_steps_mean": float(np.mean(self.num_steps)),
            "chains": int(self.samples.shape[0]),
        }
        if self.max_tree_depth is not None:
            out["max_tree_depth"] = int(self.max_tree_depth)
            out["tree_depth_saturation"] = float(np.mean(self.tree_depth >= self.max_tree_depth))
        return out

    def artifacts(self) -> dict[str, np.ndarray]:
        """Per-draw arrays for convergence checks: leapfrog steps, tree depth and divergences (chains, draws)."""
        out = {"num_steps": self.num_steps.astype(np.int32), "tree_depth": self.tree_depth.astype(np.int8)}
        if self.divergent is not None:
            out["divergent"] = np.asarray(self.divergent, dtype=bool)
        return out


def initial_points(posterior: TorchPosterior, params: MCMCParams, rng: np.random.Generator) -> np.ndarray:
    """Chain starting points (chains, P) float32.

    "prior": draws from the posterior's prior; "data": draws from the data prior (the training
    latents' mean and shrunk covariance); "map": Adam MAPs (`map_steps`, `map_lr`) started at data
    draws. With noise inference the last coordinate is the unconstrained u of `params.zeta2` (for
    "map" the joint MAP of (z, u)).
    """
    from shapeuq.methods.deepsdf.map_method import fit_map, initial_codes

    atlas = posterior.atlas
    kind = "prior" if params.init == "prior" else "data"
    z0 = initial_codes(atlas, params.chains, rng, kind=kind, prior=params.prior, sigma=params.sigma)
    if params.infer_noise:
        z0 = np.concatenate([z0, np.full((params.chains, 1), zeta2_to_unconstrained(params.zeta2, params.zeta2_max))], axis=1)
    if params.init == "map":
        import torch

        target = JointNoisePosterior(posterior) if params.infer_noise else posterior
        _, all_z, _ = fit_map(target, torch.as_tensor(z0, dtype=torch.float32), params.map_steps, params.map_lr)
        z0 = all_z.numpy()
    return z0.astype(np.float32)


class SampledLatentMethod(LatentPosteriorMethod):
    """Base of the MCMC methods: build the posterior, start the chains, sample, wrap the draws.

    Subclasses implement `sample(posterior, init (chains, P), seed) -> SamplerResult`.
    """

    version = "2"  # per-draw num_steps, tree_depth and divergent artifacts; tree-depth saturation

    @abc.abstractmethod
    def sample(self, posterior: TorchPosterior, init: np.ndarray, seed: int) -> SamplerResult:
        """Run the chains from `init` (chains, P) and return their draws and diagnostics."""

    def fit(self, observation: Observation, context: Context):
        p = self.params
        posterior = TorchPosterior(context.atlas, observation, zeta2=p.zeta2, prior=p.prior, sigma=p.sigma,
                                   likelihood=p.likelihood, zeta2_max=p.zeta2_max)
        rng = context.rng(salts.MCMC_INIT)
        t0 = time.perf_counter()
        init = initial_points(posterior, p, rng)
        init_s = time.perf_counter() - t0
        init_evals = posterior.n_evals
        result = self.sample(posterior, init, int(rng.integers(2**31 - 1)))
        return latent_reconstruction(context.atlas, observation, result, p, init_evals, init_s,
                                     misfit=misfit_for(self, observation, context))


def latent_reconstruction(atlas: Any, observation: Observation, result: SamplerResult, params: MCMCParams,
                          init_evals: int = 0, init_s: float = 0.0, misfit: tuple[Any, Observation] | None = None):
    """The reconstruction of a sampler run: predictive over thinned pooled draws, MMSE mesh, artifacts
    (per-chain draws `latent_samples` (chains, draws, D), `zeta2_samples` (chains, draws) with noise
    inference, and `SamplerResult.artifacts`)."""
    latents, zeta2 = split_noise(result.samples, params.infer_noise, params.zeta2_max)
    diagnostics = result.diagnostics()
    diagnostics["grad_evals"] += int(init_evals)
    diagnostics["warmup_s"] += init_s
    return draws_reconstruction(atlas, latents, zeta2, params, diagnostics, result.artifacts(), misfit=misfit,
                                observed_points=observation.points)
