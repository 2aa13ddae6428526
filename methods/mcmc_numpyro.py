"""HMC and NUTS on NumPyro/JAX: the paper's samplers and settings on a compiled engine.

The potential is the JAX twin of the torch posterior (`posterior.jax_potential`), the same eq. (11);
the engine (kernel, schedule, compiled programs) is `numpyro_engine`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from shapeuq.core.params import param
from shapeuq.core.registry import method
from shapeuq.methods.mcmc_common import INITS, HMCParams, NUTSParams, SampledLatentMethod
from shapeuq.methods.numpyro_engine import CHAIN_METHODS, Kernel, Schedule, enable_compilation_cache, run_numpyro


@dataclass(frozen=True)
class NumPyroHMCParams(HMCParams):
    """HMC settings (see `MCMCParams`) plus NumPyro's chain_method."""

    chain_method: str = param("sequential", choices=CHAIN_METHODS)


@dataclass(frozen=True)
class NumPyroNUTSParams(NUTSParams):
    """NUTS settings (see `MCMCParams`) plus NumPyro's chain_method."""

    chain_method: str = param("sequential", choices=CHAIN_METHODS)


@dataclass(frozen=True)
class WarmNUTSParams(NUTSParams):
    """Warm-started NUTS: chains start at MAPs, the Laplace covariance at the best MAP is the dense
    inverse mass matrix (not adapted), only the step size adapts during a short warm-up."""

    init: str = param("map", choices=("map",), doc="the warm-started sampler starts at MAPs")
    warmup: int = 50  # NumPyro's windowed step-size adaptation is unreliable below ~50 steps
    chain_method: str = param("sequential", choices=CHAIN_METHODS)


MASS_INITS = ("identity", "laplace")


@dataclass(frozen=True)
class DenseNUTSParams(NumPyroNUTSParams):
    """NUTS with a dense mass matrix adapted in warm-up (NumPyro's windowed Welford estimate of the
    full covariance of theta, regularised towards the identity), for sharp, correlated posteriors.

    With noise inference theta = (z, u), u = logit(zeta^2 / 10): the metric couples zeta^2 and z.
    mass_init: "identity" (NumPyro's start) or "laplace" (the Laplace covariance at the best chain
    start, one Hessian, replaced by the adapted estimate after the first slow window).
    The chains start at MAPs (`init="map"`), and warm up longer than the diagonal rows: a dense
    metric has P (P + 1) / 2 entries to estimate.
    """

    warmup: int = 300
    init: str = param("map", choices=INITS)
    mass_init: str = param("identity", choices=MASS_INITS,
                           doc="'identity' or 'laplace': the Laplace covariance at the best chain start")


@dataclass(frozen=True)
class DenseHMCParams(NumPyroHMCParams):
    """HMC with a dense mass matrix adapted in warm-up (see `DenseNUTSParams`)."""

    warmup: int = 300
    init: str = param("map", choices=INITS)
    mass_init: str = param("identity", choices=MASS_INITS,
                           doc="'identity' or 'laplace': the Laplace covariance at the best chain start")


def laplace_metric(posterior, init, infer_noise: bool):
    """(Laplace covariance (P, P) at the lowest-potential row of init (chains, P), gradient evaluations
    it cost: the Hessian counts as P, the potentials as one per chain)."""
    import torch

    from shapeuq.methods.laplace import laplace_components

    theta = torch.as_tensor(init)
    with torch.no_grad():
        values = posterior.potential_noise(theta) if infer_noise else posterior.potential(theta)
    best = int(torch.argmin(values))
    cov = laplace_components(posterior, init[[best]], infer_noise=infer_noise).covariances[0]
    return cov, init.shape[1] + len(init)


class _NumPyroMethod(SampledLatentMethod):
    """Shared fit of the NumPyro samplers: the JAX twin of the posterior, sampled by NumPyro."""

    requires = ("numpyro", "jax")
    kernel_name = ""

    def kernel(self, posterior, init) -> tuple[Kernel, int]:
        """(the transition kernel, gradient evaluations spent preparing it)."""
        p = self.params
        if self.kernel_name == "nuts":
            return Kernel("nuts", p.step_size, p.target_accept, max_tree_depth=p.max_tree_depth), 0
        return Kernel("hmc", p.step_size, p.target_accept, trajectory_length=p.trajectory_length), 0

    def sample(self, posterior, init, seed):
        from shapeuq.methods.deepsdf.posterior import jax_potential_of_data

        p = self.params
        enable_compilation_cache()
        fn, data = jax_potential_of_data(posterior.atlas, posterior.observation, zeta2=p.zeta2, prior=p.prior,
                                         sigma=p.sigma, likelihood=p.likelihood, infer_noise=p.infer_noise,
                                         zeta2_max=p.zeta2_max)
        kernel, evals = self.kernel(posterior, init)
        # what fixes `fn` apart from the observation's values (see jax_potential_of_data)
        reuse = (posterior.atlas, p.zeta2, p.prior, p.sigma, p.likelihood, p.infer_noise, p.zeta2_max,
                 len(posterior.observation))
        result = run_numpyro(fn, init, kernel, Schedule(p.warmup, p.samples, p.chain_method), seed=seed,
                             data=data, reuse=reuse)
        result.grad_evals += evals
        return result


@method("hmc-numpyro")
class HMCNumPyro(_NumPyroMethod):
    """HMC on NumPyro over the DeepSDF latent (needs the atlas; no normals); same settings and
    outputs as `hmc-pyro`. Cost: chains x (warm-up + samples) x trajectory_length / step size
    gradient evaluations, compiled by XLA (the first call also compiles)."""

    Params = NumPyroHMCParams
    kernel_name = "hmc"


@method("nuts-numpyro")
class NUTSNumPyro(_NumPyroMethod):
    """NUTS (multinomial) on NumPyro over the DeepSDF latent (needs the atlas; no normals); same
    settings and outputs as `nuts-pyro`. Cost: chains x (warm-up + samples) x 2^tree depth
    gradient evaluations, compiled by XLA."""

    Params = NumPyroNUTSParams
    kernel_name = "nuts"


@method("nuts-numpyro-warm")
class WarmNUTSNumPyro(_NumPyroMethod):
    """NUTS on NumPyro warm-started at MAPs with the Laplace covariance of the best MAP as dense
    inverse mass matrix and a short step-size-only warm-up (beyond the paper). Needs the atlas.
    Cost: the MAPs (chains x map_steps), one Hessian, then NUTS as `nuts-numpyro`."""

    Params = WarmNUTSParams
    kernel_name = "nuts"

    def kernel(self, posterior, init):
        p = self.params
        cov, evals = laplace_metric(posterior, init, p.infer_noise)
        return (Kernel("nuts", p.step_size, p.target_accept, max_tree_depth=p.max_tree_depth, adapt_mass_matrix=False,
                       inverse_mass_matrix=cov), evals)


class _DenseMethod(_NumPyroMethod):
    """A NumPyro sampler whose warm-up adapts a dense mass matrix (see `DenseNUTSParams`)."""

    def kernel(self, posterior, init):
        kernel, evals = super().kernel(posterior, init)
        if self.params.mass_init == "identity":
            return dataclasses.replace(kernel, dense_mass=True), evals
        cov, more = laplace_metric(posterior, init, self.params.infer_noise)
        return dataclasses.replace(kernel, dense_mass=True, inverse_mass_matrix=cov), evals + more


@method("nuts-numpyro-dense")
class DenseNUTSNumPyro(_DenseMethod):
    """NUTS on NumPyro with a dense mass matrix adapted during a longer warm-up (beyond the paper),
    chains started at MAPs. Needs the atlas. Cost: the MAPs (chains x map_steps), then NUTS as
    `nuts-numpyro` (a dense metric costs a P x P product per leapfrog step, small beside the network)."""

    Params = DenseNUTSParams
    kernel_name = "nuts"


@method("hmc-numpyro-dense")
class DenseHMCNumPyro(_DenseMethod):
    """HMC on NumPyro with a dense mass matrix adapted during a longer warm-up (beyond the paper),
    chains started at MAPs. Needs the atlas. Cost: the MAPs, then HMC as `hmc-numpyro`."""

    Params = DenseHMCParams
    kernel_name = "hmc"
