"""Quality check of a shipped atlas: MAP from noise-free surface points of each heart of a split.

For every heart of `--split` (healthy `test` by default; `train` for the generalisation gap,
`test-ood` for the pathological hearts): (a) `--n-points` points spread evenly over all four
surfaces (the paper's flat prior), (b) `--lv-points` points on the LV surfaces only (endo + epi)
with `--lv-prior` (the data prior, as the benchmark's LV-only cells use). Runs `deepsdf-map`,
meshes each surface at `--resolution`^3 and prints the Chamfer (unsquared, symmetric) and
Hausdorff distances per surface against the ground truth, and the atlas's training data RMSE.
The README reports its output.

    .venv/bin/python benchmarks/atlas_quality.py --atlas default [--split test] [--out results.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from shapeuq.benchmarks.bench_args import atlas_parser


def observation(shape, surfaces: tuple[int, ...], n: int, rng: np.random.Generator):
    from shapeuq.core.types import Observation

    counts = np.full(len(surfaces), n // len(surfaces))
    counts[: n % len(surfaces)] += 1
    pts = [shape.sample_surface(int(c), s, rng)[0] for s, c in zip(surfaces, counts)]
    lab = np.concatenate([np.full(c, s) for s, c in zip(surfaces, counts)])
    return Observation(points=np.concatenate(pts), surface=lab, sdf=np.zeros(len(lab)), shape_id=shape.id)


def main(argv: list[str] | None = None) -> int:
    p = atlas_parser(__doc__)
    p.add_argument("--n-points", type=int, default=1000)
    p.add_argument("--resolution", type=int, default=128)
    p.add_argument("--inits", type=int, default=8)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--lr", type=float, default=0.01)
    p.add_argument("--prior", default="paper", help="prior of the four-surface case")
    p.add_argument("--lv-points", type=int, default=200, help="points of the LV-only case")
    p.add_argument("--lv-prior", default="data", help="prior of the LV-only case")
    p.add_argument("--split", default="test", help="cohort split: test, train, val or test-ood")
    p.add_argument("--distance-points", type=int, default=20000, help="area-uniform samples per mesh for CD/HD")
    p.add_argument("--ids", default=None, help="comma-separated heart ids (default: the whole split)")
    p.add_argument("--table", nargs="+", default=None, metavar="JSON",
                   help="only print the table of earlier --out files (e.g. runs split over processes)")
    p.add_argument("--out", default=None, help="write the per-surface numbers as JSON")
    a = p.parse_args(argv)
    if a.table:
        rows = [r for path in a.table for r in json.load(open(path))]
        print_table(rows, a)
        return 0

    import torch

    from shapeuq.core.types import SURFACES, Context
    from shapeuq.datasets import cohort
    from shapeuq.methods.deepsdf.atlas import load_atlas
    from shapeuq.methods.deepsdf.map_method import DeepSDFMAP
    from shapeuq.metrics.geometry import surface_distances

    torch.set_num_threads(1)
    atlas = load_atlas(a.atlas)
    def map_method(prior: str):
        return DeepSDFMAP(DeepSDFMAP.make_params({"n_inits": a.inits, "steps": a.steps, "lr": a.lr, "prior": prior,
                                                  "mesh_resolution": a.resolution}))

    cases = (("all four", (0, 1, 2, 3), a.n_points, map_method(a.prior)),
             ("LV only", (0, 1), a.lv_points, map_method(a.lv_prior)))
    rows = []
    ids = a.ids.split(",") if a.ids else cohort.shape_ids(a.split)
    for sid in ids:
        k = cohort.shape_ids("all").index(sid)
        shape = cohort.get_shape(sid)
        for case, surfaces, n_points, method in cases:
            rng = np.random.default_rng(np.random.SeedSequence([2026, k, len(surfaces)]))
            obs = observation(shape, surfaces, n_points, rng)
            t0 = time.perf_counter()
            rec = method.run(obs, Context(seed=k, atlas=atlas))
            fit_s = time.perf_counter() - t0
            row = {"shape": sid, "split": cohort.split_of(sid), "kind": cohort.kind_of(sid),
                   "case": case, "fit_s": round(fit_s, 1),
                   "objective": rec.diagnostics["objective_best"]}
            for s, name in enumerate(SURFACES):
                try:
                    d = surface_distances(rec.mesh(s), shape.mesh(s), n_points=a.distance_points)
                    row[f"cd_{name}"], row[f"hd_{name}"] = d.cd, d.hd
                except ValueError as exc:  # an empty/open level set counts as a failure, reported
                    row[f"cd_{name}"] = row[f"hd_{name}"] = float("nan")
                    print(f"{sid} {case} {name}: {exc}", file=sys.stderr)
            rows.append(row)
            print(f"{sid:12s} {case:9s} fit {fit_s:5.1f} s  CD " +
                  "  ".join(f"{n} {row['cd_' + n]:.2f}" for n in SURFACES) + " mm", file=sys.stderr)
    losses = atlas.meta.get("final_losses", {})
    print(f"atlas {a.atlas}: training data RMSE {losses.get('data_rmse_mm', float('nan')):.3f} mm "
          f"({atlas.meta.get('point_evaluations', 0) / 1e6:.0f} M point evaluations, "
          f"{atlas.meta.get('train_seconds', 0):.0f} s)")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)
    print_table(rows, a)
    return 0


def print_table(rows: list[dict], a: argparse.Namespace) -> None:
    """Mean CD/HD per surface and case, one row per (heart kind, case)."""
    from shapeuq.core.types import SURFACES

    print(f"\natlas {a.atlas}: MAP ({a.inits} inits x {a.steps} Adam steps, lr {a.lr}) from {a.n_points} "
          f"noise-free points on all four surfaces (prior {a.prior}) and {a.lv_points} on the LV only (prior "
          f"{a.lv_prior}); meshes {a.resolution}^3; CD = unsquared symmetric Chamfer, HD = Hausdorff, mm, "
          "mean over hearts (NaN: no surface)")
    print(f"| hearts | case | {' | '.join('CD ' + n for n in SURFACES)} | mean CD | "
          f"{' | '.join('HD ' + n for n in SURFACES)} |")
    print("|---" * (3 + 2 * len(SURFACES)) + "|")
    groups = list(dict.fromkeys((r.get("split", "test"), r.get("kind", "healthy")) for r in rows))
    for split, kind in groups:
        for case in ("all four", "LV only"):
            sel = [r for r in rows if r["case"] == case and (r.get("split", "test"), r.get("kind", "healthy")) == (split, kind)]
            if not sel:
                continue
            cd = [np.mean([r[f"cd_{n}"] for r in sel]) for n in SURFACES]
            hd = [np.mean([r[f"hd_{n}"] for r in sel]) for n in SURFACES]
            print(f"| {len(sel)} {split} ({kind}) | {case} | {' | '.join(f'{v:.2f}' for v in cd)} | {np.mean(cd):.2f} | "
                  f"{' | '.join(f'{v:.2f}' for v in hd)} |")


if __name__ == "__main__":
    raise SystemExit(main())
