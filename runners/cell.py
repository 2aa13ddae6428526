"""Run one cell inside a worker process: shape -> observation -> fit -> metrics -> result dict.

The result is a plain dict (picklable, arrays only under "artifacts") that the parent process
writes to the store. Every random choice derives from the cell (see `Cell.observation_rng`
and `Cell.method_seed`), so a cell gives the same numbers wherever it runs.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import math
import re
import socket
import sys
import time
import traceback
from typing import Any

import numpy as np

from shapeuq.core import registry as core
from shapeuq.core import timing
from shapeuq.core.types import Context, MethodUnavailable, ObservationError
from shapeuq.metrics.geometry import EmptyMeshError
from shapeuq.runners import registry as discovery
from shapeuq.runners.suite import Cell

# distribution name of each top-level module whose version goes into a row (when it was used)
PACKAGES = {"shapeuq": "shapeuq", "numpy": "numpy", "scipy": "scipy", "torch": "torch",
            "pyro": "pyro-ppl", "jax": "jax", "numpyro": "numpyro", "arviz": "arviz",
            "open3d": "open3d", "trimesh": "trimesh", "skimage": "scikit-image"}
_ATLASES: dict[str, Any] = {}


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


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


def _load_atlas(name: str) -> Any:
    if name not in _ATLASES:
        from shapeuq.methods.deepsdf.atlas import load_atlas

        _ATLASES[name] = load_atlas(name)
    return _ATLASES[name]


def prepare(cell: Cell) -> None:
    """Import the modules that registered the cell's pieces, then pin threads."""
    for mod in cell.modules:
        discovery.import_module(mod, strict=True)
    pin_threads()


def base_result(cell: Cell, status: str, error: str | None = None, **extra: Any) -> dict[str, Any]:
    """A result dict with no metrics (used for failures decided by the parent, too)."""
    result = {"key": cell.key, "status": status, "metrics": {}, "diagnostics": {}, "artifacts": {},
              "runtime_s": None, "error": error, "versions": {"method": cell.method_version},
              "host": socket.gethostname(), "started_at": now(), "finished_at": now()}
    result.update(extra)
    return result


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


def run_cell(cell: Cell, import_s: float = 0.0) -> dict[str, Any]:
    """Run the cell and return its result; exceptions become `failed` with the traceback.

    The diagnostics of a finished cell hold its time breakdown (`time.<phase>_s`, see
    `shapeuq.core.timing`); `import_s` is the worker's import time for the cell before this call
    (`time.import_s`).
    """
    started = now()
    result = base_result(cell, "failed", started_at=started)
    clock = timing.start()
    clock.add("import", import_s)
    try:
        prepare(cell)
        reset_peak_rss()
        with timing.phase("truth"):
            shape = _time_truth(core.DATASETS.get(cell.dataset).load(cell.shape))
        with timing.phase("scenario"):
            observation = core.SCENARIOS.get(cell.scenario)(shape, cell.observation_rng(), **cell.scenario_params)
        cls = core.METHODS.get(cell.method)
        method = cls(cls.make_params(cell.params))
        try:
            context = Context(
                seed=cell.method_seed(), threads=1, time_budget_s=cell.timeout_s,
                atlas=_load_atlas(cell.atlas) if "atlas" in cls.needs else None,
                truth=shape if "truth" in cls.needs else None,
            )
            method.check(observation, context)
        except (ObservationError, MethodUnavailable) as exc:
            result.update(status="skipped", error=f"{type(exc).__name__}: {exc}")
            return result
        t0 = time.perf_counter()
        with timing.phase("fit"):
            reconstruction = method.fit(observation, context)
        runtime = time.perf_counter() - t0
        # the harness's own measurements join the diagnostics before scoring, so `cost` sees them
        reconstruction.diagnostics.update(runtime_s=runtime, peak_rss_mb=peak_rss_mb())
        t1 = time.perf_counter()
        metrics: dict[str, float] = {}
        metric_arrays: dict[str, np.ndarray] = {}
        metric_errors: dict[str, str] = {}
        for name in cell.metrics:
            fn = core.METRIC_FUNCTIONS.get(name)
            try:
                with timing.phase("metrics"):
                    values = fn(shape, observation, reconstruction, **cell.metric_options.get(name, {}))
            except ObservationError:
                continue  # surface not covered: its columns stay missing
            except EmptyMeshError as exc:  # the method produced no surface: say so, score the rest
                metric_errors[name] = str(exc)[:400]
                continue
            for col, val in values.items():
                if val is None:
                    continue
                if isinstance(val, np.ndarray) and val.ndim > 0:  # per-point arrays go to the artifacts
                    metric_arrays[col] = val
                    continue
                val = float(val)
                if not math.isfinite(val):  # NaN or inf: a broken predictive, never a score
                    raise ValueError(f"returned {_nonfinite(val)} in metric column {col!r} of metric function "
                                     f"{name!r}; scores must be finite (check the predictive mean and std "
                                     f"of method {cell.method!r})")
                metrics[col] = val
        diagnostics = {k: _scalar(v) for k, v in reconstruction.diagnostics.items()}
        for name, val in diagnostics.items():
            if isinstance(val, float) and not math.isfinite(val):
                raise ValueError(f"returned {_nonfinite(val)} in diagnostic {name!r} of method {cell.method!r}")
        diagnostics.update(metrics_s=time.perf_counter() - t1)
        diagnostics.update(clock.diagnostics())
        diagnostics.update({f"metric_error.{name}": msg for name, msg in metric_errors.items()})
        artifacts = {k: np.asarray(v) for k, v in reconstruction.artifacts.items()}
        artifacts.update(metric_arrays)
        for name, arr in artifacts.items():
            if arr.dtype.kind not in "biufc":
                raise TypeError(f"artifact {name!r} of method {cell.method!r} has dtype {arr.dtype}; "
                                "artifacts must be numeric arrays (put other values in diagnostics)")
        result.update(status="ok", metrics=metrics, diagnostics=diagnostics, artifacts=artifacts,
                      runtime_s=runtime)
    except Exception:  # noqa: BLE001 - a failing cell is recorded, the run goes on
        result.update(status="failed", error=traceback.format_exc(limit=30))
    finally:
        timing.stop()
        result["versions"] = {"method": cell.method_version, **package_versions()}
        result["finished_at"] = now()
    return result
