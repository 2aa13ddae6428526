"""How far a row moves on a rerun with other random numbers: the Monte Carlo error of a published row.

A rerun of the same code and seeds on another machine gives other floating-point rounding, which a
chaotic sampler amplifies into other chains; for a converged sampler that is a draw of the same
Monte Carlo error as a rerun with another method seed. This script refits each stored cell of the
chosen rows with `--seeds` other method seeds (same observation, same parameters), scores them with
the cell's own metric functions and prints, per row, the published mean of `--metric` over its
hearts, the rerun means and their spread, beside the gaps between the rows' published means.

    .venv/bin/python benchmarks/rerun_spread.py --experiment samplers \
        --labels nuts-numpyro laplace "laplace (noise model)" --seeds 2 [--results results]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from shapeuq.runners.cell import build, fit, observe, score
from shapeuq.runners.cellview import cell_from_row
from shapeuq.runners.discovery import discover
from shapeuq.runners.store import Store


def rerun_means(rows: list[dict], metric: str, seeds: int) -> list[float]:
    """The row's mean of `metric` over its cells for each of `seeds` other method seeds."""
    per_seed = np.zeros((seeds, len(rows)))
    for j, row in enumerate(rows):
        cell = cell_from_row(row)
        shape, observation = observe(cell)
        method, context = build(cell, shape)
        for i in range(seeds):
            other = dataclasses.replace(context, seed=int(context.seed) + 7919 * (i + 1))
            reconstruction, _ = fit(method, observation, other)
            per_seed[i, j] = score(cell, shape, observation, reconstruction).metrics[metric]
    return per_seed.mean(axis=1).tolist()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default="results")
    ap.add_argument("--suite", default="default")
    ap.add_argument("--experiment", default="samplers")
    ap.add_argument("--labels", nargs="+", required=True, help="method labels of the rows to rerun")
    ap.add_argument("--metric", default="ece_truth")
    ap.add_argument("--seeds", type=int, default=2, help="other method seeds per cell")
    args = ap.parse_args(argv)
    discover()
    with Store(args.results, create=False) as store:
        rows = [r for r in store.rows(suite=args.suite) if r["experiment"] == args.experiment and r["status"] == "ok"]
    published = {}
    for label in sorted({r["method_label"] for r in rows}):
        vals = [r["metrics"][args.metric] for r in rows if r["method_label"] == label and args.metric in r["metrics"]]
        if vals:
            published[label] = float(np.mean(vals))
    print(f"{args.experiment}: {args.metric}, mean over hearts; published rows:")
    for label, v in sorted(published.items(), key=lambda kv: kv[1]):
        print(f"  {v:.4f}  {label}")
    gaps = np.diff(sorted(published.values()))
    print(f"gaps between neighbouring published rows: median {np.median(gaps):.4f}, max {gaps.max():.4f}")
    for label in args.labels:
        mine = [r for r in rows if r["method_label"] == label and args.metric in r["metrics"]]
        if not mine:
            raise SystemExit(f"no ok cell of row {label!r} with {args.metric} in {args.results}")
        t0 = time.perf_counter()
        means = rerun_means(mine, args.metric, args.seeds)
        allm = [published[label], *means]
        print(f"{label}: published {published[label]:.4f}, reruns " + ", ".join(f"{m:.4f}" for m in means)
              + f"; spread {max(allm) - min(allm):.4f}, sd {np.std(allm, ddof=1):.4f} over {len(allm)} runs "
              f"of {len(mine)} hearts ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
