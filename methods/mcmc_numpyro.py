"""HMC and NUTS on NumPyro/JAX: the paper's samplers and settings on a compiled engine.

The potential is the JAX twin of the torch posterior (`posterior.jax_potential`), the same eq. (11).
`chain_method` is NumPyro's: "sequential" (one chain after another), "vectorized" (all chains in one
vmapped program, batched matrix products) or "parallel" (one XLA host device per chain; needs
XLA_FLAGS=--xla_force_host_platform_device_count=N before jax is imported, else NumPyro falls back
to sequential). The benchmark `benchmarks/bench_samplers.py` measures them: "sequential" is the
default, because vmapped NUTS chains advance in lockstep (every iteration costs the deepest tree of
any chain): with the default atlas, 4 chains took 124 s vectorized against 74 s sequential.

Gradient evaluations are the leapfrog steps of warm-up and sampling (NumPyro's `num_steps`) plus
one initial evaluation per chain; the few evaluations of NumPyro's step-size search at the start
of each adaptation window are not exposed by NumPyro and not counted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from shapeuq.core.registry import method
from shapeuq.methods.mcmc_common import HMCParams, NUTSParams, SampledLatentMethod, SamplerResult

CHAIN_METHODS = ("sequential", "vectorized", "parallel")


COMPILATION_CACHE_BYTES = 2 << 30


def enable_compilation_cache(path: str | None = None) -> None:
    """Keep XLA's compiled samplers on disk (`$SHAPEUQ_CACHE/jax`, or `path`, which also replaces a
    cache set before): a later fit with an observation of the same size, settings and atlas, in
    any process, skips the compile (seconds per fit).

    A size limit is set because only then does JAX lock the cache: without it, entries are written
    in place without a lock, and two workers died (SIGSEGV/SIGABRT) in a `make bench` run, most
    likely reading an entry the other was still writing.
    """
    import jax

    from shapeuq.datasets.cohort import cache_dir

    if path is not None or jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", str(path or cache_dir() / "jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        jax.config.update("jax_compilation_cache_max_size", COMPILATION_CACHE_BYTES)


def run_numpyro(potential: Callable, init: np.ndarray, kernel: str = "nuts", warmup: int = 100,
                samples: int = 100, seed: int = 0, step_size: float = 1.0, target_accept: float = 0.8,
                max_tree_depth: int = 10, trajectory_length: float = np.pi / 2,
                chain_method: str = "sequential", inverse_mass_matrix: np.ndarray | None = None,
                adapt_mass_matrix: bool = True, data: tuple | None = None) -> SamplerResult:
    """Run `len(init)` chains of NumPyro HMC/NUTS on a pure JAX `potential(theta (P,)) -> scalar`,
    or on `potential(theta, data)` when `data` is given (then the data are arguments of the compiled
    sampler, not constants: `jit_model_args`, one compile per data size).

    Defaults are the paper's settings (diagonal Welford mass matrix). A given dense
    `inverse_mass_matrix` (P, P) with `adapt_mass_matrix=False` is the warm-started variant.
    """
    import jax
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist
    from numpyro.infer import HMC, MCMC, NUTS

    if kernel not in ("hmc", "nuts"):
        raise ValueError(f"kernel must be 'hmc' or 'nuts', got {kernel!r}")
    if chain_method not in CHAIN_METHODS:
        raise ValueError(f"chain_method must be one of {CHAIN_METHODS}, got {chain_method!r}")
    init = np.asarray(init, dtype=np.float32)
    chains, dim = init.shape
    if data is None:
        common: dict = dict(potential_fn=potential)
        args: tuple = ()
    else:
        def model(*data):
            theta = numpyro.sample("theta", dist.ImproperUniform(dist.constraints.real_vector, (), event_shape=(dim,)))
            numpyro.factor("posterior", -potential(theta, data))

        common, args = dict(model=model), tuple(data)
    common.update(step_size=step_size, adapt_step_size=True, adapt_mass_matrix=adapt_mass_matrix,
                  target_accept_prob=target_accept)
    if inverse_mass_matrix is not None:
        common.update(inverse_mass_matrix=jnp.asarray(inverse_mass_matrix, dtype=jnp.float32),
                      dense_mass=np.ndim(inverse_mass_matrix) == 2)
    k = (NUTS(max_tree_depth=max_tree_depth, **common) if kernel == "nuts"
         else HMC(trajectory_length=trajectory_length, **common))
    mcmc = MCMC(k, num_warmup=warmup, num_samples=samples, num_chains=chains, chain_method=chain_method,
                progress_bar=False, jit_model_args=data is not None)
    fields = ("num_steps", "accept_prob", "diverging", "adapt_state.step_size")
    start = jnp.asarray(init if chains > 1 else init[0])
    if data is not None:
        start = {"theta": start}
    key = jax.random.PRNGKey(seed)
    t0 = time.perf_counter()
    warm_steps = 0
    if warmup > 0:
        mcmc.warmup(key, *args, init_params=start, extra_fields=("num_steps",), collect_warmup=True)
        warm_steps = int(np.sum(np.asarray(mcmc.get_extra_fields()["num_steps"])))
        key = mcmc.post_warmup_state.rng_key
        start = None
    t1 = time.perf_counter()
    mcmc.run(key, *args, init_params=start, extra_fields=fields)
    got = mcmc.get_samples(group_by_chain=True)
    draws = np.asarray(got["theta"] if data is not None else got, dtype=np.float32).reshape(chains, samples, -1)
    t2 = time.perf_counter()
    ex = {name: np.asarray(v).reshape(chains, samples) for name, v in mcmc.get_extra_fields(group_by_chain=True).items()}
    num_steps = ex["num_steps"].astype(np.int64)
    return SamplerResult(samples=draws, grad_evals=int(warm_steps + num_steps.sum() + chains),
                         warmup_s=t1 - t0, sampling_s=t2 - t1, accept_rate=float(ex["accept_prob"].mean()),
                         divergences=int(ex["diverging"].sum()), step_size=float(ex["adapt_state.step_size"][:, -1].mean()),
                         num_steps=num_steps)


@dataclass(frozen=True)
class NumPyroHMCParams(HMCParams):
    """HMC settings (see `MCMCParams`) plus NumPyro's chain_method."""

    chain_method: str = "sequential"


@dataclass(frozen=True)
class NumPyroNUTSParams(NUTSParams):
    """NUTS settings (see `MCMCParams`) plus NumPyro's chain_method."""

    chain_method: str = "sequential"


@dataclass(frozen=True)
class WarmNUTSParams(NUTSParams):
    """Warm-started NUTS: chains start at MAPs, the Laplace covariance at the best MAP is the dense
    inverse mass matrix (not adapted), only the step size adapts during a short warm-up."""

    init: str = "map"
    warmup: int = 50  # NumPyro's windowed step-size adaptation is unreliable below ~50 steps
    chain_method: str = "sequential"

    def validate(self) -> None:
        super().validate()
        if self.init != "map":
            raise ValueError("the warm-started sampler starts at MAPs: init must be 'map'")


class _NumPyroMethod(SampledLatentMethod):
    """Shared fit of the NumPyro samplers: the JAX twin of the posterior, sampled by NumPyro."""

    requires = ("numpyro", "jax")
    kernel = ""

    def kernel_options(self, posterior, init) -> tuple[dict, int]:
        """(extra keyword arguments of `run_numpyro`, gradient evaluations spent preparing them)."""
        p = self.params
        return ({"max_tree_depth": p.max_tree_depth} if self.kernel == "nuts"
                else {"trajectory_length": p.trajectory_length}), 0

    def sample(self, posterior, init, seed):
        from shapeuq.methods.deepsdf.posterior import jax_potential_of_data

        p = self.params
        enable_compilation_cache()
        fn, data = jax_potential_of_data(posterior.atlas, posterior.observation, zeta2=p.zeta2, prior=p.prior,
                                         sigma=p.sigma, likelihood=p.likelihood, infer_noise=p.infer_noise)
        options, evals = self.kernel_options(posterior, init)
        result = run_numpyro(fn, init, kernel=self.kernel, warmup=p.warmup, samples=p.samples, seed=seed,
                             step_size=p.step_size, target_accept=p.target_accept, chain_method=p.chain_method,
                             data=data, **options)
        result.grad_evals += evals
        return result


@method("hmc-numpyro")
class HMCNumPyro(_NumPyroMethod):
    """HMC on NumPyro over the DeepSDF latent (needs the atlas; no normals); same settings and
    outputs as `hmc-pyro`. Cost: chains x (warm-up + samples) x trajectory_length / step size
    gradient evaluations, compiled by XLA (the first call also compiles)."""

    Params = NumPyroHMCParams
    kernel = "hmc"


@method("nuts-numpyro")
class NUTSNumPyro(_NumPyroMethod):
    """NUTS (multinomial) on NumPyro over the DeepSDF latent (needs the atlas; no normals); same
    settings and outputs as `nuts-pyro`. Cost: chains x (warm-up + samples) x 2^tree depth
    gradient evaluations, compiled by XLA."""

    Params = NumPyroNUTSParams
    kernel = "nuts"


@method("nuts-numpyro-warm")
class WarmNUTSNumPyro(_NumPyroMethod):
    """NUTS on NumPyro warm-started at MAPs with the Laplace covariance of the best MAP as dense
    inverse mass matrix and a short step-size-only warm-up (beyond the paper). Needs the atlas.
    Cost: the MAPs (chains x map_steps), one Hessian, then NUTS as `nuts-numpyro`."""

    Params = WarmNUTSParams
    kernel = "nuts"

    def kernel_options(self, posterior, init):
        import torch

        from shapeuq.methods.laplace import laplace_components

        p = self.params
        theta = torch.as_tensor(init)
        with torch.no_grad():
            values = posterior.potential_noise(theta) if p.infer_noise else posterior.potential(theta)
        best = int(torch.argmin(values))
        cov = laplace_components(posterior, init[[best]], infer_noise=p.infer_noise).covariances[0]
        # the Hessian counts as P gradient evaluations, the MAP potentials as one per chain
        return {"max_tree_depth": p.max_tree_depth, "inverse_mass_matrix": cov,
                "adapt_mass_matrix": False}, init.shape[1] + len(init)
