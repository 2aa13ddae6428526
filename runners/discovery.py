"""Discovery: fill the core registries from built-in modules, entry points and `--plugin` modules.

`discover()` imports every built-in module (the lower layers' modules of BUILTIN_MODULES and
every module of the experiments package, EXPERIMENT_PACKAGE, so that a new experiment is found
without an edit here), the entry points of group `shapeuq.methods` and any `--plugin` module names. A module that is missing or fails to import is reported as
unavailable with its reason instead of breaking the CLI; a method whose `requires` modules
are missing is listed as unavailable too. `origin(kind, name)` tells which module registered
a name, so that a worker process imports only what a cell needs.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import pkgutil
import sys
import traceback
from dataclasses import dataclass, field

from shapeuq.core import registry as core

BUILTIN_MODULES: tuple[str, ...] = (
    "shapeuq.datasets.cohort",
    "shapeuq.datasets.scenarios",
    "shapeuq.metrics.geometry",
    "shapeuq.metrics.calibration",
    "shapeuq.metrics.localisation",
    "shapeuq.metrics.sampling",
    "shapeuq.metrics.certainty",
    "shapeuq.metrics.control",
    "shapeuq.metrics.misfit_data",
    "shapeuq.metrics.volumes",
    "shapeuq.methods.references",
    "shapeuq.methods.deepsdf.map_method",
    "shapeuq.methods.laplace",
    "shapeuq.methods.calibrated",
    "shapeuq.methods.mcmc_pyro",
    "shapeuq.methods.mcmc_numpyro",
    "shapeuq.methods.baselines.spsr",
    "shapeuq.methods.baselines.bssd",
    "shapeuq.methods.baselines.geospsr",
    "shapeuq.methods.deepsdf.draws",
    "shapeuq.methods.deepsdf.resources",
)
#: discovery imports every module of this package (the layer above the runners: named, never imported here)
EXPERIMENT_PACKAGE = "shapeuq.experiments"
ENTRY_POINT_GROUP = "shapeuq.methods"

KINDS: dict[str, core.Registry] = {
    "methods": core.METHODS,
    "datasets": core.DATASETS,
    "scenarios": core.SCENARIOS,
    "metrics": core.METRIC_FUNCTIONS,
    "experiments": core.EXPERIMENTS,
    "resources": core.RESOURCES,
}


@dataclass
class Discovery:
    """What `discover()` found: modules that failed, and which module registered each name."""

    failed_modules: dict[str, str] = field(default_factory=dict)  # module -> reason
    origins: dict[tuple[str, str], str] = field(default_factory=dict)  # (kind, name) -> module
    imported: list[str] = field(default_factory=list)


_STATE = Discovery()


def _snapshot() -> dict[str, set[str]]:
    return {kind: set(reg.names()) for kind, reg in KINDS.items()}


def _reason(exc: BaseException) -> str:
    if isinstance(exc, ModuleNotFoundError):
        return f"module not found: {exc.name}"
    last = traceback.format_exception_only(type(exc), exc)[-1].strip()
    return last


def import_module(module: str, *, strict: bool = False) -> bool:
    """Import one module and record what it registered; a failure is recorded (or raised if strict)."""
    if module in _STATE.imported:
        return True
    before = _snapshot()
    try:
        importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - any failure makes the module unavailable
        if strict:
            raise
        _STATE.failed_modules[module] = _reason(exc)
        return False
    _STATE.failed_modules.pop(module, None)
    _STATE.imported.append(module)
    for kind, names in _snapshot().items():
        for name in names - before[kind]:
            _STATE.origins.setdefault((kind, name), module)
    return True


def discover(plugins: tuple[str, ...] | list[str] = (), *, builtins: bool = True) -> Discovery:
    """Import built-in modules, entry-point plugins and `plugins` (module names); idempotent.

    A `--plugin` module that fails to import is an error (the user asked for it by name);
    built-in modules and entry points that fail are recorded as unavailable.
    """
    if builtins:
        for mod in BUILTIN_MODULES:
            import_module(mod)
        discover_experiments()
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        key = f"{ep.value} (entry point {ep.name!r})"
        if ep.module in _STATE.imported:
            continue
        before = _snapshot()
        try:
            ep.load()
        except Exception as exc:  # noqa: BLE001
            _STATE.failed_modules[key] = _reason(exc)
            continue
        _STATE.imported.append(ep.module)
        for kind, names in _snapshot().items():
            for name in names - before[kind]:
                _STATE.origins.setdefault((kind, name), ep.module)
    if plugins and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # `--plugin my_methods` finds my_methods.py in the working directory
    for mod in plugins:
        try:
            import_module(mod, strict=True)
        except Exception as exc:
            raise ImportError(
                f"--plugin {mod!r} could not be imported: {_reason(exc)}; "
                "give an importable module name (its folder must be on PYTHONPATH)"
            ) from exc
    return _STATE


def experiment_modules() -> list[str]:
    """The modules of EXPERIMENT_PACKAGE, sorted by name."""
    spec = importlib.util.find_spec(EXPERIMENT_PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        return []
    return sorted(f"{EXPERIMENT_PACKAGE}.{m.name}" for m in pkgutil.iter_modules(spec.submodule_search_locations))


def discover_experiments() -> None:
    """Import every module of the experiments package (idempotent; a failure is recorded as unavailable)."""
    for mod in experiment_modules():
        import_module(mod)


def origin(kind: str, name: str) -> str:
    """The module that registered `name` in registry `kind` (falls back to the object's module)."""
    found = _STATE.origins.get((kind, name))
    if found:
        return found
    obj = KINDS[kind].get(name)
    return getattr(obj, "__module__", None) or type(obj).__module__


def method_unavailable(name: str) -> str | None:
    """Why method `name` cannot run here (missing `requires` modules), or None if it can."""
    cls = core.METHODS.get(name)
    missing = core.missing_requirements(tuple(cls.requires))
    if missing:
        return f"missing optional dependency: {', '.join(missing)} (pip install it to enable {name!r})"
    return None


def listing(kind: str) -> list[tuple[str, str, str]]:
    """(name, status, detail) rows for `shapeuq list KIND`; status is 'ok' or 'unavailable'."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; choose one of {', '.join(KINDS)}")
    reg = KINDS[kind]
    rows = []
    for name in reg.names():
        obj = reg.get(name)
        text = getattr(obj, "description", "") or obj.__doc__ or ""
        detail = text.strip().splitlines()[0] if text.strip() else ""
        status = "ok"
        if kind == "methods":
            why = method_unavailable(name)
            if why:
                status, detail = "unavailable", why
            elif obj.reference:
                detail = f"(reference) {detail}"
        rows.append((name, status, detail))
    if kind == "methods":
        method_modules = [m for m in _STATE.failed_modules if ".methods." in m or "entry point" in m]
        for mod in sorted(method_modules):
            rows.append((mod, "unavailable", _STATE.failed_modules[mod]))
    return rows
