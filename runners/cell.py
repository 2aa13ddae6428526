"""Run one cell inside a worker process: shape -> observation -> fit -> metrics -> CellResult.

`run_cell` takes the steps `observe`, `build`, `fit`, `score` and `assemble`; its result is a
`CellResult` (picklable, arrays only under `artifacts`) that the parent process writes to the
store. Every random choice derives from the cell (see `Cell.observation_rng` and
`Cell.method_seed`), so a cell gives the same numbers wherever it runs.
"""

from __future__ import annotations

import importlib.metadata
import math
import re
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapeuq.core import registry as core
from shapeuq.core import timing
from shapeuq.core.status import Status
from shapeuq.core.types import Context, Method, MethodUnavailable, Observation, ObservationError, Reconstruction
from shapeuq.metrics.convergence import unconverged_reason
from shapeuq.metrics.geometry import EmptyMeshError
from shapeuq.runners import discovery
from shapeuq.runners.result import CellResult, now
from shapeuq.runners.suite import Cell

# distribution name of each top-level module whose version goes into a row (when it was used)
PACKAGES = {"shapeuq": "shapeuq", "numpy": "numpy", "scipy": "scipy", "torch": "torch",
            "pyro": "pyro-ppl", "jax": "jax", "numpyro": "numpyro", "arviz": "arviz",
            "open3d": "open3d", "trimesh": "trimesh", "skimage": "scikit-image"}
_RESOURCES: dict[tuple[str, str], Any] = {}  # (resource, spec) -> loaded object, kept by the worker across cells


def package_versions() -> dict[str, str]:
    """Versions of the packages this process has imported (from PACKAGES)."""
    out = {}
    for mod, dist in PACKAGES.items():
        if mod in sys.modules:
            try:
                out[dist] = importlib.metadata.version(dist)
            except importlib.metadata.PackageNotFoundError:
                continue
    return out


def reset_peak_rss() -> None:
    """Reset the kernel's peak-RSS counter (Linux) so that the next reading is this cell's peak."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        return


def peak_rss_mb() -> float:
    """Peak resident memory in MB since the last reset (VmHWM), or the process lifetime peak."""
    try:
        with open("/proc/self/status") as fh:
            match = re.search(r"VmHWM:\s+(\d+)\s+kB", fh.read())
        if match:
            return int(match.group(1)) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def pin_threads() -> None:
    """One thread for torch (when loaded); env vars already pin BLAS, OpenMP and XLA."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def _scalar(val: Any) -> Any:
    if isinstance(val, np.generic):
        val = val.item()
    if isinstance(val, (bool, int, float, str)) or val is None:
        return val
    if isinstance(val, (list, tuple)) and all(isinstance(v, (bool, int, float, str)) for v in val):
        return list(val)
    return str(val)


def _nonfinite(val: float) -> str:
    return "NaN" if math.isnan(val) else str(val)


def load_resource(name: str, spec: str) -> Any:
    """A registered resource (`core.registry.RESOURCES`, e.g. the atlas), loaded once per worker and spec."""
    if (name, spec) not in _RESOURCES:
        _RESOURCES[name, spec] = core.RESOURCES.get(name).load(spec)
    return _RESOURCES[name, spec]


def prepare(cell: Cell) -> None:
    """Import the modules that registered the cell's pieces, then pin threads."""
    for mod in cell.modules:
        discovery.import_module(mod, strict=True)
    pin_threads()


class Refused(ValueError):
    """The method refused the cell before any work (ObservationError or MethodUnavailable, named in
    the message): the cell is `skipped` with this reason. `observation`: the method's check refused
    the observation itself, so the same cell is refused again (a resume keeps the skip)."""

    def __init__(self, message: str, observation: bool = False):
        super().__init__(message)
        self.observation = observation


@dataclass
class Scores:
    """What the metric functions returned for a cell: scalar columns, per-point arrays, and the
    reason of each function that found no surface to score (EmptyMeshError)."""

    metrics: dict[str, float] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)


def _time_truth(shape: Any) -> Any:
    """Charge the shape's exact-SDF queries to the `truth` phase (wherever they are made)."""
    for name in ("sdf", "sdf_all"):
        fn = getattr(shape, name, None)
        if callable(fn):
            try:
                setattr(shape, name, timing.timed("truth")(fn))
            except (AttributeError, TypeError):  # a frozen or slotted shape: its queries stay uncharged
                return shape
    return shape


def observe(cell: Cell) -> tuple[Any, Observation]:
    """The cell's true shape and the observation its scenario draws from it (`observation_rng`)."""
    with timing.phase("truth"):
        shape = _time_truth(core.DATASETS.get(cell.dataset).load(cell.shape))
    with timing.phase("scenario"):
        observation = core.SCENARIOS.get(cell.scenario)(shape, cell.observation_rng(), **cell.scenario_params)
    return shape, observation


def build(cell: Cell, shape: Any) -> tuple[Method, Context]:
    """The cell's method with its parameters (coerced and checked once), and its context: the seed,
    the resources it needs with these parameters (`Method.needs_for`; each resource's spec is the
    suite's `cell.atlas`; loaded once per worker) and the truth when it needs it. A resource that
    cannot be loaded (MethodUnavailable, e.g. an atlas not trained yet) raises `Refused`."""
    cls = core.METHODS.get(cell.method)
    method = cls(cls.make_params(cell.params))
    needs = cls.needs_for(cell.params)
    try:
        resources = {n: load_resource(n, cell.atlas) for n in sorted(needs) if n in core.RESOURCES}
    except (ObservationError, MethodUnavailable) as exc:
        raise Refused(f"{type(exc).__name__}: {exc}") from None
    context = Context(seed=cell.method_seed(), threads=1, truth=shape if "truth" in needs else None, **resources)
    return method, context


def fit(method: Method, observation: Observation, context: Context) -> tuple[Reconstruction, float]:
    """`method.run` (check, fit, validate the reconstruction) in the `fit` phase; return the
    reconstruction and its wall time. A refusal (ObservationError or MethodUnavailable, which only
    the check raises, before any work) raises `Refused`; any other error propagates."""
    t0 = time.perf_counter()
    try:
        with timing.phase("fit"):
            reconstruction = method.run(observation, context)
    except (ObservationError, MethodUnavailable) as exc:
        raise Refused(f"{type(exc).__name__}: {exc}", observation=isinstance(exc, ObservationError)) from None
    return reconstruction, time.perf_counter() - t0


def score(cell: Cell, shape: Any, observation: Observation, reconstruction: Reconstruction) -> Scores:
    """Run the cell's metric functions. A function that raises ObservationError leaves its columns
    missing (surface not covered); EmptyMeshError is recorded and the rest are scored; a non-finite
    score raises (a broken predictive, never a score)."""
    scores = Scores()
    for name in cell.metrics:
        fn = core.METRIC_FUNCTIONS.get(name)
        try:
            with timing.phase("metrics"):
                values = fn(shape, observation, reconstruction, **cell.metric_options.get(name, {}))
        except ObservationError:
            continue
        except EmptyMeshError as exc:
            scores.errors[name] = str(exc)[:400]
            continue
        for col, val in values.items():
            if val is None:
                continue
            if isinstance(val, np.ndarray) and val.ndim > 0:  # per-point arrays go to the artifacts
                scores.arrays[col] = val
                continue
            val = float(val)
            if not math.isfinite(val):
                raise ValueError(f"returned {_nonfinite(val)} in metric column {col!r} of metric function "
                                 f"{name!r}; scores must be finite (check the predictive mean and std "
                                 f"of method {cell.method!r})")
            scores.metrics[col] = val
    return scores


def unscored_reason(scores: Scores) -> str:
    """Why a fitted cell has no score: each metric function's cause, or that none applies."""
    if not scores.errors:
        return "no metric function applies to this reconstruction (each found its surfaces not covered)"
    return "no metric scored the reconstruction: " + "; ".join(f"{n}: {m}" for n, m in sorted(scores.errors.items()))


def assemble(cell: Cell, reconstruction: Reconstruction, scores: Scores,
             extra: dict[str, Any]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The row's diagnostics (the method's scalars, then `extra` from the harness, then each metric
    function's EmptyMeshError) and artifacts (the method's arrays, then the metrics' per-point
    arrays); a non-finite diagnostic or a non-numeric artifact raises."""
    diagnostics = {k: _scalar(v) for k, v in reconstruction.diagnostics.items()}
    for name, val in diagnostics.items():
        if isinstance(val, float) and not math.isfinite(val):
            raise ValueError(f"returned {_nonfinite(val)} in diagnostic {name!r} of method {cell.method!r}")
    diagnostics.update(extra)
    diagnostics.update({f"metric_error.{name}": msg for name, msg in scores.errors.items()})
    if scores.metrics.get("converged") == 0.0:  # an MCMC cell that misses the gate: stored ok, marked
        diagnostics["unconverged"] = unconverged_reason(scores.metrics)
    artifacts = {k: np.asarray(v) for k, v in reconstruction.artifacts.items()}
    artifacts.update(scores.arrays)
    for name, arr in artifacts.items():
        if arr.dtype.kind not in "biufc":
            raise TypeError(f"artifact {name!r} of method {cell.method!r} has dtype {arr.dtype}; "
                            "artifacts must be numeric arrays (put other values in diagnostics)")
    return diagnostics, artifacts


def run_cell(cell: Cell, import_s: float = 0.0) -> CellResult:
    """Run the cell and return its result; exceptions become `failed` with the traceback.

    The diagnostics of a finished cell hold its time breakdown (`time.<phase>_s`, see
    `shapeuq.core.timing`); `import_s` is the worker's import time for the cell before this call
    (`time.import_s`).
    """
    result = CellResult.empty(cell, Status.FAILED)
    clock = timing.start()
    clock.add("import", import_s)
    try:
        prepare(cell)
        reset_peak_rss()
        shape, observation = observe(cell)
        method, context = build(cell, shape)
        reconstruction, runtime = fit(method, observation, context)
        # the harness's own measurements join the diagnostics before scoring, so `cost` sees them
        reconstruction.diagnostics.update(runtime_s=runtime, peak_rss_mb=peak_rss_mb())
        t0 = time.perf_counter()
        scores = score(cell, shape, observation, reconstruction)
        extra = {"metrics_s": time.perf_counter() - t0, **clock.diagnostics()}
        result.diagnostics, result.artifacts = assemble(cell, reconstruction, scores, extra)
        result.status, result.metrics, result.runtime_s = Status.OK, scores.metrics, runtime
        if cell.metrics and not scores.metrics:
            result.status, result.error = Status.UNSCORED, unscored_reason(scores)
    except Refused as exc:
        result.status, result.error = Status.SKIPPED, str(exc)
        if exc.observation:
            result.diagnostics = {"refusal": "observation"}
    except (Exception, SystemExit):  # noqa: BLE001 - a failing cell is recorded, the run goes on (sys.exit in a method too)
        result.status, result.error = Status.FAILED, traceback.format_exc(limit=30)
    finally:
        timing.stop()
        result.versions = {"method": cell.method_version, **package_versions()}
        result.finished_at = now()
    return result
