"""NumPyro HMC/NUTS as an engine, in three layers (as BlackJAX separates them):

- `Kernel` and `build_kernel`: what one transition is (HMC or NUTS, step size and its adaptation,
  mass matrix) and the NumPyro kernel it builds;
- `Schedule` and `run_numpyro`, the top-level API: run chains of a kernel from given starts;
- the internals: compiled warm-up and sampling programs (`_chain_programs`), kept for reuse
  (`_programs`), and running them chain by chain or batched (`_run_programs`).

`chain_method` is NumPyro's: "sequential" (one chain after another), "vectorized" (all chains in one
vmapped program, batched matrix products) or "parallel" (one XLA host device per chain; needs
XLA_FLAGS=--xla_force_host_platform_device_count=N before jax is imported, else NumPyro falls back
to sequential). `benchmarks/bench_samplers.py` measures them: "sequential" is the default, because
vmapped NUTS chains advance in lockstep (every iteration costs the deepest tree of any chain).

Gradient evaluations are the leapfrog steps of warm-up and sampling (NumPyro's `num_steps`) plus
one initial evaluation per chain; the few evaluations of NumPyro's step-size search at the start
of each adaptation window are not exposed by NumPyro and not counted.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from shapeuq.methods.mcmc_common import SamplerResult

CHAIN_METHODS = ("sequential", "vectorized", "parallel")
KERNELS = ("hmc", "nuts")
COMPILATION_CACHE_BYTES = 2 << 30
SAMPLER_CACHE_SIZE = 8  # compiled samplers a process keeps for reuse (see `run_numpyro`)
_SAMPLERS: OrderedDict[tuple, Any] = OrderedDict()


def enable_compilation_cache(path: str | None = None) -> None:
    """Keep XLA's compiled samplers on disk (`$SHAPEUQ_CACHE/jax`, or `path`, which also replaces a
    cache set before): a later fit with an observation of the same size, settings and atlas, in
    any process, skips the compile (seconds per fit).

    The size limit bounds the cache on disk (JAX evicts least recently used entries past it) and makes
    JAX hold a file lock while it reads or writes an entry (without a limit it does neither).
    """
    import jax

    from shapeuq.datasets.cohort import cache_dir

    if path is not None or jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", str(path or cache_dir() / "jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        jax.config.update("jax_compilation_cache_max_size", COMPILATION_CACHE_BYTES)


@dataclass(frozen=True)
class Kernel:
    """One HMC/NUTS transition and its warm-up adaptation.

    Defaults are the paper's: initial step 1 adapted by dual averaging to `target_accept`, a
    diagonal mass matrix adapted by Welford in warm-up. `dense_mass` adapts a dense one instead.
    A given `inverse_mass_matrix` ((P,) diagonal or (P, P) dense) is the starting metric; with
    `adapt_mass_matrix=False` it stays fixed (the warm-started sampler).
    """

    name: str = "nuts"
    step_size: float = 1.0
    target_accept: float = 0.8
    max_tree_depth: int = 10  # NUTS only
    trajectory_length: float = math.pi / 2  # HMC only
    adapt_mass_matrix: bool = True
    dense_mass: bool = False
    inverse_mass_matrix: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        if self.name not in KERNELS:
            raise ValueError(f"kernel must be 'hmc' or 'nuts', got {self.name!r}")

    def settings(self) -> tuple:
        """The settings that fix the compiled program (all but a given inverse mass matrix)."""
        return (self.name, float(self.step_size), float(self.target_accept), int(self.max_tree_depth),
                float(self.trajectory_length), bool(self.adapt_mass_matrix), bool(self.dense_mass))


@dataclass(frozen=True)
class Schedule:
    """How long the chains run and how they share the machine (`CHAIN_METHODS`)."""

    warmup: int = 100
    samples: int = 100
    chain_method: str = "sequential"

    def __post_init__(self):
        if self.chain_method not in CHAIN_METHODS:
            raise ValueError(f"chain_method must be one of {CHAIN_METHODS}, got {self.chain_method!r}")


def build_kernel(kernel: Kernel, potential: Callable, dim: int, with_data: bool) -> Any:
    """The NumPyro kernel of `kernel` on `potential(theta)` or, `with_data`, `potential(theta, data)`
    (then wrapped in a model whose arguments are the data, so the data stay program arguments)."""
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist
    from numpyro.infer import HMC, NUTS

    if not with_data:
        common: dict = dict(potential_fn=potential)
    else:
        def model(*data):
            theta = numpyro.sample("theta", dist.ImproperUniform(dist.constraints.real_vector, (), event_shape=(dim,)))
            numpyro.factor("posterior", -potential(theta, data))

        common = dict(model=model)
    common.update(step_size=kernel.step_size, adapt_step_size=True, adapt_mass_matrix=kernel.adapt_mass_matrix,
                  target_accept_prob=kernel.target_accept)
    if kernel.inverse_mass_matrix is not None:
        common.update(inverse_mass_matrix=jnp.asarray(kernel.inverse_mass_matrix, dtype=jnp.float32),
                      dense_mass=np.ndim(kernel.inverse_mass_matrix) == 2)
    elif kernel.dense_mass:
        common.update(dense_mass=True)
    if kernel.name == "nuts":
        return NUTS(max_tree_depth=kernel.max_tree_depth, **common)
    return HMC(trajectory_length=kernel.trajectory_length, **common)


def run_numpyro(potential: Callable, init: np.ndarray, kernel: Kernel = Kernel(), schedule: Schedule = Schedule(),
                seed: int = 0, data: tuple | None = None, reuse: tuple | None = None) -> SamplerResult:
    """Run `len(init)` chains of `kernel` on a pure JAX `potential(theta (P,)) -> scalar`, or on
    `potential(theta, data)` when `data` is given (then the data are arguments of the compiled
    sampler, not constants: one compile per data size; see `_chain_programs`).

    `reuse`: a hashable key that determines `potential` up to `data` (e.g. atlas, likelihood settings
    and the number of points). Then the compiled programs of an earlier call with the same key,
    settings and data shapes run again (the last SAMPLER_CACHE_SIZE are kept) instead of new ones
    being traced and compiled (or loaded from the disk cache): a refit skips that work. Only with
    `data` and without a given inverse mass matrix (a compile-time constant of the kernel,
    different for every warm-started fit).
    """
    init = np.asarray(init, dtype=np.float32)
    args: tuple = () if data is None else tuple(data)
    programs = _programs(potential, init.shape, kernel, schedule, data is not None, args, reuse)
    return _run_programs(programs, init, schedule.samples, seed, args, data is not None,
                         kernel.max_tree_depth if kernel.name == "nuts" else None)


def _programs(potential: Callable, shape: tuple[int, int], kernel: Kernel, schedule: Schedule, with_data: bool,
              args: tuple, reuse: tuple | None) -> tuple:
    """The compiled programs of `_chain_programs`, from the reuse cache when `reuse` allows it."""
    chains, dim = shape
    cache_key = None
    if reuse is not None and with_data and kernel.inverse_mass_matrix is None:
        name, *settings = kernel.settings()
        cache_key = (reuse, name, schedule.warmup, schedule.samples, chains, schedule.chain_method, *settings, dim,
                     tuple((np.shape(a), str(np.asarray(a).dtype)) for a in args))
    programs = _SAMPLERS.get(cache_key) if cache_key is not None else None
    if programs is not None:
        _SAMPLERS.move_to_end(cache_key)
        return programs
    programs = _chain_programs(build_kernel(kernel, potential, dim, with_data), schedule.warmup, schedule.samples,
                               chains, schedule.chain_method)
    if cache_key is not None:
        _SAMPLERS[cache_key] = programs
        while len(_SAMPLERS) > SAMPLER_CACHE_SIZE:
            _SAMPLERS.popitem(last=False)
    return programs


def _run_programs(programs: tuple, init: np.ndarray, samples: int, seed: int, args: tuple, with_data: bool,
                  max_tree_depth: int | None) -> SamplerResult:
    """Warm up and sample every chain from `init` (chains, P) with the compiled `programs`."""
    import jax
    import jax.numpy as jnp

    chains = len(init)
    warm_fn, sample_fn, batched = programs
    start = jnp.asarray(init)
    if with_data:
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
                         num_steps=num_steps, divergent=ex["diverging"].astype(bool).reshape(chains, samples),
                         max_tree_depth=max_tree_depth)


def _chain_programs(kernel: Any, warmup: int, samples: int, chains: int, chain_method: str) -> tuple:
    """(warm(key, init, args) -> (state, warm-up leapfrog steps), sample(state, args) -> (state, fields),
    batched): one chain's warm-up and sampling as two jitted NumPyro kernel loops.

    Built here rather than by `numpyro.infer.MCMC`, whose `run` wraps its loop in a new jitted
    function on every call and keeps every compiled program alive: a long-lived worker then gains
    about 1,600 memory mappings per fit (`benchmarks/repro_worker_maps.py`) until XLA fails near
    vm.max_map_count. These compile once per kernel and data shapes and are freed with their last
    reference (0 mappings per fit when reused, and also for the warm-started sampler, which builds
    new ones every fit); the runner also replaces a worker past half the limit
    (`runners.worker.recycle_limit`).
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
