"""One cell of the store, looked at closely: its text report, and its refit.

The store keeps a cell's scores, diagnostics and arrays, not its reconstruction. A picture of it
(`publisher.surface_maps`) is therefore drawn from a refit: the cell is rebuilt from its stored definition (same dataset,
shape, scenario, seeds and method parameters), its observation redrawn from the cell's seed and
its method fitted again in this process. Same seed, same numbers up to thread-count effects
(the run used one thread per cell; a refit may use more), which `rebuild` reports.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from shapeuq.core.status import Status
from shapeuq.runners.suite import Cell


def find_row(store: Any, key: str) -> dict[str, Any]:
    """The row whose key is `key` or starts with it (at least 6 characters, unique)."""
    if len(key) < 6:
        raise ValueError(f"cell key {key!r} is too short; give at least 6 characters of the key "
                         "(`shapeuq status --failed` and `shapeuq export` list the keys)")
    rows = [r for r in store.rows() if r["key"].startswith(key)]
    if not rows:
        raise ValueError(f"no cell with key {key!r} in {store.path}; `shapeuq status --failed` or "
                         "`shapeuq export` list the keys of the planned cells")
    if len(rows) > 1:
        raise ValueError(f"cell key {key!r} matches {len(rows)} cells ({', '.join(r['key'][:12] for r in rows[:5])}"
                         "...); give more characters")
    return rows[0]


def cell_from_row(row: dict[str, Any], timeout_s: float = 3600.0) -> Cell:
    """The Cell that produced a stored row, rebuilt from its definition; its key must match."""
    d = row.get("definition") or {}
    if not d:
        raise ValueError(f"cell {row['key'][:12]} was written by an older shapeuq that did not store its "
                         "definition; run its suite again with --fresh to store it")
    cell = Cell(suite=row["suite"], experiment=d["experiment"], method=d["method"], method_label=row["method_label"],
                params=d["params"], method_version=d["method_version"], dataset=d["dataset"], shape=d["shape"],
                scenario=d["scenario"], scenario_label=row["scenario_label"], scenario_params=d["scenario_params"],
                repetition=d["repetition"], seed=d["seed"], atlas=d["atlas"], timeout_s=timeout_s,
                metrics=tuple(d["metrics"]), metric_options=d["metrics"], modules=(), reference=row["reference"],
                atlas_sha256=d.get("atlas_sha256", ""), dataset_version=d.get("dataset_version", "unversioned"),
                inputs=d.get("inputs", {}))
    cell = cell.with_key()
    if cell.key != row["key"]:
        raise ValueError(f"cell {row['key'][:12]}: its stored definition gives key {cell.key[:12]}; the store "
                         "was written by another shapeuq version, run the suite again to refresh it")
    return cell


def report(row: dict[str, Any], columns: dict[str, dict] | None = None) -> list[str]:
    """The cell as text: identity, parameters, status, reason or traceback, metrics, diagnostics, artifacts."""
    columns = columns or {}
    lines = [f"cell {row['key']}",
             f"  suite {row['suite']}, experiment {row['experiment']}, method {row['method_label']} "
             f"({row['method']}), shape {row['shape']}, scenario {row['scenario_label']}, repetition {row['repetition']}",
             f"  status: {row['status']}" + (f" after {row['runtime_s']:.2f} s" if row["runtime_s"] else "")
             + (f" on {row['host']}" if row.get("host") else "")
             + (f", {row['started_at']} .. {row['finished_at']}" if row.get("started_at") else "")]
    lines.append("  method parameters: " + (json.dumps(row["params"], sort_keys=True) if row["params"] else "(none)"))
    lines.append("  scenario parameters: " + (json.dumps(row["scenario_params"], sort_keys=True)
                                              if row["scenario_params"] else "(none)"))
    if row["error"]:
        lines.append("  reason:" if row["status"] != Status.FAILED or "Traceback" not in row["error"] else "  traceback:")
        lines += ["    " + ln for ln in row["error"].rstrip().splitlines()]
    errors = {k[len("metric_error."):]: v for k, v in row["diagnostics"].items() if k.startswith("metric_error.")}
    for name, msg in sorted(errors.items()):
        lines.append(f"  metric {name} not scored: {msg}")
    if row["metrics"]:
        lines.append(f"  metrics ({len(row['metrics'])}):")
        for name, val in sorted(row["metrics"].items()):
            unit = (columns.get(name) or {}).get("unit") or ""
            lines.append(f"    {name:<28} {val:.6g}" + (f" {unit}" if unit else ""))
    diag = {k: v for k, v in row["diagnostics"].items() if not k.startswith("metric_error.")}
    if diag:
        lines.append(f"  diagnostics ({len(diag)}):")
        lines += [f"    {k:<28} {v}" for k, v in sorted(diag.items())]
    if row["artifacts"]:
        lines.append(f"  artifacts ({len(row['artifacts'])}, arrays in the store):")
        lines += [f"    {k:<28} {v}" for k, v in sorted(row["artifacts"].items())]
    return lines


def rebuild(cell: Cell, shape_id: str | None = None) -> tuple[Any, Any, Any, dict[str, Any]]:
    """Refit a cell: (shape, observation, reconstruction, info). `shape_id` refits the same cell
    definition on another heart of the dataset (e.g. a pathological one), with that heart's observation."""
    import dataclasses

    from shapeuq.runners.cell import build, fit, observe, pin_threads

    if shape_id is not None and shape_id != cell.shape:
        cell = dataclasses.replace(cell, shape=shape_id).with_key()
    pin_threads()
    shape, observation = observe(cell)
    method, context = build(cell, shape)
    reconstruction, fit_s = fit(method, observation, context)
    return shape, observation, reconstruction, {"fit_s": fit_s, "key": cell.key}


# a cell's arrays as ArviZ names them: posterior variables, and per-draw sampler statistics
POSTERIOR_ARRAYS = {"latent_samples": "z", "zeta2_samples": "zeta2"}
SAMPLE_STATS_ARRAYS = {"num_steps": "n_steps", "tree_depth": "tree_depth", "divergent": "diverging"}


def inference_data(row: dict[str, Any], load_array: Any) -> Any:
    """The cell's posterior draws (`z`: latent_samples (chains, draws, D); `zeta2` when inferred) and
    per-draw sampler statistics (`n_steps`, `tree_depth`, `diverging`) as ArviZ InferenceData, so
    that `az.summary`, `az.plot_trace` or `az.plot_rank` work on any sampled cell. `load_array`
    reads an artifact's array from its digest (`Store.load_array`)."""
    import arviz as az

    where = f"cell {row['key'][:12]} ({row['method_label']} on {row['shape']})"
    arrays = {name: np.asarray(load_array(row["artifacts"][name])) for name in
              (*POSTERIOR_ARRAYS, *SAMPLE_STATS_ARRAYS) if name in row["artifacts"]}
    if "latent_samples" not in arrays:
        raise ValueError(f"{where} stored no posterior draws (artifacts: {', '.join(sorted(row['artifacts'])) or 'none'}; "
                         f"status {row['status']}); --arviz needs a cell of a method that samples a posterior")
    latent = arrays["latent_samples"]
    if latent.ndim != 3:
        raise ValueError(f"{where}: latent_samples has shape {latent.shape}, expected (chains, draws, D)")
    chains_draws = latent.shape[:2]
    posterior = {"z": latent}
    stats = {}
    for name, arr in arrays.items():
        target = posterior if name in POSTERIOR_ARRAYS else stats
        if name == "latent_samples":
            continue
        if arr.shape != chains_draws:
            raise ValueError(f"{where}: artifact {name} has shape {arr.shape}, expected (chains, draws) = {chains_draws}")
        target[(POSTERIOR_ARRAYS | SAMPLE_STATS_ARRAYS)[name]] = arr
    attrs = {"shapeuq_cell": row["key"], "suite": row["suite"], "experiment": row["experiment"],
             "method": row["method"], "method_label": row["method_label"], "shape": row["shape"],
             "scenario": row["scenario_label"], "repetition": int(row["repetition"])}
    return az.from_dict(posterior=posterior, sample_stats=stats or None, dims={"z": ["latent_dim"]},
                        coords={"latent_dim": np.arange(latent.shape[2])}, posterior_attrs=attrs,
                        sample_stats_attrs=attrs if stats else None)


def write_inference_data(row: dict[str, Any], load_array: Any, path: Any) -> Any:
    """Write the cell's InferenceData (`inference_data`) to a netCDF file; returns the path."""
    from pathlib import Path

    path = Path(path)
    if path.suffix != ".nc":
        raise ValueError(f"--arviz {path}: give a .nc file (netCDF, what az.from_netcdf reads)")
    path.parent.mkdir(parents=True, exist_ok=True)
    inference_data(row, load_array).to_netcdf(str(path))
    return path
