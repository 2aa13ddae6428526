"""Diagonal vs dense mass matrix on the sharp posteriors: ESS per gradient and per second.

For each of the first `--hearts` healthy test hearts (100 points on its four surfaces, as the
samplers experiment observes them; data prior) and each posterior, the ordinary likelihood
(likelihood="sum", zeta^2 = 1) and the noise model (zeta^2 sampled jointly, likelihood="sum"),
one run each of:

- `nuts-numpyro`: the paper's diagonal Welford metric, started at data-prior draws;
- `nuts-numpyro-dense`: a dense metric adapted during warm-up, started at MAPs;
- `nuts-numpyro-warm`: the Laplace covariance at the best MAP as a fixed dense metric.

Every row uses the same chains, warm-up and samples (`--warmup` replaces the rows' own defaults, so
the comparison is at equal iterations; the adapted dense metric needs windows well above P = 64-65
draws: at 150 warm-up steps its estimate is rank-deficient and every tree hits the depth cap). Per run: min and median bulk ESS and
min tail ESS over the latent dimensions (and zeta^2), max rank-normalised split R-hat, divergences,
tree-depth saturation, gradient evaluations and wall time; ESS per 1000 gradients and per second
use the min bulk ESS (the dimension that limits every estimate; ArviZ caps bulk ESS at
N log10 N, which the min rarely reaches). Each run on one pinned core, as a harness worker;
`--jobs J` runs J of them at a time, each on its own core (as `shapeuq run --jobs J` runs cells).

    .venv/bin/python benchmarks/bench_dense_metric.py [--atlas default] [--hearts 4] [--chains 4]
        [--warmup 300] [--samples 200] [--jobs 1] [--quick] [--write leaderboard/dense-metric.md]

With the defaults the adapted dense rows dominate the cost (about 100k gradients per 2 chains on the
default atlas under the ordinary likelihood, against 5k for the Laplace metric): expect an hour or
more on one quiet core.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
if CORES:
    os.sched_setaffinity(0, {CORES[0]})
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import numpy as np  # noqa: E402

from shapeuq.benchmarks.bench_args import atlas_parser, cpu_name  # noqa: E402
from shapeuq.core.digest import code_digest  # noqa: E402

POSTERIORS = {
    "ordinary likelihood": {"prior": "data", "likelihood": "sum"},
    "noise model": {"prior": "data", "likelihood": "sum", "infer_noise": True, "predictive": "observation"},
}
METHODS = ("nuts-numpyro", "nuts-numpyro-dense", "nuts-numpyro-warm")


def observation(shape_id: str, n: int, seed: int):
    """n points on the four surfaces of a cohort heart (the samplers experiment's scenario)."""
    from shapeuq.datasets.cohort import get_shape
    from shapeuq.datasets.scenarios import surface_points

    return surface_points(get_shape(shape_id), np.random.default_rng(seed), n=n)


def convergence(rec) -> dict[str, float]:
    """Min bulk/tail ESS, median bulk ESS and max R-hat over the sampled coordinates (z and zeta^2)."""
    import arviz as az

    draws = rec.artifacts["latent_samples"].astype(np.float64)
    if "zeta2_samples" in rec.artifacts:
        draws = np.concatenate([draws, np.log(rec.artifacts["zeta2_samples"].astype(np.float64))[..., None]], -1)
    data = az.convert_to_dataset({"x": draws})
    bulk = az.ess(data, method="bulk")["x"].values
    tail = az.ess(data, method="tail")["x"].values
    rhat = az.rhat(data, method="rank")["x"].values
    return {"ess_bulk_min": float(bulk.min()), "ess_bulk_median": float(np.median(bulk)),
            "ess_tail_min": float(tail.min()), "rhat_max": float(rhat.max())}


ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "leaderboard" / "dense-metric.md"
_ATLASES: dict = {}


def _row(key: tuple, r: dict) -> str:
    posterior, name, heart, _ = key
    return (f"| {posterior} | {name} | {heart} | {r['ess_bulk_min']:.0f} | {r['ess_bulk_median']:.0f} | "
            f"{r['ess_tail_min']:.0f} | {r['rhat_max']:.3f} | {r['divergences']} | {r['saturation']:.2f} | "
            f"{r['grad_evals']} | {r['wall_s']:.1f} | {r['ess_per_1k_grad']:.2f} | {r['ess_per_s']:.2f} |")


def _pin(cores) -> None:
    """Worker initialiser: take one core from the queue and stay on it."""
    core = cores.get()
    if core is not None:
        os.sched_setaffinity(0, {core})


def run(name: str, atlas_name: str, heart: str, index: int, points: int, params: dict) -> dict:
    """One sampler run on heart `index` (its observation and seed are the heart's: the same in any worker)."""
    import shapeuq.methods.mcmc_numpyro  # noqa: F401  (registers the samplers)
    from shapeuq.core.registry import METHODS as REGISTRY
    from shapeuq.core.types import Context
    from shapeuq.methods.deepsdf.atlas import load_atlas

    if atlas_name not in _ATLASES:  # once per worker
        _ATLASES[atlas_name] = load_atlas(atlas_name)
    atlas = _ATLASES[atlas_name]
    obs, seed = observation(heart, points, seed=index), index
    cls = REGISTRY.get(name)
    t0 = time.perf_counter()
    rec = cls(cls.make_params(params)).run(obs, Context(seed=seed, atlas=atlas))
    wall = time.perf_counter() - t0
    d = rec.diagnostics
    out = {"wall_s": wall, "grad_evals": int(d["grad_evals"]), "divergences": int(d["divergences"]),
           "saturation": float(d.get("tree_depth_saturation", 0.0)), "depth": float(d["tree_depth_mean"]),
           **convergence(rec)}
    out["ess_per_1k_grad"] = 1000.0 * out["ess_bulk_min"] / out["grad_evals"]
    out["ess_per_s"] = out["ess_bulk_min"] / wall
    return out


def main(argv: list[str] | None = None) -> int:
    ap = atlas_parser(__doc__)
    ap.add_argument("--hearts", type=int, default=4)
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--points", type=int, default=100)
    ap.add_argument("--max-tree-depth", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time, each on its own core (at most the cores)")
    ap.add_argument("--quick", action="store_true", help="2 hearts, 2 chains x (30 + 30), depth 5: a smoke run")
    ap.add_argument("--write", metavar="PAGE", help=f"write the page there (the published one: {PAGE.relative_to(ROOT)})")
    args = ap.parse_args(argv)
    if args.quick:
        args.hearts, args.chains, args.warmup, args.samples, args.max_tree_depth = 2, 2, 30, 30, 5

    from shapeuq.datasets.cohort import shape_ids

    jobs = max(1, min(args.jobs, len(CORES) or 1))
    hearts = shape_ids("test")[: args.hearts]
    common = {"chains": args.chains, "warmup": args.warmup, "samples": args.samples, "n_predictive": 10,
              "max_tree_depth": args.max_tree_depth}
    load = os.getloadavg()[0]
    setting = (f"atlas {args.atlas}, hearts {', '.join(hearts)}, {args.points} points, {args.chains} chains x "
               f"({args.warmup} + {args.samples}), max tree depth {args.max_tree_depth}, {jobs} run(s) at a time, "
               "one core each")
    print(setting, flush=True)
    columns = ("posterior", "method", "heart", "ESS min", "ESS median", "tail ESS min", "R-hat max", "div", "depth sat.",
               "grads", "wall [s]", "ESS / 1k grads", "ESS / s")
    table = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    tasks = [(posterior, name, heart, i) for posterior in POSTERIORS for i, heart in enumerate(hearts) for name in METHODS]
    ctx = multiprocessing.get_context("spawn")
    cores = ctx.Queue()
    for k in range(jobs):
        cores.put(CORES[k] if CORES else None)
    results: dict[tuple, dict] = {}
    t_start = time.perf_counter()
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_pin, initargs=(cores,)) as pool:
        futures = {pool.submit(run, name, args.atlas, heart, i, args.points, {**POSTERIORS[posterior], **common}):
                   (posterior, name, heart, i) for posterior, name, heart, i in tasks}
        for done in as_completed(futures):
            key = futures[done]
            results[key] = done.result()
            print(f"{len(results)}/{len(tasks)} " + _row(key, results[key]), flush=True)
    table += [_row(key, results[key]) for key in tasks]
    totals: dict[tuple[str, str], list[dict]] = {}
    for posterior, name, heart, i in tasks:
        totals.setdefault((posterior, name), []).append(results[(posterior, name, heart, i)])
    summary = ["| posterior | method | median ESS / 1k grads | median ESS / s | worst R-hat | cells meeting the gate |",
               "|---|---|---|---|---|---|"]
    for (posterior, name), rows in totals.items():
        ok = sum(r["rhat_max"] <= 1.01 and r["ess_bulk_min"] >= 400 and r["ess_tail_min"] >= 400 for r in rows)
        summary.append(f"| {posterior} | {name} | {np.median([r['ess_per_1k_grad'] for r in rows]):.2f} | "
                       f"{np.median([r['ess_per_s'] for r in rows]):.2f} | {max(r['rhat_max'] for r in rows):.3f} | "
                       f"{ok}/{len(rows)} |")
    ratios = []
    for posterior in POSTERIORS:
        diag = np.median([r["ess_per_1k_grad"] for r in totals[(posterior, "nuts-numpyro")]])
        diag_s = np.median([r["ess_per_s"] for r in totals[(posterior, "nuts-numpyro")]])
        for name in METHODS[1:]:
            dense = totals[(posterior, name)]
            ratios.append(f"- {posterior}: {name} / nuts-numpyro, ESS per gradient "
                          f"{np.median([r['ess_per_1k_grad'] for r in dense]) / diag:.1f}x, ESS per second "
                          f"{np.median([r['ess_per_s'] for r in dense]) / diag_s:.1f}x (medians over the hearts)")
    page = [f"# Diagonal vs dense mass matrix ({args.atlas!r} atlas)", "",
            f"Generated by `benchmarks/bench_dense_metric.py` on {time.strftime('%Y-%m-%d %H:%M')} in "
            f"{(time.perf_counter() - t_start) / 60:.1f} min; host load average {load:.1f} before the run, "
            f"CPU: {cpu_name()}. {setting}. Written by code sha256 "
            f"{code_digest(ROOT, ('benchmarks/bench_dense_metric.py',))[:12]} (benchmarks/bench_dense_metric.py).", "",
            "ESS: ArviZ bulk and tail ESS over the latent dimensions (and log zeta^2 under the noise model), min and "
            "median over them; the rates use the min bulk ESS, which the N log10 N cap of ArviZ's bulk ESS rarely "
            "reaches. Gate: R-hat <= 1.01, bulk and tail ESS >= 400. Every row of a heart shares its observation and "
            "seed. Wall time includes the JIT compile of a configuration's first run in each worker, which the "
            "medians over the hearts mostly leave out.", "", "## Per heart", "", *table, "", "## Over the hearts", "", *summary, "", *ratios, ""]
    if args.write:
        Path(args.write).write_text("\n".join(page) + "\n")
        print(f"wrote {args.write}", flush=True)
    else:
        print("\n".join(page))
    return 0


if __name__ == "__main__":
    sys.exit(main())
