"""Cost of the atlas predictive over posterior draws (S latents x K points), torch vs batched JAX, vs matmul.

For the shapes a cell scores (S = 100 draws at K = 500 nodes, 4000 nodes, a 32^3 certainty grid,
and one latent on the 64^3 mesh grid): the median time of `Atlas.sdf_mm_numpy(points, z,
engine="torch")` and `engine="jax"` (the jitted batched path the metrics use), their achieved
FLOP rate, and that rate as a fraction of the best single-thread matmul rate measured in this run
(bench_atlas.best_matmul_rate, per engine). Single thread, pinned to one core. Then the 64^3 mesh
grid of training latents evaluated densely and as the level grid meshing uses (`level_grid`:
exact only near the zero level sets): evaluations, time and their ratio, and whether the meshes agree.

With `--cells EXPERIMENT/LABEL ...` it also fits those cells of a suite once each and scores every
fit twice in one run: as before (no sharing between metrics, torch atlas) and as now (one mesh and
predictive per surface and point set, batched JAX atlas), printing the time per phase of both, the
ratio, and the largest difference of any metric.

    .venv/bin/python benchmarks/bench_predictive.py [--atlas default] [--repeats 5] [--rows 8192]
    .venv/bin/python benchmarks/bench_predictive.py --skip-kernels --suite default \
        --cells baselines/laplace noise/"nuts-numpyro (zeta2 = 1)" multichamber/nuts-numpyro
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from shapeuq.benchmarks.bench_args import atlas_parser  # noqa: E402
from bench_atlas import best_matmul_rate, median_time  # noqa: E402

CASES = (("calibration nodes", 100, 500), ("node_errors nodes", 100, 4000),
         ("rv_certainty grid", 100, 32 ** 3), ("mesh grid 64^3", 1, 64 ** 3))


def _score(cell, shape, observation, reconstruction):
    from shapeuq.core import registry as core
    from shapeuq.core import timing
    from shapeuq.core.types import ObservationError
    from shapeuq.metrics.geometry import EmptyMeshError

    clock = timing.start()
    values = {}
    try:
        for name in cell.metrics:
            try:
                with timing.phase("metrics"):
                    out = core.METRIC_FUNCTIONS.get(name)(shape, observation, reconstruction,
                                                          **cell.metric_options.get(name, {}))
            except (ObservationError, EmptyMeshError):
                continue
            values.update({k: float(v) for k, v in out.items()
                           if v is not None and not (isinstance(v, np.ndarray) and v.ndim > 0)})
    finally:
        timing.stop()
    return values, clock.diagnostics()


def score_cells(suite_name: str, wanted: list[str]) -> None:
    """Fit each named cell once; score it the old way and the new way; print times and differences."""
    from shapeuq.core import registry as core
    from shapeuq.core.types import Context, Reconstruction
    from shapeuq.runners.cell import _time_truth, load_resource
    from shapeuq.runners.discovery import discover
    from shapeuq.runners.suite import load_suite

    discover(())
    suite = load_suite(suite_name)
    print(f"\nscoring cells of suite {suite_name}: before (no sharing, torch atlas) vs now (shared, JAX atlas)")
    print("| cell | fit [s] | scoring before [s] | scoring now [s] | before / now | now: mesh / truth / predictive / metrics [s] |"
          " largest metric change |")
    print("|---|---|---|---|---|---|---|")
    for want in wanted:
        exp, _, label = want.partition("/")
        cells = [c for c in suite.cells if c.experiment == exp and c.method_label == label]
        if not cells:
            raise SystemExit(f"no cell {want!r} in suite {suite_name} (give EXPERIMENT/LABEL)")
        cell = cells[0]
        shape = _time_truth(core.DATASETS.get(cell.dataset).load(cell.shape))
        obs = core.SCENARIOS.get(cell.scenario)(shape, cell.observation_rng(), **cell.scenario_params)
        cls = core.METHODS.get(cell.method)
        atlas = load_resource("atlas", cell.atlas) if "atlas" in cls.needs else None
        ctx = Context(seed=cell.method_seed(), threads=1, atlas=atlas, truth=shape if "truth" in cls.needs else None)
        t0 = time.perf_counter()
        rec = cls(cls.make_params(cell.params)).run(obs, ctx)
        fit_s = time.perf_counter() - t0
        rec.diagnostics.update(runtime_s=fit_s, peak_rss_mb=0.0)
        results = {}
        for mode in ("warm-up", "before", "now"):  # warm-up: compiles and first-call costs of both paths
            for engine in (("torch", "jax") if mode == "warm-up" else ("torch" if mode == "before" else "jax",)):
                Reconstruction.caching = mode == "now"
                if atlas is not None:
                    atlas.engine, atlas._grid_cache = engine, None
                rec.clear_cache()
                results[mode] = _score(cell, shape, obs, rec)
        Reconstruction.caching = True
        if atlas is not None:
            atlas.engine = "auto"
        (old, t_old), (new, t_new) = results["before"], results["now"]
        worst = max(((abs(old[k] - new[k]), k) for k in old if k in new), default=(0.0, "-"))
        parts = " / ".join(f"{t_new[f'time.{p}_s']:.2f}" for p in ("mesh", "truth", "predictive", "metrics"))
        print(f"| {want} | {fit_s:.2f} | {t_old['time.total_s']:.2f} | {t_new['time.total_s']:.2f} | "
              f"{t_old['time.total_s'] / t_new['time.total_s']:.2f} | {parts} | {worst[0]:.1e} ({worst[1]}) |", flush=True)


def main(argv: list[str] | None = None) -> int:
    p = atlas_parser(__doc__)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--rows", type=int, default=None, help="(latent, point) pairs per JAX batch (default: the atlas's)")
    p.add_argument("--suite", default="default", help="suite of the --cells")
    p.add_argument("--cells", nargs="*", default=[], metavar="EXPERIMENT/LABEL", help="cells to fit and score")
    p.add_argument("--skip-kernels", action="store_true", help="only the --cells comparison")
    a = p.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    import torch

    from shapeuq.methods.deepsdf.atlas import _JAX_ROWS, load_atlas

    torch.set_num_threads(1)
    if not a.skip_kernels:
        kernels(load_atlas(a.atlas), a.rows or _JAX_ROWS, a.repeats, a.atlas)
        mesh_grids(load_atlas(a.atlas), a.repeats)
    if a.cells:
        score_cells(a.suite, a.cells)
    return 0


def kernels(atlas, rows: int, repeats: int, name: str) -> None:
    """The predictive's kernel: torch vs batched JAX on the shapes the metrics evaluate."""
    hidden = atlas.net.arch.hidden
    rates = {e: best_matmul_rate(e, hidden, repeats) for e in ("torch", "jax")}
    # multiply-adds of the network per (latent, point): the first layer's latent part is per latent only
    d = atlas.net.arch.coord_dim
    per_point = atlas.net.flops_per_point() - 2 * atlas.latent_dim * hidden
    per_latent = 2 * atlas.latent_dim * hidden
    rng = np.random.default_rng(0)
    lat = atlas.training_latents
    print(f"atlas {name} ({atlas.net.arch.n_layers} x {hidden}, latent {atlas.latent_dim}, coords {d}); one thread; "
          f"JAX batch {rows} (latent, point) pairs; best matmul: torch {rates['torch'] / 1e9:.1f} GFLOP/s, "
          f"jax {rates['jax'] / 1e9:.1f} GFLOP/s")
    print("| case | S | K | torch [s] | jax [s] | torch / jax | torch GFLOP/s | jax GFLOP/s |"
          " torch / matmul | jax / matmul | max abs diff [mm] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for case, s, k in CASES:
        pts = atlas.center + atlas.scale * rng.uniform(-0.6, 0.6, size=(k, 3))
        z = lat[rng.integers(0, len(lat), s)] if s > 1 else lat[0]
        t_torch = median_time(lambda: atlas.sdf_mm_numpy(pts, z, engine="torch"), repeats)
        t_jax = median_time(lambda: atlas.sdf_mm_jax_batched(pts, z, rows=rows), repeats)
        diff = float(np.max(np.abs(atlas.sdf_mm_numpy(pts, z, engine="torch") - atlas.sdf_mm_jax_batched(pts, z, rows=rows))))
        flops = s * k * per_point + s * per_latent
        gt, gj = flops / t_torch, flops / t_jax
        print(f"| {case} | {s} | {k} | {t_torch:.3f} | {t_jax:.3f} | {t_torch / t_jax:.2f} | {gt / 1e9:.1f} | "
              f"{gj / 1e9:.1f} | {gt / rates['torch']:.2f} | {gj / rates['jax']:.2f} | {diff:.1e} |")


def mesh_grids(atlas, repeats: int, n: int = 64, latents: int = 6) -> None:
    """The mesh grid, dense vs level grid, for the first training latents (same run, same engine)."""
    from skimage.measure import marching_cubes

    from shapeuq.methods.deepsdf.level_grid import level_grid

    bounds = atlas.default_bounds()
    axes = [np.linspace(bounds[0, i], bounds[1, i], n) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    print(f"\nmesh grid {n}^3, engine {atlas.mesh_engine}: dense vs level grid (median of {repeats})")
    print("| latent | dense evals | level evals | evals ratio | dense [s] | level [s] | time ratio | same faces, max vertex diff [mm] |")
    print("|---|---|---|---|---|---|---|---|")
    for i in range(latents):
        z = atlas.training_latents[i]
        evaluate = lambda p, z=z: atlas.sdf_mm_numpy(p, z, engine=atlas.mesh_engine)  # noqa: E731
        t_dense = median_time(lambda: evaluate(pts), repeats)
        t_level = median_time(lambda: level_grid(evaluate, axes), repeats)
        dense = evaluate(pts).reshape(n, n, n, -1)
        level, evals = level_grid(evaluate, axes)
        same, diff = True, 0.0
        for s in range(dense.shape[-1]):
            v1, f1, _, _ = marching_cubes(dense[..., s], 0.0)
            v2, f2, _, _ = marching_cubes(level[..., s], 0.0)
            same &= bool(np.array_equal(f1, f2))
            diff = max(diff, float(np.abs(v1 - v2).max()) if same else float("nan"))
        print(f"| {i} | {len(pts)} | {evals} | {len(pts) / evals:.2f} | {t_dense:.3f} | {t_level:.3f} | "
              f"{t_dense / t_level:.2f} | {same}, {diff:.1e} |")


if __name__ == "__main__":
    raise SystemExit(main())
