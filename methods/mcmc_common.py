"""What the Pyro and NumPyro samplers share: parameters, results, initialisation, reconstruction.

Both engines sample the same potential (half of eq. 11, `methods.deepsdf.posterior`) over a flat
vector theta = z (D,) or, with noise inference, theta = (z, u) with zeta^2 = 10 sigmoid(u).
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
from shapeuq.core.types import Context, Method, Observation
from shapeuq.methods.deepsdf.map_method import CODE_DRAWS
from shapeuq.methods.deepsdf.posterior import (PREDICTIVES, JointNoisePosterior, PosteriorParams, TorchPosterior,
                                               zeta2_from_unconstrained, zeta2_to_unconstrained)

INITS = (*CODE_DRAWS, "map")  # chain starts: draws of either prior, or MAPs started at data draws


@dataclass(frozen=True)
class LatentParams(PosteriorParams):
    """The posterior (`PosteriorParams`) and predictive settings of the methods that draw latent codes.

    infer_noise: sample zeta^2 jointly (zeta2 is then its initial value, below 10 mm^2).
    n_predictive: posterior draws (thinned evenly over the pooled draws) used by the predictive.
    predictive: "latent" (the paper: S(x, z) over the draws), "observation" (plus N(0, zeta^2) of
        each draw, the model's posterior predictive) or "misfit" (plus the misfit field fitted on
        validation hearts for this method and setting; see `posterior.PREDICTIVES`, `deepsdf.misfit`).
    """

    infer_noise: bool = False
    n_predictive: int = param(200, minimum=1)
    predictive: str = param("latent", choices=PREDICTIVES,
                            doc="'latent': the paper's S(x, z) over the draws; 'observation': plus the noise "
                                "N(0, zeta^2); 'misfit': plus the misfit field fitted on validation hearts")

    def validate(self) -> None:
        if self.infer_noise:
            zeta2_to_unconstrained(self.zeta2)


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


def misfit_for(method: Method, observation: Observation, context: Context) -> tuple[Any, Observation] | None:
    """(misfit model, the observation) when the method's predictive is "misfit", else None.

    Raises MethodUnavailable (naming the command that fits one) if the atlas has no model for
    this method and setting; called from `check`, so the cell is skipped before any work.
    """
    if method.params.predictive != "misfit":
        return None
    from shapeuq.methods.deepsdf.misfit import load_model, model_key

    return load_model(context.atlas, model_key(method.name, method.params)), observation


def predictive_noise(params: Any, zeta2: np.ndarray | None) -> np.ndarray | float | None:
    """The noise variance each predictive draw carries: None for "latent", else its zeta^2 draw
    (noise inference) or the fixed zeta^2."""
    if params.predictive in ("latent", "misfit"):
        return None
    return params.zeta2 if zeta2 is None else zeta2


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

    @property
    def tree_depth_mean(self) -> float:
        """Mean NUTS tree depth: a tree of n leapfrog steps has depth ceil(log2(n + 1))."""
        return float(np.mean(np.ceil(np.log2(self.num_steps.astype(np.float64) + 1.0))))

    def diagnostics(self) -> dict[str, float]:
        return {
            "grad_evals": int(self.grad_evals),
            "warmup_s": float(self.warmup_s),
            "sampling_s": float(self.sampling_s),
            "accept_rate": float(self.accept_rate),
            "divergences": int(self.divergences),
            "step_size": float(self.step_size),
            "tree_depth_mean": self.tree_depth_mean,
            "num_steps_mean": float(np.mean(self.num_steps)),
        }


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
        z0 = np.concatenate([z0, np.full((params.chains, 1), zeta2_to_unconstrained(params.zeta2))], axis=1)
    if params.init == "map":
        import torch

        target = JointNoisePosterior(posterior) if params.infer_noise else posterior
        _, all_z, _ = fit_map(target, torch.as_tensor(z0, dtype=torch.float32), params.map_steps, params.map_lr)
        z0 = all_z.numpy()
    return z0.astype(np.float32)


def split_noise(samples: np.ndarray, infer_noise: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """(latent draws (C, N, D), zeta^2 draws (C, N) or None) from sampler draws (C, N, P)."""
    if not infer_noise:
        return samples.astype(np.float32), None
    return samples[..., :-1].astype(np.float32), zeta2_from_unconstrained(samples[..., -1]).astype(np.float32)


def thin_pooled(latents: np.ndarray, n: int) -> np.ndarray:
    """At most n draws (n, D), evenly spaced over the pooled chains (bounds the predictive's cost)."""
    pooled = latents.reshape(-1, latents.shape[-1])
    if len(pooled) <= n:
        return pooled
    return pooled[np.linspace(0, len(pooled) - 1, n).round().astype(int)]


class LatentPosteriorMethod(Method):
    """Base of the methods that draw from the latent posterior (Laplace, HMC, NUTS): they need the
    atlas, and with predictive="misfit" the atlas's misfit model (checked before any work; its file
    joins the cell's key)."""

    needs = frozenset({"atlas"})

    def check(self, observation: Observation, context: Context) -> None:
        super().check(observation, context)
        misfit_for(self, observation, context)

    @classmethod
    def input_digests(cls, params: dict[str, Any], atlas_path: str) -> dict[str, str]:
        from shapeuq.methods.deepsdf.misfit import input_digests

        return input_digests(params, atlas_path)


class SampledLatentMethod(LatentPosteriorMethod):
    """Base of the MCMC methods: build the posterior, start the chains, sample, wrap the draws.

    Subclasses implement `sample(posterior, init (chains, P), seed) -> SamplerResult`.
    """

    @abc.abstractmethod
    def sample(self, posterior: TorchPosterior, init: np.ndarray, seed: int) -> SamplerResult:
        """Run the chains from `init` (chains, P) and return their draws and diagnostics."""

    def fit(self, observation: Observation, context: Context):
        p = self.params
        posterior = TorchPosterior(context.atlas, observation, zeta2=p.zeta2, prior=p.prior, sigma=p.sigma,
                                   likelihood=p.likelihood)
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
    """The reconstruction of a sampler run: predictive over thinned pooled draws, MMSE mesh, artifacts."""
    latents, zeta2 = split_noise(result.samples, params.infer_noise)
    diagnostics = result.diagnostics()
    diagnostics["grad_evals"] += int(init_evals)
    diagnostics["warmup_s"] += init_s
    return draws_reconstruction(atlas, latents, zeta2, params, diagnostics, {}, misfit=misfit)


def draws_reconstruction(atlas: Any, latents: np.ndarray, zeta2: np.ndarray | None, params: Any,
                         diagnostics: dict[str, Any], artifacts: dict[str, np.ndarray],
                         z_mesh: np.ndarray | None = None, misfit: tuple[Any, Observation] | None = None):
    """A LatentReconstruction from posterior draws (C, N, D) and their zeta^2 (C, N) or None.

    Shared by the samplers and Laplace: stores the draws (and zeta^2 with its mean and std), thins
    both to `params.n_predictive` for the predictive (adding the noise if `params.predictive` asks),
    and meshes `z_mesh` (default: the MMSE, the mean of the draws); `misfit` (see `misfit_for`)
    adds the misfit field to the predictive.
    """
    from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction

    artifacts = {"latent_samples": latents, **artifacts}
    if zeta2 is not None:
        artifacts["zeta2_samples"] = zeta2
        diagnostics["zeta2_mean"] = float(zeta2.mean())
        diagnostics["zeta2_std"] = float(zeta2.std(ddof=1)) if zeta2.size > 1 else 0.0
    noise = predictive_noise(params, None if zeta2 is None else thin_pooled(zeta2[..., None], params.n_predictive)[:, 0])
    mesh = latents.reshape(-1, latents.shape[-1]).mean(0) if z_mesh is None else z_mesh
    return LatentReconstruction(atlas, thin_pooled(latents, params.n_predictive), z_mesh=mesh,
                                diagnostics=diagnostics, artifacts=artifacts, noise_var=noise, misfit=misfit)
