"""Reference posteriors for a suite's sampler cells: long runs, keyed on the posterior, cached.

A reference run is a long, dense-metric NUTS run (8 chains x (150 + 500), warm-started) of exactly the posterior a cell samples (same
atlas, data-prior file, observation, likelihood, prior, sigma and zeta^2; `metrics.reference.
reference_key`), gated by the convergence thresholds of `metrics.convergence`. `reference_cells`
picks one cell per distinct posterior among an experiment's latent-posterior cells on the first
`shapes` hearts; `build_references` runs what the cache lacks; `accuracy` scores a cell's draws
against its reference (`metrics.reference.compare_to_reference`). Command:
`python -m shapeuq.experiments.reference_runs <suite> [--experiment samplers] [--shapes 4]`
(about 2 min per posterior on one core; `--dry-run` lists the posteriors and what is cached).
`reference_extras(experiment)` is the `Presentation.extras` that publishes every row's accuracy
against the references found under `<results>/references`, with the reference's own halves (and
those halves with their spread scaled by 0.8 and 1.25) as rows that show the test's size and power.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from shapeuq.core.registry import METHODS
from shapeuq.core.status import Status
from shapeuq.metrics.convergence import chain_diagnostics, unconverged_reason
from shapeuq.metrics.reference import ReferenceCache, compare_to_reference, observation_digest, reference_key

# NUTS started at MAPs with the Laplace covariance of the best MAP as its dense mass matrix: on these
# posteriors it reaches the convergence gate at 4 x 400 draws where the adapted dense metric does not
REFERENCE_METHOD = "nuts-numpyro-warm"
REFERENCE_PARAMS: dict[str, Any] = {"chains": 8, "warmup": 150, "samples": 500, "max_tree_depth": 8,
                                    "init": "map"}
POSTERIOR_FIELDS = ("zeta2", "prior", "sigma", "likelihood")
DEFAULT_CACHE = Path("results") / "references"
REJECT_P = 0.01  # a row is called different from its reference on a heart where the energy test's p < this
SCALES = (0.8, 1.25)  # the reference's second half with its spread scaled: rows the test must reject


def posterior_of(cell: Any) -> dict[str, Any] | None:
    """The posterior-defining parameters of a cell's method (None for a method without a latent
    posterior): zeta2 (or "inferred"), prior, sigma, likelihood, with the method's defaults filled in."""
    cls = METHODS.get(cell.method)
    fields = getattr(cls.Params, "__dataclass_fields__", {})
    if not all(f in fields for f in POSTERIOR_FIELDS) or "atlas" not in cls.needs:
        return None
    p = cls.make_params(cell.params)
    return {"zeta2": "inferred" if getattr(p, "infer_noise", False) else float(p.zeta2), "prior": p.prior,
            "sigma": p.sigma, "likelihood": p.likelihood}


def cell_reference_key(cell: Any, observation: Any) -> tuple[str, dict[str, Any]] | None:
    """(key, definition) of the posterior a cell samples, or None if it samples none."""
    from shapeuq.methods.deepsdf.prior_file import prior_digests
    from shapeuq.runners.suite import atlas_path

    post = posterior_of(cell)
    if post is None:
        return None
    return reference_key(atlas_sha256=cell.atlas_sha256, prior_sha256=prior_digests(atlas_path(cell.atlas))["prior_sha256"],
                         observation_sha256=observation_digest(observation.points, observation.surface, observation.sdf),
                         **post)


def reference_cells(cells: list[Any], experiment: str = "samplers", shapes: int = 4) -> list[tuple[str, dict, Any]]:
    """(key, definition, cell) for each distinct posterior of the experiment's latent-posterior cells
    on its first `shapes` hearts (in the suite's order)."""
    from shapeuq.runners.cell import observe

    chosen = [c for c in cells if c.experiment == experiment and posterior_of(c) is not None]
    hearts = list(dict.fromkeys(c.shape for c in chosen))[: int(shapes)]
    out: dict[str, tuple[str, dict, Any]] = {}
    for cell in (c for c in chosen if c.shape in hearts):
        key, definition = cell_reference_key(cell, observe(cell)[1])
        out.setdefault(key, (key, definition, cell))
    return list(out.values())


def run_reference(cell: Any, method: str = REFERENCE_METHOD, params: dict[str, Any] | None = None,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray | None, dict[str, Any]]:
    """(latent draws (C, N, D), zeta^2 draws or None, info) of one long run of the cell's posterior."""
    from shapeuq.core.types import Context
    from shapeuq.methods.deepsdf.atlas import load_atlas
    from shapeuq.runners.cell import observe

    post = posterior_of(cell)
    given = {k: v for k, v in post.items() if k != "zeta2"}
    given.update({"infer_noise": True} if post["zeta2"] == "inferred" else {"zeta2": post["zeta2"]})
    settings = {**(REFERENCE_PARAMS if params is None else params), **given}
    cls = METHODS.get(method)
    _, observation = observe(cell)
    t0 = time.perf_counter()
    rec = cls(cls.make_params(settings)).run(observation, Context(seed=int(seed), threads=1, atlas=load_atlas(cell.atlas)))
    draws = np.asarray(rec.artifacts["latent_samples"])
    zeta2 = rec.artifacts.get("zeta2_samples")
    gate = chain_diagnostics(draws if zeta2 is None else
                             np.concatenate([draws, np.asarray(zeta2)[..., None]], axis=-1))
    gate["divergences"] = float(rec.diagnostics.get("divergences", 0))
    reason = unconverged_reason(gate)
    info = {"method": method, "params": settings, "seconds": round(time.perf_counter() - t0, 1), **gate,
            "converged": not reason, "unconverged_reason": reason, "source_cell": cell.key}
    return draws, (None if zeta2 is None else np.asarray(zeta2)), info


def build_references(cells: list[Any], cache: ReferenceCache, *, experiment: str = "samplers", shapes: int = 4,
                     method: str = REFERENCE_METHOD, params: dict[str, Any] | None = None, dry_run: bool = False,
                     log=print) -> list[dict[str, Any]]:
    """Run every missing reference of the experiment's posteriors into the cache; one summary per posterior."""
    out = []
    for key, definition, cell in reference_cells(cells, experiment, shapes):
        entry = {"key": key, "shape": cell.shape, "method_label": cell.method_label, **definition}
        if cache.has(key) or dry_run:
            entry["status"] = "cached" if cache.has(key) else "missing"
        else:
            draws, zeta2, info = run_reference(cell, method, params)
            cache.save(key, definition, draws, info, zeta2=zeta2)
            entry["status"] = "built" if info["converged"] else f"built, unconverged: {info['unconverged_reason']}"
        log(f"{key[:12]} {cell.shape} {cell.method_label}: {entry['status']}")
        out.append(entry)
    return out


def accuracy(cell: Any, observation: Any, latent_samples: np.ndarray, cache: ReferenceCache,
             seed: int = 0) -> dict[str, Any] | None:
    """The cell's draws against its cached reference (`compare_to_reference`), or None without one.
    An unconverged reference is refused: it cannot tell a right row from a wrong one."""
    found = cell_reference_key(cell, observation)
    if found is None:
        return None
    loaded = cache.load(*found)
    if loaded is None:
        return None
    ref, info = loaded
    if not info.get("converged"):
        raise ValueError(f"the reference run {found[0][:12]} is unconverged ({info.get('unconverged_reason')}); "
                         "rebuild it longer before scoring against it")
    return compare_to_reference(ref, latent_samples, seed=seed)


def _scaled(draws: np.ndarray, factor: float) -> np.ndarray:
    """Draws with their spread about their mean scaled by `factor` (a deliberately wrong posterior)."""
    return draws.mean(axis=0) + factor * (draws - draws.mean(axis=0))


def accuracy_rows(rows: list[dict], store: Any, experiment: str) -> list[dict[str, Any]]:
    """One entry per (row label, heart) of the experiment's ok cells with posterior draws whose
    reference is cached and converged: the comparison with it (`compare_to_reference`), the zeta^2
    mean ratio when both infer it; plus, once per reference, its second half of chains against its
    first (size) and that half scaled by 0.8 and 1.25 (power)."""
    from shapeuq.runners.cell import observe
    from shapeuq.runners.cellview import cell_from_row

    cache = ReferenceCache(Path(store.root) / "references")
    ok = [r for r in rows if r["experiment"] == experiment and r["status"] == Status.OK
          and "latent_samples" in (r.get("artifacts") or {})]
    out, checked = [], set()
    for r in ok:
        cell = cell_from_row(r)
        found = cell_reference_key(cell, observe(cell)[1])
        loaded = None if found is None else cache.load(*found)
        if loaded is None or not loaded[1].get("converged"):
            continue
        (key, _), (ref, info) = found, loaded
        ref = np.asarray(ref, dtype=np.float64)
        flat = ref.reshape(-1, ref.shape[-1])
        draws = np.asarray(store.load_array(r["artifacts"]["latent_samples"]), dtype=np.float64)
        run = info.get("params", {})
        entry = {"label": r["method_label"], "shape": r["shape"], "reference": key, "runtime_s": r.get("runtime_s"),
                 "reference_run": (f"{run.get('chains')} x ({run.get('warmup')} + {run.get('samples')})",
                                   float(info["rhat_max"]), float(min(info["ess_bulk_min"], info["ess_tail_min"]))),
                 **compare_to_reference(flat, draws.reshape(-1, draws.shape[-1]))}
        ref_z = cache.load_zeta2(key) if "zeta2_samples" in r["artifacts"] else None
        if ref_z is not None:
            entry["zeta2_ratio"] = float(np.mean(store.load_array(r["artifacts"]["zeta2_samples"])) / np.mean(ref_z))
        out.append(entry)
        if key in checked:
            continue
        checked.add(key)
        half = ref.shape[0] // 2
        first, second = ref[:half].reshape(-1, ref.shape[-1]), ref[half:].reshape(-1, ref.shape[-1])
        for factor in (1.0, *SCALES):
            name = "reference: second half of its chains" + ("" if factor == 1.0 else f", spread x {factor:g}")
            out.append({"label": name, "shape": r["shape"], "reference": key, "check": True,
                        **compare_to_reference(first, _scaled(second, factor))})
    return out


def accuracy_markdown(entries: list[dict[str, Any]], experiment: str) -> list[str]:
    """The accuracy table: per row label, over hearts, the largest |mean error| (in reference sd),
    the range of std ratios along the leading directions, the median energy-test p and the hearts
    on which the test rejects (p < REJECT_P)."""
    if not entries:
        return []
    by_label: dict[str, list[dict]] = {}
    for e in entries:
        by_label.setdefault(e["label"], []).append(e)
    lines = [f"### {experiment}: accuracy against reference posteriors", "",
             "| row | hearts | max \\|mean error\\| [ref sd] | std ratio [min, max] | zeta² ratio | energy p (median) | "
             f"rejected (p < {REJECT_P:g}) | fit time [s] (median) |", "|---|---|---|---|---|---|---|---|"]
    for label, es in sorted(by_label.items(), key=lambda kv: (kv[1][0].get("check", False), kv[0])):
        z = [e["zeta2_ratio"] for e in es if "zeta2_ratio" in e]
        rejected = sum(e["energy_p"] < REJECT_P for e in es)
        times = [e["runtime_s"] for e in es if e.get("runtime_s") is not None]
        lines.append(f"| {label} | {len(es)} | {max(e['mean_error_max'] for e in es):.2f} | "
                     f"[{min(e['std_ratio_min'] for e in es):.2f}, {max(e['std_ratio_max'] for e in es):.2f}] | "
                     f"{(f'{min(z):.2f}-{max(z):.2f}' if z else '—')} | {np.median([e['energy_p'] for e in es]):.3f} | "
                     f"{rejected}/{len(es)} | {(f'{np.median(times):.1f}' if times else '—')} |")
    runs = {e["reference"]: e["reference_run"] for e in entries if "reference_run" in e}
    settings = ", ".join(sorted({s for s, _, _ in runs.values()}))
    return lines + ["", (
        f"- Accuracy: each row's latent draws against a long reference run of the same posterior ({len(runs)} "
        f"posterior{'' if len(runs) == 1 else 's'}; NUTS started at MAPs with the Laplace covariance as dense metric, chains x (warm-up + "
        f"draws) {settings}; R-hat max {max(r for _, r, _ in runs.values()):.3f}, smallest bulk or tail ESS "
        f"{min(e for _, _, e in runs.values()):.0f}; `python -m shapeuq.experiments.reference_runs SUITE`): the standardised error of the "
        "posterior mean and the ratio of posterior std's along the reference's 8 leading principal "
        "directions, and the energy distance of the reference-whitened draws with a permutation p-value "
        "(500 permutations, 400 draws a side). The reference rows split the reference's chains in two: "
        "the halves must agree (the test's size), and the second half with its spread scaled by 0.8 or "
        "1.25 must be rejected (its power). Hearts without a cached converged reference are left out.")]


def reference_extras(experiment: str):
    """A Presentation extra for `experiment`: its accuracy table below its headline table."""

    def extra(rows: list[dict], tables: dict, fig_dir: Path | None, store: Any = None) -> list[Path]:
        table = tables.get(experiment)
        if table is None or store is None:
            return []
        table.extra.extend(accuracy_markdown(accuracy_rows(rows, store, experiment), experiment))
        return []

    extra.__name__ = extra.__qualname__ = f"reference_extras_{experiment}"
    return extra


def main(argv: list[str] | None = None) -> int:
    """Build (or list, with --dry-run) the reference posteriors of a suite's experiment."""
    from shapeuq.runners.discovery import discover
    from shapeuq.runners.suite import load_suite

    ap = argparse.ArgumentParser(prog="reference_runs", description=main.__doc__)
    ap.add_argument("suite", help="suite name or TOML path")
    ap.add_argument("--experiment", default="samplers")
    ap.add_argument("--shapes", type=int, default=4, help="hearts (the experiment's first n)")
    ap.add_argument("--cache", default=str(DEFAULT_CACHE), help="folder of the reference draws")
    ap.add_argument("--dry-run", action="store_true", help="list the posteriors and what is cached, run nothing")
    args = ap.parse_args(argv)
    discover()
    suite = load_suite(args.suite)
    build_references(suite.cells, ReferenceCache(args.cache), experiment=args.experiment, shapes=args.shapes,
                     dry_run=args.dry_run)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
