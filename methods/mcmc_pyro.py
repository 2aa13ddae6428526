"""HMC and NUTS on Pyro (the paper's engine), sampling the latent posterior (11).

Chains run one after another in this process (one thread, as the harness pins it); every call of
the potential (each is one forward + one gradient evaluation) is counted, warm-up included.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from shapeuq.core.registry import method
from shapeuq.methods.mcmc_common import HMCParams, NUTSParams, SamplerResult, SampledLatentMethod


def run_pyro(potential: Callable, init: np.ndarray, kernel: str = "nuts", warmup: int = 100,
             samples: int = 100, seed: int = 0, step_size: float = 1.0, target_accept: float = 0.8,
             max_tree_depth: int = 10, trajectory_length: float = np.pi / 2) -> SamplerResult:
    """Run `len(init)` chains of Pyro HMC/NUTS on `potential(theta (P,) float32 tensor) -> scalar`.

    Settings are the paper's: dual-averaging step size from `step_size`, diagonal mass matrix by
    Welford during warm-up, target acceptance `target_accept`, multinomial NUTS.
    """
    import pyro
    import torch
    from pyro.infer.mcmc import HMC, MCMC, NUTS

    if kernel not in ("hmc", "nuts"):
        raise ValueError(f"kernel must be 'hmc' or 'nuts', got {kernel!r}")
    init = np.asarray(init, dtype=np.float32)
    counter = {"n": 0}

    def potential_fn(params):
        counter["n"] += 1
        return potential(params["theta"])

    draws, steps, divergent = [], [], np.zeros((len(init), samples), dtype=bool)
    accept, step_sizes = [], []
    warmup_s = sampling_s = 0.0
    for chain, theta0 in enumerate(init):
        pyro.set_rng_seed(int(np.random.SeedSequence([seed, chain]).generate_state(1)[0]))
        common = dict(potential_fn=potential_fn, step_size=step_size, adapt_step_size=True,
                      adapt_mass_matrix=True, full_mass=False, target_accept_prob=target_accept)
        k = (NUTS(max_tree_depth=max_tree_depth, use_multinomial_sampling=True, **common) if kernel == "nuts"
             else HMC(trajectory_length=trajectory_length, **common))
        marks: dict[str, float] = {}
        per_iter: list[int] = []
        last = {"n": counter["n"]}

        def hook(kern, _samples, stage, _i, marks=marks, per_iter=per_iter, last=last):
            # the kernel's statistics are reset by its cleanup() after the run: read them here
            if stage == "Warmup":
                marks["warm_end"] = time.perf_counter()
            else:
                per_iter.append(counter["n"] - last["n"])
                marks["accept"] = float(kern._mean_accept_prob)
                marks["divergent"] = [i for i in kern._divergences if 0 <= i < samples]
                marks["step_size"] = float(kern.step_size)
            last["n"] = counter["n"]

        mcmc = MCMC(k, num_samples=samples, warmup_steps=warmup,
                    initial_params={"theta": torch.as_tensor(theta0)}, hook_fn=hook, disable_progbar=True)
        t0 = time.perf_counter()
        mcmc.run()
        t1 = time.perf_counter()
        t_warm = marks.get("warm_end", t0)
        warmup_s += t_warm - t0
        sampling_s += t1 - t_warm
        draws.append(mcmc.get_samples()["theta"].detach().numpy().astype(np.float32))
        steps.append(per_iter)
        accept.append(marks["accept"])
        divergent[chain, marks["divergent"]] = True
        step_sizes.append(marks["step_size"])
    return SamplerResult(samples=np.stack(draws), grad_evals=counter["n"], warmup_s=warmup_s,
                         sampling_s=sampling_s, accept_rate=float(np.mean(accept)), divergences=int(divergent.sum()),
                         step_size=float(np.mean(step_sizes)), num_steps=np.asarray(steps, dtype=np.int64),
                         divergent=divergent, max_tree_depth=max_tree_depth if kernel == "nuts" else None)


class _PyroMethod(SampledLatentMethod):
    """Shared fit of the Pyro samplers: build the torch posterior, sample, wrap the draws."""

    requires = ("pyro", "torch")
    kernel = ""

    def sample(self, posterior, init, seed):
        p = self.params
        extra = ({"max_tree_depth": p.max_tree_depth} if self.kernel == "nuts"
                 else {"trajectory_length": p.trajectory_length})
        fn = posterior.potential_noise if p.infer_noise else posterior.potential
        return run_pyro(fn, init, kernel=self.kernel, warmup=p.warmup, samples=p.samples, seed=seed,
                        step_size=p.step_size, target_accept=p.target_accept, **extra)


@method("hmc-pyro")
class HMCPyro(_PyroMethod):
    """HMC on Pyro over the DeepSDF latent (needs the atlas; no normals). Returns posterior draws
    (chains, samples, D), their predictive SDF on all four surfaces and the MMSE mesh.
    Cost: chains x (warm-up + samples) x trajectory_length / step size gradient evaluations."""

    Params = HMCParams
    kernel = "hmc"


@method("nuts-pyro")
class NUTSPyro(_PyroMethod):
    """NUTS (multinomial) on Pyro over the DeepSDF latent (needs the atlas; no normals). Returns
    posterior draws, their predictive SDF on all four surfaces and the MMSE mesh.
    Cost: chains x (warm-up + samples) x 2^tree depth gradient evaluations."""

    Params = NUTSParams
    kernel = "nuts"
