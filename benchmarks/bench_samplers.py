"""Sampler cost on one machine, in one process: Pyro vs NumPyro NUTS vs warm-started NUTS, and Table I.

1. Time of one potential + gradient at K = 200 and 1000 (torch, JAX) next to the FLOP bound:
   2 x forward FLOPs (forward + backward to the inputs) / best float32 matmul rate of this run.
2. For the same posterior (K LV points of an atlas heart): bulk ESS (mean, min), ESS per second and
   per gradient evaluation of nuts-pyro, nuts-numpyro and nuts-numpyro-warm.
3. NumPyro chain_method: sequential vs vectorized vs parallel (XLA host devices), same chains.
4. The paper's Table I rows: one chain, 50 warm-up, 50/100/500 samples, HMC and NUTS on both
   engines, plus Laplace: mean ESS, runtime, function evaluations.

Everything but section 3 runs on one pinned core (as a harness worker): the process restricts its
affinity to one core before jax and torch start, because XLA sizes its thread pool by the affinity
mask and ignores the thread-count flags. Section 3 runs in a child process with every core.
Results go to leaderboard/perf.md.

    .venv/bin/python benchmarks/bench_samplers.py [--atlas default] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

CHAIN_METHODS_ONLY = "--chain-methods-json" in sys.argv
if CHAIN_METHODS_ONLY:  # section 3: one XLA host device per chain, every core of this machine
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
elif hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_atlas import best_matmul_rate, median_time  # noqa: E402
from shapeuq.benchmarks.bench_args import cpu_name  # noqa: E402
from shapeuq.core.digest import code_digest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def lv_observation(atlas, k: int, seed: int = 0):
    """K noise-free points on the LV endo/epicardium (mesh vertices) of the cohort's first test heart."""
    from shapeuq.core.types import Observation
    from shapeuq.datasets.cohort import get_shape, shape_ids

    rng = np.random.default_rng(seed)
    shape = get_shape(shape_ids("test")[0])
    pts, surf = [], []
    for s, n in ((0, k // 2), (1, k - k // 2)):
        verts = shape.vertices[s]
        pts.append(verts[rng.choice(len(verts), n, replace=len(verts) < n)])
        surf.append(np.full(n, s))
    return Observation(points=np.concatenate(pts), surface=np.concatenate(surf), sdf=np.zeros(k), seed=seed)


def ess_bulk(draws: np.ndarray) -> np.ndarray:
    import arviz as az

    return az.ess(az.convert_to_dataset({"z": draws}), method="bulk")["z"].values


PRIOR = {"prior": "data"}


def run_method(name: str, atlas, obs, seed: int = 0, **params):
    from shapeuq.core.registry import METHODS
    from shapeuq.core.types import Context

    cls = METHODS.get(name)
    t0 = time.perf_counter()
    rec = cls(cls.make_params({**PRIOR, **params})).run(obs, Context(seed=seed, atlas=atlas))
    wall = time.perf_counter() - t0
    ess = ess_bulk(rec.artifacts["latent_samples"])
    d = rec.diagnostics
    return {"method": name, "wall_s": wall, "ess_mean": float(ess.mean()), "ess_min": float(ess.min()),
            "grad_evals": int(d["grad_evals"]), "sampling_s": float(d.get("sampling_s", float("nan"))),
            "accept": d.get("accept_rate", float("nan")), "depth": d.get("tree_depth_mean", float("nan")),
            "step": d.get("step_size", float("nan")), "div": d.get("divergences", 0),
            "num_steps_mean": float(d.get("num_steps_mean", float("nan")))}


def gradient_costs(atlas, ks, repeats):
    import jax
    import torch

    from shapeuq.methods.deepsdf.posterior import TorchPosterior, jax_potential

    rate = {"torch": best_matmul_rate("torch", atlas.net.arch.hidden, repeats),
            "jax": best_matmul_rate("jax", atlas.net.arch.hidden, repeats)}
    # a large float32 matmul under JAX, the machine's best rate in this process
    big = jax.numpy.ones((1024, 1024), jax.numpy.float32)
    mm = jax.jit(lambda a: a @ a)
    rate["jax_1024"] = 2 * 1024**3 / median_time(lambda: mm(big).block_until_ready(), max(3, repeats // 5))
    best = max(rate.values())
    rows = []
    for k in ks:
        obs = lv_observation(atlas, k)
        post = TorchPosterior(atlas, obs)
        z = torch.as_tensor(atlas.training_latents[1])
        t_torch = median_time(lambda: post.potential_and_grad(z), repeats)
        vg = jax.jit(jax.value_and_grad(jax_potential(atlas, obs)))
        zj = jax.numpy.asarray(atlas.training_latents[1])
        t_jax = median_time(lambda: jax.block_until_ready(vg(zj)), repeats)
        flops = 2 * k * atlas.net.flops_per_point()
        rows.append((k, flops, t_torch, t_jax, flops / best))
    return rate, rows


def chain_methods(atlas, warm: int, draws: int) -> list[dict]:
    """Section 3 (run in a child with every core): 4 NumPyro chains by each chain_method, K = 200."""
    obs = lv_observation(atlas, 200)
    rows = []
    for cm in ("sequential", "vectorized", "parallel"):
        r = run_method("nuts-numpyro", atlas, obs, chains=4, warmup=warm, samples=draws // 2, chain_method=cm)
        rows.append({"chain_method": cm, **r})
        print(rows[-1], file=sys.stderr)
    return rows


def ms_per_grad(r: dict, chains: int, draws: int) -> float:
    """Sampling wall time per leapfrog gradient (no warm-up, no compile)."""
    return 1e3 * r["sampling_s"] / (r["num_steps_mean"] * chains * draws)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--atlas", default="default")
    p.add_argument("--quick", action="store_true", help="fewer draws (a smoke run of the script)")
    p.add_argument("--prior", default="data", choices=("paper", "data"),
                   help="latent prior of the benchmarked posterior (the paper's sigma makes it nearly flat)")
    p.add_argument("--out", default=str(ROOT / "leaderboard" / "perf.md"))
    p.add_argument("--chain-methods-json", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    import shapeuq.methods.laplace  # noqa: F401  (registers the methods)
    import shapeuq.methods.mcmc_numpyro  # noqa: F401
    import shapeuq.methods.mcmc_pyro  # noqa: F401
    from shapeuq.core.types import MethodUnavailable
    from shapeuq.methods.deepsdf.atlas import load_atlas

    try:
        atlas = load_atlas(a.atlas)
    except MethodUnavailable as exc:
        print(f"atlas {a.atlas!r} not available ({exc}); using 'tiny'", file=sys.stderr)
        atlas = load_atlas("tiny")
    PRIOR["prior"] = a.prior
    import tempfile

    from shapeuq.methods.mcmc_numpyro import enable_compilation_cache

    # a fresh compilation cache: every NumPyro configuration below pays its compile once (cold), as
    # the first cell of a suite does; later fits of the same size reuse it (see mcmc_numpyro)
    enable_compilation_cache(tempfile.mkdtemp(prefix="shapeuq-bench-jax-"))
    chains, warm, draws = (2, 50, 50) if a.quick else (2, 100, 300)
    if a.chain_methods_json:
        print(json.dumps(chain_methods(atlas, warm, draws)))
        return 0
    # the child starts now, before this process loads the core: its timings are taken alone
    child = subprocess.run([sys.executable, __file__, "--chain-methods-json", "--atlas", atlas.name, "--prior", a.prior]
                           + (["--quick"] if a.quick else []), capture_output=True, text=True, check=True)
    cm_rows = json.loads(child.stdout.strip().splitlines()[-1])
    lines = [f"# Sampler performance ({atlas!r}, one pinned core, one process)", "",
             f"Generated by `benchmarks/bench_samplers.py` on {time.strftime('%Y-%m-%d %H:%M')}, host load "
             f"average {os.getloadavg()[0]:.1f} before the run's own work, CPU: {cpu_name()}. Posterior: eq. (11) with "
             f"zeta^2 = 1 mm^2, the paper's 'mean' likelihood and the {a.prior!r} prior, K LV points of the first test heart. "
             f"Written by code sha256 {code_digest(ROOT, ('benchmarks/bench_samplers.py',))[:12]} "
             "(benchmarks/bench_samplers.py).", ""]

    rate, grads = gradient_costs(atlas, (200, 1000), 5 if a.quick else 20)
    best = max(rate.values())
    lines += ["## One potential + gradient evaluation", "",
              f"Best float32 matmul rate in this run (one core): torch {rate['torch'] / 1e9:.1f}, JAX {rate['jax'] / 1e9:.1f}, "
              f"JAX 1024^2 {rate['jax_1024'] / 1e9:.1f} GFLOP/s. FLOPs = 2 x forward (forward + backward to the inputs); "
              f"the FLOP bound is FLOPs / {best / 1e9:.1f} GFLOP/s.", "",
              "| K | MFLOP | torch [ms] | JAX [ms] | FLOP bound [ms] | torch / bound | JAX / bound |", "|---|---|---|---|---|---|---|"]
    bound_ms = {}
    for k, fl, tt, tj, tb in grads:
        bound_ms[k] = tb * 1e3
        lines.append(f"| {k} | {fl / 1e6:.1f} | {tt * 1e3:.3f} | {tj * 1e3:.3f} | {tb * 1e3:.3f} | {tt / tb:.2f} | {tj / tb:.2f} |")
    lines += ["", "JAX gradient / FLOP bound at K = 1000: "
              f"{grads[-1][3] / grads[-1][4]:.2f}x (target: within 1.5x).", ""]
    print("\n".join(lines), file=sys.stderr)

    lines += [f"## NUTS on the same posterior ({chains} chains one after the other, {warm} warm-up, {draws} samples)", "",
              "ESS = bulk ESS over latent dimensions (ArviZ), summed over chains; wall = fit time incl. warm-up, MAPs and "
              "JIT compile. Chains run one after another on the pinned core (NumPyro chain_method='sequential'), so "
              "ESS/s is also the per-chain rate. ms/grad = sampling time per leapfrog gradient.", "",
              "| K | method | ESS mean | ESS min | grad evals | wall [s] | sampling [s] | ms/grad | ESS/s | ESS/s (sampling) "
              "| ESS/1000 grads | accept | depth | div |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    summary = []
    for k in (200, 1000):
        obs = lv_observation(atlas, k)
        res = {}
        for name in ("nuts-pyro", "nuts-numpyro", "nuts-numpyro-warm"):
            extra = {} if name == "nuts-pyro" else {"chain_method": "sequential"}
            r = run_method(name, atlas, obs, chains=chains, warmup=warm if name != "nuts-numpyro-warm" else 50,
                           samples=draws, **extra)
            r["ms_per_grad"] = ms_per_grad(r, chains, draws)
            res[name] = r
            lines.append(f"| {k} | {name} | {r['ess_mean']:.0f} | {r['ess_min']:.0f} | {r['grad_evals']} | "
                         f"{r['wall_s']:.1f} | {r['sampling_s']:.1f} | {r['ms_per_grad']:.2f} | {r['ess_mean'] / r['wall_s']:.2f} | "
                         f"{r['ess_mean'] / r['sampling_s']:.2f} | {1e3 * r['ess_mean'] / r['grad_evals']:.2f} | "
                         f"{r['accept']:.2f} | {r['depth']:.1f} | {r['div']} |")
            print(lines[-1], file=sys.stderr)
        py, npy = res["nuts-pyro"], res["nuts-numpyro"]
        summary.append(
            f"- K = {k}: NumPyro / Pyro NUTS ESS per second per chain {(npy['ess_mean'] / npy['wall_s']) / (py['ess_mean'] / py['wall_s']):.1f}x "
            f"(wall), {(npy['ess_mean'] / npy['sampling_s']) / (py['ess_mean'] / py['sampling_s']):.1f}x (sampling only); "
            f"time per gradient {py['ms_per_grad'] / npy['ms_per_grad']:.1f}x. At equal ESS per gradient no engine can beat "
            f"Pyro by more than Pyro's time per gradient over the FLOP bound: {py['ms_per_grad'] / bound_ms[k]:.1f}x here.")
    lines += ["", *summary, "- Targets: 2x at K = 200, 10x at K = 1000.", ""]

    lines += ["## NumPyro chain_method (4 chains, K = 200, every core of the machine)", "",
              "| chain_method | wall [s] | sampling [s] | ESS mean | ESS/s |", "|---|---|---|---|---|"]
    for r in cm_rows:
        lines.append(f"| {r['chain_method']} | {r['wall_s']:.1f} | {r['sampling_s']:.1f} | {r['ess_mean']:.0f} | "
                     f"{r['ess_mean'] / r['wall_s']:.2f} |")

    obs = lv_observation(atlas, 200)
    lines += ["", "## Table I rows (one chain, 50 warm-up, K = 200 LV points)", "",
              "| method | samples | mean ESS | runtime [s] | function evals |", "|---|---|---|---|---|"]
    for n in ((50,) if a.quick else (50, 100, 500)):
        for name in ("hmc-pyro", "hmc-numpyro", "nuts-pyro", "nuts-numpyro"):
            r = run_method(name, atlas, obs, chains=1, warmup=50, samples=n)
            lines.append(f"| {name} | {n} | {r['ess_mean']:.1f} | {r['wall_s']:.1f} | {r['grad_evals']} |")
            print(lines[-1], file=sys.stderr)
    r = run_method("laplace", atlas, obs, n_maps=20, samples=500)
    lines.append(f"| laplace (20 MAPs) | 500 | {r['ess_mean']:.1f} | {r['wall_s']:.1f} | {r['grad_evals']} |")
    lines += ["", "The paper (GPU): Laplace 164 s, 20000 evals; HMC 50/100/500 -> ESS 59.9/252.6/312.5, 48/62/347 s, "
              "8149/14249/63049 evals; NUTS -> 36.2/62.9/303.1, 47/57/191 s, 5625/7591/24055 evals.", ""]
    Path(a.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
