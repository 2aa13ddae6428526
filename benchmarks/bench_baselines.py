"""Time and peak memory per surface of the baselines, the scalable-variance error, and the
baselines' mean geometry against a screened-Poisson reference.

Run: `.venv/bin/python benchmarks/bench_baselines.py [--sizes 32 48 64] [--points 200]`
(`--quick`: one small size and 50 points, to check that it runs; `--reference`: only the
geometry table). Each (method, grid) runs in a fresh subprocess pinned to one thread, so that
its peak resident memory (ru_maxrss) is its own; "peak_mb" is that peak, "delta_mb" the part
above the imports. Rows: spsr and bssd (ours, with variance), geospsr (fit, mean and variance
at QUERY points, and the mean on the grid^3 mesh nodes: it has no grid of its own),
gpytoolbox's SPSR mean-only at every size, and gpytoolbox's SPSR with (dense) variance where it
fits (16^3; at 24^3 it needs about 5 GB). Then, on a 16^3 grid, the error of our scalable SPSR
variance against our exact dense one and against gpytoolbox's. The cloud is `points`
area-uniform points of the test heart's LV epicardium with exact normals (a sphere of radius
40 mm if the cohort is unavailable).

The reference table: on the default suite's `baselines` cells with oracle normals, the CD (mm)
of each baseline's mean mesh against the truth and against screened Poisson (Kazhdan & Hoppe,
through pymeshlab) from the same points, per surface and on average.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
QUERY = 5000  # geospsr's query points per surface (the calibration metric's default budget)


def cloud(n_points: int):
    """Points (mm) and outward normals on one surface; deterministic."""
    import numpy as np
    import trimesh

    try:
        from shapeuq.datasets.cohort import get_shape

        shape = get_shape("test-0")
        mesh = trimesh.Trimesh(shape.vertices[1], shape.faces[1], process=False)
    except Exception:  # noqa: BLE001 - the benchmark still runs without the cohort
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    pts, face = trimesh.sample.sample_surface(mesh, n_points, seed=0)
    return np.asarray(pts), np.asarray(mesh.face_normals[face])


def child(method: str, n: int, n_points: int) -> dict:
    """One measurement (runs inside the subprocess)."""
    import resource

    import numpy as np

    from shapeuq.methods.baselines.bssd import BSSD
    from shapeuq.methods.baselines.grid import fit_grid
    from shapeuq.methods.baselines.spsr import spsr

    pts, nrm = cloud(n_points)
    centre, extent = 0.5 * (pts.min(0) + pts.max(0)), float(np.ptp(pts, axis=0).max())
    unit = (pts - centre) / extent
    grid = fit_grid(unit, n, 0.2)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    if method == "spsr":
        spsr(unit, nrm, grid, variance="scalable")
    elif method == "geospsr":
        from shapeuq.methods.baselines.geospsr import GeoSPSR, TorusGP, fit_surface, mean_on_grid, posterior

        prm = GeoSPSR.Params()
        gp = TorusGP.make(prm.modes, prm.lengthscale, prm.variance)
        surf = fit_surface(gp, pts, nrm, sigma_n=prm.sigma_n, fill=prm.fill)
        q = np.random.default_rng(0).uniform(pts.min(0), pts.max(0), (QUERY, 3))
        posterior(gp, surf, q)
        mean_on_grid(gp, surf, fit_grid(pts, n, 0.2))
    elif method == "bssd":
        from shapeuq.core.types import Context, Observation

        obs = Observation(points=pts, surface=np.zeros(len(pts), int), sdf=np.zeros(len(pts)),
                          normals=nrm, normals_source="oracle")
        BSSD(BSSD.make_params({"grid": n})).run(obs, Context())
    else:
        import gpytoolbox

        gpytoolbox.stochastic_poisson_surface_reconstruction(
            unit, nrm, gs=np.array([n] * 3), h=np.full(3, grid.h), corner=np.asarray(grid.corner),
            output_variance=(method == "gpytoolbox-var"))
    elapsed = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"method": method, "grid": n, "points": n_points, "time_s": round(elapsed, 2),
            "peak_mb": round(peak), "delta_mb": round(peak - base)}


def variance_error(n_points: int, n: int = 16) -> dict:
    """Scalable vs exact SPSR variance (ours) and vs gpytoolbox's, on an n^3 grid."""
    import gpytoolbox
    import numpy as np

    from shapeuq.methods.baselines.grid import fit_grid
    from shapeuq.methods.baselines.spsr import spsr

    pts, nrm = cloud(n_points)
    unit = (pts - 0.5 * (pts.min(0) + pts.max(0))) / float(np.ptp(pts, axis=0).max())
    grid = fit_grid(unit, n, 0.2)
    exact = spsr(unit, nrm, grid, variance="exact").var
    scal = spsr(unit, nrm, grid, variance="scalable").var
    _, ref, _ = gpytoolbox.stochastic_poisson_surface_reconstruction(
        unit, nrm, gs=np.array([n] * 3), h=np.full(3, grid.h), corner=np.asarray(grid.corner),
        output_variance=True)
    ref = ref.reshape(grid.shape, order="F")
    return {"grid": n, "points": n_points,
            "max_rel_err_scalable_vs_exact": float(np.abs(scal - exact).max() / exact.max()),
            "corr_scalable_vs_gpytoolbox": float(np.corrcoef(scal.ravel(), ref.ravel())[0, 1]),
            "corr_exact_vs_gpytoolbox": float(np.corrcoef(exact.ravel(), ref.ravel())[0, 1])}


def reference_table(suite: str = "default") -> None:
    """CD of each baseline's mean mesh against the truth and against screened Poisson (mm), on
    the observations of the suite's `baselines` cells with oracle normals (at their grid size)."""
    import numpy as np

    from shapeuq.core.registry import DATASETS, METHODS, SCENARIOS
    from shapeuq.core.types import SURFACES, Context
    from shapeuq.methods.baselines.reference import reference_meshes
    from shapeuq.metrics.geometry import surface_distances
    from shapeuq.runners import discovery
    from shapeuq.runners.suite import load_suite

    discovery.discover()
    cells = [c for c in load_suite(suite).cells if c.experiment == "baselines" and c.method == "spsr"
             and c.scenario_params.get("normals") == "oracle" and c.repetition == 0]
    methods = ("spsr", "bssd", "geospsr")
    rows = {m: {"cd_truth": [], "hd_truth": [], "cd_psr": []} for m in methods + ("psr",)}
    print("CD and HD against the truth, CD against screened Poisson (mm)")
    print(f"{'shape':<8} {'surface':<8} " + " ".join(f"{m + ' cd/hd/cd_psr':>22}" for m in methods)
          + f" {'psr cd/hd':>12}")
    for cell in cells:
        sid, grid = cell.shape, int(cell.params["grid"])
        shape = DATASETS.get(cell.dataset).load(sid)
        obs = SCENARIOS.get(cell.scenario)(shape, cell.observation_rng(), **cell.scenario_params)
        ref = reference_meshes(obs)
        recs = {m: METHODS.get(m)(METHODS.get(m).make_params({"grid": grid})).run(obs, Context()) for m in methods}
        for s in sorted(ref):
            truth = shape.mesh(s)
            out = []
            for m in methods:
                v, f = recs[m].mesh(s)
                if len(f) == 0:
                    out.append(f"{'no surface':>22}")
                    continue
                dt = surface_distances((v, f), truth, n_points=5000, seed=s)
                cp = surface_distances((v, f), ref[s], n_points=5000, seed=s).cd
                rows[m]["cd_truth"].append(dt.cd)
                rows[m]["hd_truth"].append(dt.hd)
                rows[m]["cd_psr"].append(cp)
                out.append(f"{dt.cd:>8.2f}/{dt.hd:.1f}/{cp:<7.2f}")
            dp = surface_distances(ref[s], truth, n_points=5000, seed=s)
            rows["psr"]["cd_truth"].append(dp.cd)
            rows["psr"]["hd_truth"].append(dp.hd)
            print(f"{sid:<8} {SURFACES[s]:<8} " + " ".join(out) + f" {dp.cd:>7.2f}/{dp.hd:.1f}", flush=True)
    print(json.dumps({m: {k: round(float(np.mean(v)), 3) for k, v in r.items() if v} for m, r in rows.items()}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[32, 48, 64])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--quick", action="store_true", help="one 16^3 size and 50 points: checks that it runs")
    ap.add_argument("--reference", action="store_true", help="only the geometry table against screened Poisson")
    ap.add_argument("--child", nargs=3, metavar=("METHOD", "GRID", "POINTS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], int(args.child[1]), int(args.child[2]))))
        return
    if args.reference:
        reference_table()
        return
    if args.quick:
        args.sizes, args.points = [16], 50
    runs = [(m, n) for n in args.sizes for m in ("spsr", "bssd", "geospsr", "gpytoolbox-mean")]
    runs += [("gpytoolbox-var", 16), ("spsr", 16)]
    print(f"{'method':<16} {'grid':>5} {'points':>6} {'time_s':>8} {'peak_mb':>8} {'delta_mb':>8}")
    for m, n in runs:
        out = subprocess.run([sys.executable, __file__, "--child", m, str(n), str(args.points)],
                             capture_output=True, text=True, env=ENV)
        if out.returncode != 0:
            print(f"{m:<16} {n:>5} failed: {out.stderr.strip().splitlines()[-1:]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{m:<16} {n:>5} {r['points']:>6} {r['time_s']:>8} {r['peak_mb']:>8} {r['delta_mb']:>8}")
    print(json.dumps(variance_error(args.points)))


if __name__ == "__main__":
    main()
