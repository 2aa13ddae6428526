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
N log10 N, which the min rarely reaches). One pinned core, as a harness worker.

    .venv/bin/python benchmarks/bench_dense_metric.py [--atlas default] [--hearts 4] [--chains 4]
        [--warmup 300] [--samples 200] [--quick]

With the defaults the adapted dense rows dominate the cost (about 100k gradients per 2 chains on the
default atlas under the ordinary likelihood, against 5k for the Laplace metric): expect an hour or
more on one quiet core.
"""

from __future__ import annotations

import os
import sys
import time

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import numpy as np  # noqa: E402

from shapeuq.benchmarks.bench_args import atlas_parser  # noqa: E402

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


def run(name: str, atlas, obs, params: dict, seed: int) -> dict:
    from shapeuq.core.registry import METHODS as REGISTRY
    from shapeuq.core.types import Context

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
    ap.add_argument("--quick", action="store_true", help="2 hearts, 2 chains x (30 + 30), depth 5: a smoke run")
    args = ap.parse_args(argv)
    if args.quick:
        args.hearts, args.chains, args.warmup, args.samples, args.max_tree_depth = 2, 2, 30, 30, 5

    import shapeuq.methods.mcmc_numpyro  # noqa: F401  (registers the samplers)
    from shapeuq.datasets.cohort import shape_ids
    from shapeuq.methods.deepsdf.atlas import load_atlas

    atlas = load_atlas(args.atlas)
    hearts = shape_ids("test")[: args.hearts]
    common = {"chains": args.chains, "warmup": args.warmup, "samples": args.samples, "n_predictive": 10,
              "max_tree_depth": args.max_tree_depth}
    print(f"atlas {args.atlas}, hearts {', '.join(hearts)}, {args.points} points, "
          f"{args.chains} chains x ({args.warmup} + {args.samples}), max tree depth {args.max_tree_depth}, one core")
    header = (f"{'posterior':<20} {'method':<19} {'heart':<7} {'ESS min':>8} {'ESS med':>8} {'tail min':>8} "
              f"{'R-hat':>6} {'div':>4} {'sat':>5} {'grads':>8} {'s':>7} {'ESS/1k grad':>11} {'ESS/s':>7}")
    totals: dict[tuple[str, str], list[dict]] = {}
    for posterior, settings in POSTERIORS.items():
        print(f"\n{header}")
        for i, heart in enumerate(hearts):
            obs = observation(heart, args.points, seed=i)
            for name in METHODS:
                r = run(name, atlas, obs, {**settings, **common}, seed=i)
                totals.setdefault((posterior, name), []).append(r)
                print(f"{posterior:<20} {name:<19} {heart:<7} {r['ess_bulk_min']:>8.0f} {r['ess_bulk_median']:>8.0f} "
                      f"{r['ess_tail_min']:>8.0f} {r['rhat_max']:>6.3f} {r['divergences']:>4d} {r['saturation']:>5.2f} "
                      f"{r['grad_evals']:>8d} {r['wall_s']:>7.1f} {r['ess_per_1k_grad']:>11.2f} {r['ess_per_s']:>7.2f}",
                      flush=True)
    print("\nper posterior and method, over the hearts: median ESS per 1000 gradients and per second "
          "(min bulk ESS), worst R-hat, cells meeting R-hat <= 1.01 and bulk/tail ESS >= 400")
    for (posterior, name), rows in totals.items():
        ok = sum(r["rhat_max"] <= 1.01 and r["ess_bulk_min"] >= 400 and r["ess_tail_min"] >= 400 for r in rows)
        print(f"{posterior:<20} {name:<19} ESS/1k grad {np.median([r['ess_per_1k_grad'] for r in rows]):7.2f}  "
              f"ESS/s {np.median([r['ess_per_s'] for r in rows]):7.2f}  R-hat max {max(r['rhat_max'] for r in rows):.3f}  "
              f"converged {ok}/{len(rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
