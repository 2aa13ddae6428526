"""Cost of the atlas predictive over posterior draws (S latents x K points), torch vs batched JAX, vs matmul.

For the shapes a cell scores (S = 100 draws at K = 500 nodes, 4000 nodes, a 32^3 certainty grid,
and one latent on the 64^3 mesh grid): the median time of `Atlas.sdf_mm_numpy(points, z,
engine="torch")` and `engine="jax"` (the jitted batched path the metrics use), their achieved
FLOP rate, and that rate as a fraction of the best single-thread matmul rate measured in this run
(bench_atlas.best_matmul_rate, per engine). Single thread, pinned to one core.

    .venv/bin/python benchmarks/bench_predictive.py [--atlas default] [--repeats 5] [--rows 8192]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from bench_atlas import best_matmul_rate  # noqa: E402

CASES = (("calibration nodes", 100, 500), ("node_errors nodes", 100, 4000),
         ("rv_certainty grid", 100, 32 ** 3), ("mesh grid 64^3", 1, 64 ** 3))


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up (jit compilation)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--atlas", default="default")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--rows", type=int, default=None, help="(latent, point) pairs per JAX batch (default: the atlas's)")
    a = p.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    import torch

    from shapeuq.methods.deepsdf.atlas import _JAX_ROWS, load_atlas

    torch.set_num_threads(1)
    atlas = load_atlas(a.atlas)
    rows = a.rows or _JAX_ROWS
    hidden = atlas.net.arch.hidden
    rates = {e: best_matmul_rate(e, hidden, a.repeats) for e in ("torch", "jax")}
    # multiply-adds of the network per (latent, point): the first layer's latent part is per latent only
    d = atlas.net.arch.coord_dim
    per_point = atlas.net.flops_per_point() - 2 * atlas.latent_dim * hidden
    per_latent = 2 * atlas.latent_dim * hidden
    rng = np.random.default_rng(0)
    lat = atlas.training_latents
    print(f"atlas {a.atlas} ({atlas.net.arch.n_layers} x {hidden}, latent {atlas.latent_dim}, coords {d}); one thread; "
          f"JAX batch {rows} (latent, point) pairs; best matmul: torch {rates['torch'] / 1e9:.1f} GFLOP/s, "
          f"jax {rates['jax'] / 1e9:.1f} GFLOP/s")
    print("| case | S | K | torch [s] | jax [s] | torch / jax | torch GFLOP/s | jax GFLOP/s |"
          " torch / matmul | jax / matmul | max abs diff [mm] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, s, k in CASES:
        pts = atlas.center + atlas.scale * rng.uniform(-0.6, 0.6, size=(k, 3))
        z = lat[rng.integers(0, len(lat), s)] if s > 1 else lat[0]
        t_torch = median_time(lambda: atlas.sdf_mm_numpy(pts, z, engine="torch"), a.repeats)
        t_jax = median_time(lambda: atlas.sdf_mm_jax_batched(pts, z, rows=rows), a.repeats)
        diff = float(np.max(np.abs(atlas.sdf_mm_numpy(pts, z, engine="torch") - atlas.sdf_mm_jax_batched(pts, z, rows=rows))))
        flops = s * k * per_point + s * per_latent
        gt, gj = flops / t_torch, flops / t_jax
        print(f"| {name} | {s} | {k} | {t_torch:.3f} | {t_jax:.3f} | {t_torch / t_jax:.2f} | {gt / 1e9:.1f} | "
              f"{gj / 1e9:.1f} | {gt / rates['torch']:.2f} | {gj / rates['jax']:.2f} | {diff:.1e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
