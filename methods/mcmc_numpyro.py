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
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from shapeuq.core.params import param
from shapeuq.core.registry import method
from shapeuq.methods.mcmc_common import HMCParams, NUTSParams, SampledLatentMethod, SamplerResult

CHAIN_METHODS = ("sequential", "vectorized", "parallel")


COMPILATION_CACHE_BYTES = 2 << 30


def enable_compilation_cache(path: str | None = None) -> None:
    """Keep XLA's compiled samplers on disk (`$SHAPEUQ_CACHE/jax`, or `path`, which also replaces a
    cache set before): a later fit with an observation of the same size, settings and atlas, in
    any process, skips the compile (seconds per fit).

    The size limit bounds the cache on disk (JAX evicts least recently used entries past it) and makes
    JAX hold a file lock while it reads or writes an entry (without a limit it does neither).

    The two NumPyro workers that died with SIGSEGV in a `make bench` run were not reading a bad cache
    entry: they ran out of memory mappings. Measured in one process running NumPyro fits one after
    another (as a persistent worker does): every fit added about 1,800 mappings (/proc/self/maps
    lines) that were never released, 3.5k after the first fit and 63k after 34; at about the 36th,
    near the kernel's vm.max_map_count (65,530), XLA failed with "LLVM compilation error: Cannot
    allocate memory" and its error path segfaulted. The growth came from NumPyro's MCMC, which
    compiled its sampling loop anew on every run and kept every compiled program; `run_numpyro` runs
    its own programs (0 mappings per refit, `benchmarks/repro_worker_maps.py`), and the runner
    replaces a worker past half the limit (`runners.worker.recycle_limit`).
    """
    import jax

    from shapeuq.datasets.cohort import cache_dir

    if path is not None or jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", str(path or cache_dir() / "jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        jax.config.update("jax_compilation_cache_max_size", COMPILATION_CACHE_BYTES)


SAMPLER_CACHE_SIZE = 8  # compiled samplers a process keeps for reuse (see `run_numpyro`)
_SAMPLERS: OrderedDict[tuple, Any] = OrderedDict()


def run_numpyro(potential: Callable, init: np.ndarray, kernel: str = "nuts", warmup: int = 100,
                samples: int = 100, seed: int = 0, step_size: float = 1.0, target_accept: float = 0.8,
                max_tree_depth: int = 10, trajectory_length: float = np.pi / 2,
                chain_method: str = "sequential", inverse_mass_matrix: np.ndarray | None = None,
                adapt_mass_matrix: bool = True, data: tuple | None = None,
                reuse: tuple | None = None) -> SamplerResult:
    """Run `len(init)` chains of NumPyro HMC/NUTS on a pure JAX `potential(theta (P,)) -> scalar`,
    or on `potential(theta, data)` when `data` is given (then the data are arguments of the compiled
    sampler, not constants: one compile per data size; see `_chain_programs`).

    Defaults are the paper's settings (diagonal Welford mass matrix). A given dense
    `inverse_mass_matrix` (P, P) with `adapt_mass_matrix=False` is the warm-started variant.

    `reuse`: a hashable key that determines `potential` up to `data` (e.g. atlas, likelihood settings
    and the number of points). Then the compiled programs of an earlier call with the same key,
    settings and data shapes run again (the last SAMPLER_CACHE_SIZE are kept) instead of new ones
    being traced and compiled (or loaded from the disk cache): a refit skips that work. Only with
    `data` and without a given `inverse_mass_matrix` (a compile-time constant of the kernel,
    different for every warm-started fit).
    """
    import jax
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist
    from numpyro.infer import HMC, NUTS

    if kernel not in ("hmc", "nuts"):
        raise ValueError(f"kernel must be 'hmc' or 'nuts', got {kernel!r}")
    if chain_method not in CHAIN_METHODS:
        raise ValueError(f"chain_method must be one of {CHAIN_METHODS}, got {chain_method!r}")
    init = np.asarray(init, dtype=np.float32)
    chains, dim = init.shape
    args: tuple = () if data is None else tuple(data)
    cache_key = None
    if reuse is not None and data is not None and inverse_mass_matrix is None:
        cache_key = (reuse, kernel, warmup, samples, chains, chain_method, float(step_size), float(target_accept),
                     int(max_tree_depth), float(trajectory_length), bool(adapt_mass_matrix), dim,
                     tuple((np.shape(a), str(np.asarray(a).dtype)) for a in args))
    programs = _SAMPLERS.get(cache_key) if cache_key is not None else None
    if programs is not None:
        _SAMPLERS.move_to_end(cache_key)
    else:
        if data is None:
            common: dict = dict(potential_fn=potential)
        else:
            def model(*data):
                theta = numpyro.sample("theta", dist.ImproperUniform(dist.constraints.real_vector, (), event_shape=(dim,)))
                numpyro.factor("posterior", -potential(theta, data))

            common = dict(model=model)
        common.update(step_size=step_size, adapt_step_size=True, adapt_mass_matrix=adapt_mass_matrix,
                      target_accept_prob=target_accept)
        if inverse_mass_matrix is not None:
            common.update(inverse_mass_matrix=jnp.asarray(inverse_mass_matrix, dtype=jnp.float32),
                          dense_mass=np.ndim(inverse_mass_matrix) == 2)
        k = (NUTS(max_tree_depth=max_tree_depth, **common) if kernel == "nuts"
             else HMC(trajectory_length=trajectory_length, **common))
        programs = _chain_programs(k, warmup, samples, chains, chain_method)
        if cache_key is not None:
            _SAMPLERS[cache_key] = programs
            while len(_SAMPLERS) > SAMPLER_CACHE_SIZE:
                _SAMPLERS.popitem(last=False)
    warm_fn, sample_fn, batched = programs
    start = jnp.asarray(init)
    if data is not None:
        start = {"theta": start}
    keys = jax.random.split(jax.random.PRNGKey(seed), chains)
    t0 = time.perf_counter()
    if batched:  # vectorized or parallel: one call runs every chain
        state, warm_steps = jax.block_until_ready(warm_fn(keys, start, args))
        t1 = time.perf_counter()
        _, ex = jax.block_until_ready(sample_fn(state, args))
        ex = {name: np.asarray(v) for name, v in ex.items()}
    else:  # sequential: the same compiled programs, one chain after another
        states, steps = [], []
        for c in range(chains):
            state, n = warm_fn(keys[c], jax.tree.map(lambda x: x[c], start), args)
            states.append(state)
            steps.append(n)
        warm_steps = jax.block_until_ready(jnp.stack(steps))
        t1 = time.perf_counter()
        runs = [jax.block_until_ready(sample_fn(state, args)[1]) for state in states]
        ex = {name: np.stack([np.asarray(r[name]) for r in runs]) for name in runs[0]}
    t2 = time.perf_counter()
    draws = ex.pop("theta").astype(np.float32).reshape(chains, samples, -1)
    num_steps = ex["num_steps"].astype(np.int64).reshape(chains, samples)
    return SamplerResult(samples=draws, grad_evals=int(np.sum(np.asarray(warm_steps)) + num_steps.sum() + chains),
                         warmup_s=t1 - t0, sampling_s=t2 - t1, accept_rate=float(ex["accept_prob"].mean()),
                         divergences=int(ex["diverging"].sum()), step_size=float(ex["step_size"][:, -1].mean()),
                         num_steps=num_steps)


def _chain_programs(kernel: Any, warmup: int, samples: int, chains: int, chain_method: str) -> tuple:
    """(warm(key, init, args) -> (state, warm-up leapfrog steps), sample(state, args) -> (state, fields),
    batched): one chain's warm-up and sampling as two jitted NumPyro kernel loops.

    Built here rather than by `numpyro.infer.MCMC`, whose `run` wraps its loop in a new jitted
    function on every call, so every fit traced and compiled (or loaded from the disk cache) its
    programs again (four with 2 chains) and kept them alive: 1,630 memory mappings per fit, measured
    by benchmarks/repro_worker_maps.py. These compile once per kernel and data shapes and are freed
    with their last reference (measured: 0 mappings per fit when reused, and also for the
    warm-started sampler, which builds new ones every fit).
    Warm-up adapts step size and mass matrix as MCMC's does (the kernel adapts while its iteration
    counter is below `warmup`). "vectorized" vmaps the chain, "parallel" pmaps it when there are
    enough XLA devices (else it runs sequentially, as NumPyro does).
    """
    import jax
    from jax import lax

    def step(state, args):
        return kernel.sample(state, args, {})

    def warm(key, init, args):
        state = kernel.init(key, warmup, init, model_args=args, model_kwargs={})

        def body(state, _):
            state = step(state, args)
            return state, state.num_steps

        state, steps = lax.scan(body, state, None, length=warmup)
        return state, steps.sum()

    def sample(state, args):
        def body(state, _):
            state = step(state, args)
            z = state.z["theta"] if isinstance(state.z, dict) else state.z
            return state, {"theta": z, "num_steps": state.num_steps, "accept_prob": state.accept_prob,
                           "diverging": state.diverging, "step_size": state.adapt_state.step_size}

        return lax.scan(body, state, None, length=samples)

    if chain_method == "vectorized" and chains > 1:
        return jax.jit(jax.vmap(warm, (0, 0, None))), jax.jit(jax.vmap(sample, (0, None))), True
    if chain_method == "parallel" and chains > 1 and jax.local_device_count() >= chains:
        return jax.pmap(warm, in_axes=(0, 0, None)), jax.pmap(sample, in_axes=(0, None)), True
    return jax.jit(warm), jax.jit(sample), False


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
        # what fixes `fn` apart from the observation's values (see jax_potential_of_data)
        reuse = (posterior.atlas, p.zeta2, p.prior, p.sigma, p.likelihood, p.infer_noise, len(posterior.observation))
        result = run_numpyro(fn, init, kernel=self.kernel, warmup=p.warmup, samples=p.samples, seed=seed,
                             step_size=p.step_size, target_accept=p.target_accept, chain_method=p.chain_method,
                             data=data, reuse=reuse, **options)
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
