"""What NumPyro's compile costs a fit, and what the persistent XLA cache saves (one pinned core).

Three fits of `nuts-numpyro` on observations of the same size (different points), with a fresh
compilation cache: the first compiles (cold); the second, in the same process, finds the compiled
sampler in the cache; the third runs in a new process on the same cache (what the next cell of a
suite sees). Prints the wall times and their ratios to the cold fit.

    .venv/bin/python benchmarks/bench_compile.py [--atlas tiny] [--k 200]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from shapeuq.benchmarks.bench_args import atlas_parser

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

sys.path.insert(0, str(Path(__file__).resolve().parent))


def fit_time(atlas_name: str, k: int, seed: int, cache: str) -> float:
    from bench_samplers import lv_observation
    from shapeuq.core.registry import METHODS
    from shapeuq.core.types import Context
    from shapeuq.methods.deepsdf.atlas import load_atlas
    from shapeuq.methods.mcmc_numpyro import enable_compilation_cache  # also registers the method

    enable_compilation_cache(cache)

    atlas = load_atlas(atlas_name)
    cls = METHODS.get("nuts-numpyro")
    params = cls.make_params({"chains": 2, "warmup": 50, "samples": 50, "max_tree_depth": 5, "prior": "data"})
    t0 = time.perf_counter()
    cls(params).run(lv_observation(atlas, k, seed=seed), Context(seed=seed, atlas=atlas))
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    p = atlas_parser(__doc__, atlas="tiny")
    p.add_argument("--k", type=int, default=200)
    p.add_argument("--child", metavar="CACHE", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        print(json.dumps(fit_time(a.atlas, a.k, 2, a.child)))
        return 0
    cache = tempfile.mkdtemp(prefix="shapeuq-bench-compile-")
    cold = fit_time(a.atlas, a.k, 0, cache)
    same = fit_time(a.atlas, a.k, 1, cache)
    child = subprocess.run([sys.executable, __file__, "--atlas", a.atlas, "--k", str(a.k), "--child", cache],
                           capture_output=True, text=True, check=True)
    new = json.loads(child.stdout.strip().splitlines()[-1])
    print(f"nuts-numpyro, atlas {a.atlas!r}, K = {a.k}, 2 chains x (50 + 50), one pinned core:")
    print(f"  cold fit (compiles)          {cold:6.1f} s")
    print(f"  same size, same process      {same:6.1f} s  ({cold / same:.1f}x faster)")
    print(f"  same size, new process       {new:6.1f} s  ({cold / new:.1f}x faster)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
