"""Dataset costs: signed-distance throughput per surface, one heart's build, the cohort's build.

Prints, measured in this run: points per second of `Shape.sdf` for each surface (1 thread and
all threads) with the triangle counts, the time to build one heart from scratch, and (with
`--cohort`) the time to build the whole 44-heart cohort into a fresh cache with `--jobs` workers.

    .venv/bin/python benchmarks/bench_datasets.py [--points 1000000] [--cohort --jobs 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from shapeuq.core.types import SURFACES


def _query_points(shape, n: int, seed: int = 0) -> np.ndarray:
    """Half near the surfaces (Gaussian, 2 mm), half uniform in the padded bounding box."""
    rng = np.random.default_rng(seed)
    near = np.concatenate([shape.sample_surface(n // 8, s, rng)[0] for s in range(4)])
    near += rng.normal(scale=2.0, size=near.shape)
    allv = np.concatenate(shape.vertices)
    lo, hi = allv.min(axis=0) - 10, allv.max(axis=0) + 10
    return np.concatenate([near, lo + (hi - lo) * rng.random((n - len(near), 3))])


def sdf_throughput(shape, n: int) -> dict[str, float]:
    """Points per second of shape.sdf for each surface (scenes built beforehand)."""
    pts = _query_points(shape, n)
    out = {}
    for s, name in enumerate(SURFACES):
        shape.sdf(pts[:10], s)  # build the raycasting scene outside the timing
        t0 = time.perf_counter()
        shape.sdf(pts, s)
        out[name] = n / (time.perf_counter() - t0)
    return out


def _with_cache(path: str):
    old = os.environ.get("SHAPEUQ_CACHE")
    os.environ["SHAPEUQ_CACHE"] = path
    return old


def _restore(old):
    if old is None:
        os.environ.pop("SHAPEUQ_CACHE", None)
    else:
        os.environ["SHAPEUQ_CACHE"] = old


def heart_build_seconds(shape_id: str = "test-1") -> float:
    from shapeuq.datasets import cohort

    with tempfile.TemporaryDirectory() as tmp:
        old = _with_cache(tmp)
        try:
            t0 = time.perf_counter()
            cohort.get_shape(shape_id)
            return time.perf_counter() - t0
        finally:
            _restore(old)


def cohort_build_seconds(jobs: int) -> float:
    from shapeuq.datasets import cohort

    with tempfile.TemporaryDirectory() as tmp:
        old = _with_cache(tmp)
        try:
            t0 = time.perf_counter()
            cohort.build_cohort(jobs=jobs, progress=True)
            return time.perf_counter() - t0
        finally:
            _restore(old)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--cohort", action="store_true", help="also build the full cohort into a fresh cache")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()

    from shapeuq.datasets.cohort import get_shape

    shape = get_shape("test-0")
    print(f"signed distance, {args.points} points (half near the surfaces, half in the box):")
    for label, threads in (("1 thread", 1), ("all threads", 0)):
        rates = _rates(shape, args.points, threads)
        for name, rate in rates.items():
            print(f"  {label:11s} {name:8s} {len(shape.faces[SURFACES.index(name)]):6d} triangles: "
                  f"{rate / 1e6:6.2f} M points/s")
    print(f"one heart from scratch: {heart_build_seconds():.1f} s")
    if args.cohort:
        print(f"full cohort (44 hearts, {args.jobs} jobs): {cohort_build_seconds(args.jobs):.1f} s")


def _rates(shape, n: int, threads: int) -> dict[str, float]:
    """sdf_throughput with open3d limited to `threads` threads (0 = all)."""
    from shapeuq.datasets import shape as shape_mod

    old = shape_mod.SDF_THREADS
    shape_mod.SDF_THREADS = threads
    try:
        return sdf_throughput(shape, n)
    finally:
        shape_mod.SDF_THREADS = old


if __name__ == "__main__":
    main()
