"""Estimate a suite's cost from the cell times measured in a results store.

Each planned cell is matched with measured ok rows of the same method (same experiment and label
first, then the same method anywhere). Its time is the matched rows' time per unit of work, phase
by phase (`time.<phase>_s` of the diagnostics; rows without a breakdown give fit = `runtime_s` and
the rest unscaled), times the planned cell's work:

- fit: iterations x observed points: chains x (warmup + samples) for samplers, n_maps x map_steps
  (+ samples) for Laplace, n_inits x steps for MAP fits, grid^3 for grid baselines, 1 otherwise;
- predictive: n_predictive (the posterior draws scored); mesh: (mesh resolution)^3;
- truth, metrics, scenario, overhead: as measured; a worker's imports once per worker.

NUTS trees are assumed as deep as measured (a larger `max_tree_depth` can only cost more: the
estimate says so). The wall time is a longest-first list schedule of the cells on the workers.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any, Iterable

from shapeuq.core.status import Status
from shapeuq.core.timing import PHASES

OBS_SIZE_PARAMS = ("n",)  # scenario parameters that give the number of observed points


def fit_work(method: str, params: dict[str, Any], scenario_params: dict[str, Any]) -> float:
    """Relative fit work of a cell (see the module doc); only ratios between cells of one method matter."""
    p = params or {}
    n_obs = 1.0
    for key in OBS_SIZE_PARAMS:
        if isinstance(scenario_params.get(key), (int, float)):
            n_obs = float(scenario_params[key])
    if "level" in scenario_params and isinstance(scenario_params["level"], (int, float)):
        n_obs = 20.0 * float(scenario_params["level"])  # the sparsity scenario: 20 l points
    if "chains" in p and "samples" in p:
        iters = float(p["chains"]) * (float(p.get("warmup", 0)) + float(p["samples"]))
    elif "n_maps" in p:
        iters = float(p["n_maps"]) * float(p.get("map_steps", 1)) + float(p.get("samples", 0))
    elif "n_inits" in p:
        iters = float(p["n_inits"]) * float(p.get("steps", 1))
    elif "grid" in p:
        return float(p["grid"]) ** 3
    else:
        return 1.0
    return iters * n_obs


def _resolution(metric_options: dict[str, dict[str, Any]]) -> float:
    res = [o.get("resolution") for o in (metric_options or {}).values() if isinstance(o.get("resolution"), int)]
    return float(max(res)) if res else 64.0


def phase_work(method: str, params: dict[str, Any], scenario_params: dict[str, Any],
               metric_options: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Work of each phase of a cell (relative units)."""
    n_pred = (params or {}).get("n_predictive")
    return {"fit": fit_work(method, params, scenario_params),
            "predictive": float(n_pred) if isinstance(n_pred, (int, float)) and n_pred else 1.0,
            "mesh": _resolution(metric_options) ** 3}


def measured_phases(row: dict[str, Any]) -> dict[str, float] | None:
    """Seconds per phase of a measured row, or None when it has none to offer."""
    diag = row.get("diagnostics") or {}
    # a worker's imports are paid once per worker (the schedule's start-up), not per cell
    out = {ph: float(diag[f"time.{ph}_s"]) for ph in PHASES
           if ph != "import" and isinstance(diag.get(f"time.{ph}_s"), (int, float))}
    if out:
        return out
    if row.get("runtime_s") is None:
        return None
    rest = diag.get("metrics_s")
    return {"fit": float(row["runtime_s"]), "metrics": float(rest) if isinstance(rest, (int, float)) else 0.0}


@dataclass
class CellEstimate:
    key: str
    experiment: str
    method_label: str
    seconds: float
    phases: dict[str, float]
    matched: str  # "experiment", "method" or "none"
    deeper_trees: bool = False
    timeout_s: float = math.inf


@dataclass
class Estimate:
    cells: list[CellEstimate]
    measured_rows: int
    with_breakdown: int
    notes: list[str] = field(default_factory=list)

    @property
    def total_s(self) -> float:
        return math.fsum(c.seconds for c in self.cells)

    def phase_totals(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for c in self.cells:
            for k, v in c.phases.items():
                out[k] = out.get(k, 0.0) + v
        return out

    def per_experiment(self) -> dict[str, tuple[int, float]]:
        out: dict[str, tuple[int, float]] = {}
        for c in self.cells:
            n, s = out.get(c.experiment, (0, 0.0))
            out[c.experiment] = (n + 1, s + c.seconds)
        return out


def makespan(seconds: Iterable[float], workers: int, startup_s: float = 0.0) -> float:
    """Wall time of a longest-first list schedule on `workers` (each pays `startup_s` once)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    loads = [startup_s] * workers
    heapq.heapify(loads)
    for s in sorted(seconds, reverse=True):
        heapq.heappush(loads, heapq.heappop(loads) + s)
    return max(loads) if loads else 0.0


def estimate(cells: list[Any], rows: list[dict[str, Any]]) -> Estimate:
    """Estimate every planned cell (suite `Cell`s) from measured store rows."""
    by_exp: dict[tuple[str, str], list[dict]] = {}
    by_method: dict[str, list[dict]] = {}
    usable = [r for r in rows if r.get("status") == Status.OK and measured_phases(r) is not None]
    for r in usable:
        by_exp.setdefault((r["experiment"], r["method_label"]), []).append(r)
        by_method.setdefault(r["method"], []).append(r)
    with_breakdown = sum(1 for r in usable if any(k.startswith("time.") for k in r.get("diagnostics") or {}))
    out: list[CellEstimate] = []
    for cell in cells:
        matches, how = by_exp.get((cell.experiment, cell.method_label)), "experiment"
        if not matches:
            matches, how = by_method.get(cell.method), "method"
        if not matches:
            out.append(CellEstimate(cell.key, cell.experiment, cell.method_label, 0.0, {}, "none",
                                    timeout_s=cell.timeout_s))
            continue
        target = phase_work(cell.method, cell.params, cell.scenario_params, cell.metric_options)
        sums: dict[str, float] = {}
        deeper = False
        for r in matches:
            measured = measured_phases(r) or {}
            work = phase_work(r["method"], r["params"], r["scenario_params"],
                              (r.get("definition") or {}).get("metrics") or {})
            for ph, secs in measured.items():
                ratio = target[ph] / work[ph] if ph in target and work.get(ph) else 1.0
                sums[ph] = sums.get(ph, 0.0) + secs * ratio
            depth, measured_depth = (cell.params or {}).get("max_tree_depth"), (r["params"] or {}).get("max_tree_depth")
            deeper |= isinstance(depth, int) and isinstance(measured_depth, int) and depth > measured_depth
        phases = {ph: v / len(matches) for ph, v in sums.items()}
        out.append(CellEstimate(cell.key, cell.experiment, cell.method_label, math.fsum(phases.values()), phases,
                                how, deeper, cell.timeout_s))
    return Estimate(out, len(usable), with_breakdown)


def duration(seconds: float) -> str:
    """Seconds as minutes, hours or days, whichever reads best."""
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 3600:.0f} h ({seconds / 86400:.1f} days)"


def report(est: Estimate, suite: str, worker_counts: list[int], startup_s: float) -> list[str]:
    """The estimate as text lines."""
    lines = [f"suite {suite}: {len(est.cells)} cells, estimated from {est.measured_rows} measured ok rows "
             f"({est.with_breakdown} with a per-phase breakdown)"]
    total = est.total_s
    phases = est.phase_totals()
    if total > 0:
        lines.append("cell time by phase: " + ", ".join(
            f"{k} {v / 3600:.1f} h ({100 * v / total:.0f} %)" for k, v in sorted(phases.items(), key=lambda kv: -kv[1])))
    lines.append(f"total cell time: {total / 3600:.2f} core-hours")
    for exp, (n, secs) in sorted(est.per_experiment().items()):
        lines.append(f"  {exp:<14} {n:>6} cells  {secs / 3600:8.2f} core-hours")
    for w in worker_counts:
        wall = makespan([c.seconds for c in est.cells], w, startup_s)
        lines.append(f"wall time on {w} worker{'s' if w > 1 else ''}: {duration(wall)}")
    longest = max(est.cells, key=lambda c: c.seconds, default=None)
    if longest is not None:
        lines.append(f"longest cell: {longest.seconds / 60:.1f} min ({longest.experiment}, {longest.method_label})")
    over = [c for c in est.cells if c.seconds > c.timeout_s]
    if over:
        lines.append(f"note: {len(over)} cells are estimated above their timeout_s (they would time out)")
    unmatched = sorted({(c.experiment, c.method_label) for c in est.cells if c.matched == "none"})
    if unmatched:
        lines.append(f"note: {sum(c.matched == 'none' for c in est.cells)} cells have no measured row of their "
                     "method and count as 0 s: " + ", ".join(f"{e}/{m}" for e, m in unmatched))
    borrowed = sorted({(c.experiment, c.method_label) for c in est.cells if c.matched == "method"})
    if borrowed:
        lines.append("note: estimated from the same method in other experiments: "
                     + ", ".join(f"{e}/{m}" for e, m in borrowed))
    deeper = sorted({c.method_label for c in est.cells if c.deeper_trees})
    if deeper:
        lines.append("note: a larger max_tree_depth than measured for " + ", ".join(deeper)
                     + ": NUTS trees are assumed as deep as measured, so these are lower bounds")
    return lines


def startup_seconds(rows: list[dict[str, Any]], default: float = 10.0) -> float:
    """A worker's start-up cost: the median import time of the measured first cells of workers."""
    first = sorted(float(r["diagnostics"]["time.import_s"]) for r in rows
                   if (r.get("diagnostics") or {}).get("worker_cell") == 1
                   and isinstance(r["diagnostics"].get("time.import_s"), (int, float)))
    return first[len(first) // 2] if first else default
