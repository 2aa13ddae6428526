"""The negative log posterior (11) over the latent code, defined once per engine (torch, JAX).

Potential (half of eq. 11, i.e. -log p(z | Y) up to a constant; residuals r_k in mm, zeta^2 in mm^2):

    likelihood="mean" (the paper, eq. 8):  U(z) = sum_k r_k^2 / (2 K zeta^2) + 0.5 (z - mu)^T Sigma^-1 (z - mu)
    likelihood="sum"  (ordinary Gaussian): U(z) = sum_k r_k^2 / (2 zeta^2)   + 0.5 (z - mu)^T Sigma^-1 (z - mu)

with r_k = S(x_k, z)_{j_k} - s_k and (mu, Sigma) = atlas.prior(prior, sigma).

Noise inference samples zeta^2 ~ U(0, zeta2_max) (the paper: 10 mm^2) jointly with z through the
unconstrained u = logit(zeta^2 / zeta2_max). Its potential adds the likelihood's normaliser and the Jacobian:

    U(z, u) = U(z; zeta^2(u)) + 0.5 n log zeta^2 - log |d zeta^2 / du|,

where n = K for "sum" and n = 1 for "mean": eq. (8) is the ordinary likelihood to the power
1/K, so its normaliser is too. Either way the posterior of zeta^2 centres on the mean squared
residual (the noise variance in mm^2); with "mean" it is broad (one effective observation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from shapeuq.core.params import param
from shapeuq.core.types import Observation

LIKELIHOODS = ("mean", "sum")
PRIORS = ("paper", "data", "data-lw")  # see Atlas.prior
# What a sampled reconstruction's predictive is: "latent" (the paper: S(x, z) over the draws z) or
# "observation" (the model's posterior predictive of a signed-distance value, S(x, z) + N(0, zeta^2)
# with each draw's zeta^2: the noise term of eq. (7) then carries what the atlas cannot represent), or
# "misfit" (S(x, z) + e(x), the misfit field fitted on validation hearts; see `misfit_model.py`).
PREDICTIVES = ("latent", "observation", "misfit")
ZETA2_MAX = 10.0  # the paper's U(0, 10) prior on zeta^2: the default upper bound `zeta2_max`


@dataclass(frozen=True)
class PosteriorParams:
    """The posterior's settings, shared by every DeepSDF method's Params: the noise variance zeta2
    (mm^2), the prior ("paper" | "data") with its sigma (None: the training sigma), the likelihood and
    the upper bound of the noise prior U(0, zeta2_max) (used by noise inference; in a cell's key only
    when it differs from the paper's 10 mm^2)."""

    zeta2: float = param(1.0, above=0.0, doc="the noise variance in mm^2")
    prior: str = param("paper", choices=PRIORS)
    sigma: float | None = param(None, above=0.0, doc="omit it for the training sigma")
    likelihood: str = param("mean", choices=LIKELIHOODS)
    zeta2_max: float = param(ZETA2_MAX, above=0.0, keyed="non-default",
                             doc="the upper bound (mm^2) of the noise prior zeta^2 ~ U(0, zeta2_max)")


def check_model(prior: str, likelihood: str) -> None:
    """Check a posterior's choices where it is built (Params declare the same choices)."""
    if likelihood not in LIKELIHOODS:
        raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}")
    if prior not in PRIORS:
        raise ValueError(f"prior must be one of {PRIORS}, got {prior!r}")


def prior_factor(atlas: Any, prior: str, sigma: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(mu (D,), W (D, D)) with (z - mu)^T Sigma^-1 (z - mu) = ||W (z - mu)||^2 (W = L^-1, Sigma = L L^T)."""
    mean, cov = atlas.prior(kind=prior, sigma=sigma)
    mean = np.asarray(mean, dtype=np.float64).reshape(-1)
    cov = np.asarray(cov, dtype=np.float64)
    d = atlas.latent_dim
    if mean.shape != (d,) or cov.shape != (d, d):
        raise ValueError(f"atlas prior must give mean ({d},) and cov ({d},{d}), got {mean.shape}, {cov.shape}")
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError(f"the {prior!r} prior covariance is not positive definite; shrink it or pick another prior") from None
    return mean, np.linalg.inv(chol)


def _noise_terms(n_obs: int, likelihood: str) -> int:
    """Effective number of observations in the likelihood's normaliser (see module docstring)."""
    return n_obs if likelihood == "sum" else 1


def zeta2_from_unconstrained(u, zeta2_max: float = ZETA2_MAX) -> np.ndarray:
    """zeta^2 = zeta2_max sigmoid(u), for samples of the unconstrained noise coordinate (numpy)."""
    return zeta2_max / (1.0 + np.exp(-np.asarray(u, dtype=np.float64)))


def zeta2_to_unconstrained(zeta2: float, zeta2_max: float = ZETA2_MAX) -> float:
    """Inverse of `zeta2_from_unconstrained` (for initialising the noise coordinate)."""
    if not 0.0 < zeta2 < zeta2_max:
        raise ValueError(f"zeta2 must lie in (0, zeta2_max = {zeta2_max}) for noise inference, got {zeta2}; "
                         "lower zeta2 or raise zeta2_max")
    p = zeta2 / zeta2_max
    return float(math.log(p) - math.log1p(-p))


class TorchPosterior:
    """-log p(z | Y) of eq. (11) (halved) for a torch atlas; counts every evaluation in `n_evals`.

    `potential(z)` takes z (D,) -> scalar or (M, D) -> (M,); `zeta2` (mm^2) may be overridden per
    call (a float or a tensor, e.g. for noise inference). `potential_noise(theta)` is the joint
    potential of theta = (z, u) with zeta^2 = zeta2_max sigmoid(u) (see the module docstring).
    A batched call of M codes counts M evaluations.
    """

    def __init__(self, atlas: Any, observation: Observation, zeta2: float = 1.0, prior: str = "paper",
                 sigma: float | None = None, likelihood: str = "mean", zeta2_max: float = ZETA2_MAX):
        import torch

        check_model(prior, likelihood)
        if len(observation) == 0:
            raise ValueError("the observation has no points; a posterior needs at least one")
        self.atlas = atlas
        self.observation = observation
        self.zeta2 = zeta2
        self.prior = prior
        self.sigma = sigma
        self.likelihood = likelihood
        self.zeta2_max = float(zeta2_max)
        self.latent_dim = int(atlas.latent_dim)
        self.n_obs = len(observation)
        self.points = torch.as_tensor(observation.points, dtype=torch.float32)
        self.surface = torch.as_tensor(observation.surface, dtype=torch.long)
        self.targets = torch.as_tensor(observation.sdf, dtype=torch.float32)
        mean, factor = prior_factor(atlas, prior, sigma)
        self.prior_mean = torch.as_tensor(mean, dtype=torch.float32)
        self.prior_w = torch.as_tensor(factor, dtype=torch.float32)
        self.n_evals = 0

    def residuals(self, z):
        """S(x_k, z)_{j_k} - s_k in mm: (K,) for z (D,), (M, K) for z (M, D)."""
        import torch

        sdf = self.atlas.sdf_mm_torch(self.points, z)  # (K, 4) or (M, K, 4)
        idx = self.surface.view(*([1] * (sdf.dim() - 2)), -1, 1).expand(*sdf.shape[:-1], 1)
        return torch.gather(sdf, -1, idx).squeeze(-1) - self.targets

    def potential(self, z, zeta2=None):
        """Half of eq. (11): scalar for z (D,), (M,) for z (M, D)."""
        zeta2 = self.zeta2 if zeta2 is None else zeta2
        self.n_evals += 1 if z.dim() == 1 else int(z.shape[0])
        r = self.residuals(z)
        sq = (r * r).sum(-1)
        scale = self.n_obs if self.likelihood == "mean" else 1
        w = (z - self.prior_mean) @ self.prior_w.T
        return 0.5 * sq / (scale * zeta2) + 0.5 * (w * w).sum(-1)

    def potential_and_grad(self, z, zeta2=None):
        """(potential, d potential / dz) at z (D,) or (M, D), both detached."""
        import torch

        z = z.detach().clone().requires_grad_(True)
        u = self.potential(z, zeta2)
        (g,) = torch.autograd.grad(u.sum(), z)
        return u.detach(), g

    def potential_noise(self, theta):
        """Joint potential of theta = (z, u) (D+1,) or (M, D+1), zeta^2 = zeta2_max sigmoid(u) ~ U(0, zeta2_max)."""
        import torch
        from torch.nn.functional import logsigmoid

        z, u = theta[..., :-1], theta[..., -1]
        zeta2 = self.zeta2_max * torch.sigmoid(u)
        n = _noise_terms(self.n_obs, self.likelihood)
        log_jac = math.log(self.zeta2_max) + logsigmoid(u) + logsigmoid(-u)
        return self.potential(z, zeta2) + 0.5 * n * torch.log(zeta2) - log_jac


class JointNoisePosterior:
    """`posterior` seen as a function of theta = (z, u) (its `potential_noise`), for `fit_map`."""

    def __init__(self, posterior: TorchPosterior):
        self.posterior = posterior

    def potential(self, theta):
        return self.posterior.potential_noise(theta)


def jax_potential(atlas: Any, observation: Observation, zeta2: Any = 1.0, prior: str = "paper",
                  sigma: float | None = None, likelihood: str = "mean",
                  infer_noise: bool = False, zeta2_max: float = ZETA2_MAX) -> Callable:
    """The JAX twin of `TorchPosterior`: a pure, jit-able function of a flat float32 vector.

    infer_noise=False: `fn(z, zeta2=None)` (zeta2 defaults to the given one; may be traced).
    infer_noise=True: `fn(theta)` with theta = (z, u), the joint potential of `potential_noise`.
    """
    fn, data = jax_potential_of_data(atlas, observation, zeta2, prior, sigma, likelihood, infer_noise, zeta2_max)
    if infer_noise:
        return lambda theta: fn(theta, data)
    return lambda z, zeta2=None: fn(z, data, zeta2)


def jax_potential_of_data(atlas: Any, observation: Observation, zeta2: Any = 1.0, prior: str = "paper",
                          sigma: float | None = None, likelihood: str = "mean",
                          infer_noise: bool = False, zeta2_max: float = ZETA2_MAX) -> tuple[Callable, tuple]:
    """(fn(theta, data), data): `jax_potential` with the observation as an argument, not a constant.

    A jitted program over `fn` then depends on the observation's size only, so NumPyro compiles
    it once for every observation of that size (`jit_model_args`) and JAX's persistent cache can
    serve it to later processes; the atlas weights stay compile-time constants.
    """
    import jax
    import jax.numpy as jnp

    check_model(prior, likelihood)
    if len(observation) == 0:
        raise ValueError("the observation has no points; a posterior needs at least one")
    data = (jnp.asarray(observation.points, dtype=jnp.float32), jnp.asarray(observation.surface, dtype=jnp.int32),
            jnp.asarray(observation.sdf, dtype=jnp.float32))
    mean, factor = prior_factor(atlas, prior, sigma)
    mu = jnp.asarray(mean, dtype=jnp.float32)
    w_prior = jnp.asarray(factor, dtype=jnp.float32)
    k = len(observation)
    scale = float(k if likelihood == "mean" else 1)
    n_noise = float(_noise_terms(k, likelihood))
    sdf_fn = atlas.jax_sdf_mm
    zeta2_default = zeta2

    def potential(z, data, zeta2=None):
        pts, surf, targets = data
        zeta2 = zeta2_default if zeta2 is None else zeta2
        sdf = sdf_fn(pts, z)  # (K, 4)
        r = jnp.take_along_axis(sdf, surf[:, None], axis=1)[:, 0] - targets
        w = w_prior @ (z - mu)
        return 0.5 * jnp.sum(r * r) / (scale * zeta2) + 0.5 * jnp.sum(w * w)

    if not infer_noise:
        return potential, data

    def potential_noise(theta, data):
        z, u = theta[:-1], theta[-1]
        zeta2_u = zeta2_max * jax.nn.sigmoid(u)
        log_jac = math.log(zeta2_max) + jax.nn.log_sigmoid(u) + jax.nn.log_sigmoid(-u)
        return potential(z, data, zeta2_u) + 0.5 * n_noise * jnp.log(zeta2_u) - log_jac

    return potential_noise, data
