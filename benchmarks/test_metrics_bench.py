"""Metric costs at default sizes (pytest-benchmark; `make benchmarks`).

- exact point-to-mesh distance of 30,000 points (one directed half of a Chamfer/Hausdorff cell);
- the fair sample CRPS via sorting (O(S log S)) against the O(S^2) pair sum it replaces, in one run.
"""

from __future__ import annotations

import time

import numpy as np
import trimesh

from shapeuq.metrics.calibration import crps_samples
from shapeuq.metrics.geometry import MeshDistance, sample_surface


def _mesh():
    m = trimesh.creation.icosphere(subdivisions=5, radius=30.0)  # 20,480 triangles, a heart-sized surface
    return np.asarray(m.vertices), np.asarray(m.faces)


def test_point_mesh_distance_30k(benchmark):
    v, f = _mesh()
    dist = MeshDistance(v, f)
    pts = sample_surface(v, f, 30_000, np.random.default_rng(0)) * 1.05
    out = benchmark(dist, pts)
    assert out.shape == (30_000,)


def test_crps_sorted_vs_pairwise(benchmark):
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(500, 200)), rng.normal(size=200)

    def pairwise():
        pair = np.abs(x[:, None, :] - x[None, :, :]).sum(axis=(0, 1))
        return np.abs(x - y).mean(axis=0) - pair / (2 * 500 * 499)

    t0 = time.perf_counter()
    ref = pairwise()
    t_pair = time.perf_counter() - t0
    out = benchmark(crps_samples, x, y)
    assert np.allclose(out, ref)
    benchmark.extra_info["speedup_vs_pairwise"] = t_pair / benchmark.stats.stats.mean
    print(f"sorted CRPS is {t_pair / benchmark.stats.stats.mean:.1f}x faster than the pair sum (S=500, K=200)")
