"""Named registries for methods, datasets, scenarios, metrics, experiments and resources.

Each layer registers its pieces with a decorator (`@method("nuts-pyro")`, `@scenario(...)`,
...). A duplicate name is an error that names both places. Discovery (importing the built-in
modules, entry points, `--plugin` modules) lives in `shapeuq.runners.discovery`.
"""

from __future__ import annotations

import difflib
import importlib.util
import inspect
from dataclasses import dataclass
from typing import Any, Callable, Iterator


class RegistryError(KeyError):
    """Unknown or duplicate registry name (str() is the plain message)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _where(obj: Any) -> str:
    try:
        return f"{inspect.getsourcefile(obj)}:{inspect.getsourcelines(obj)[1]}"
    except (TypeError, OSError):
        return getattr(obj, "__module__", "?")


class Registry:
    """A name -> object mapping that refuses duplicates and explains unknown names."""

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, Any] = {}
        self._where: dict[str, str] = {}

    def add(self, name: str, obj: Any, where: str | None = None) -> Any:
        if not isinstance(name, str) or not name:
            raise RegistryError(f"{self.kind} names must be non-empty strings, got {name!r}")
        where = where or _where(obj)
        if name in self._items:
            if self._where[name] == where:  # the same definition imported twice (e.g. reload)
                self._items[name] = obj
                return obj
            raise RegistryError(
                f"duplicate {self.kind} name {name!r}: registered at {self._where[name]} "
                f"and again at {where}; rename one of them"
            )
        self._items[name] = obj
        self._where[name] = where
        return obj

    def __call__(self, name: str) -> Callable[[Any], Any]:
        """Decorator form: `@registry("name")`."""

        def deco(obj: Any) -> Any:
            if inspect.isclass(obj) and hasattr(obj, "name"):
                obj.name = name
            return self.add(name, obj)

        return deco

    def remove(self, name: str) -> None:
        self._items.pop(name, None)
        self._where.pop(name, None)

    def get(self, name: str) -> Any:
        try:
            return self._items[name]
        except KeyError:
            close = difflib.get_close_matches(name, list(self._items), n=3)
            hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
            raise RegistryError(
                f"unknown {self.kind} {name!r}.{hint} Known: {', '.join(sorted(self._items)) or '(none)'}"
            ) from None

    def where(self, name: str) -> str:
        return self._where[name]

    def names(self) -> list[str]:
        return sorted(self._items)

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._items)


def missing_requirements(modules: tuple[str, ...]) -> list[str]:
    """The module names among `modules` that cannot be imported here (checked without importing)."""
    missing = []
    for mod in modules:
        try:
            if importlib.util.find_spec(mod) is None:
                missing.append(mod)
        except (ImportError, ValueError):
            missing.append(mod)
    return missing


@dataclass(frozen=True)
class MetricSpec:
    """A metric column: its unit and direction, used by the leaderboard for headers and ranking."""

    name: str
    unit: str
    direction: str  # "lower" | "higher" | "target:<value>" | "info"
    doc: str = ""

    def __post_init__(self) -> None:
        if self.direction not in ("lower", "higher", "info") and not self.direction.startswith("target:"):
            raise ValueError(f"metric {self.name!r}: direction must be lower, higher, info or target:<v>")

    @property
    def arrow(self) -> str:
        return {"lower": "↓", "higher": "↑", "info": ""}.get(self.direction, "→" + self.direction[7:])

    @property
    def header(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.name}{unit} {self.arrow}".strip()


METHODS = Registry("method")
DATASETS = Registry("dataset")
SCENARIOS = Registry("scenario")
METRICS = Registry("metric")  # name -> MetricSpec (one per column)
METRIC_FUNCTIONS = Registry("metric function")  # name -> fn(shape, observation, reconstruction, **opts)
EXPERIMENTS = Registry("experiment")
# name -> what a method's `needs` may name and the harness loads for it (e.g. "atlas"): a class with
# classmethods path(spec), digest(spec) and load(spec), and optionally missing(spec) (why it cannot be
# loaded, naming the command that makes it, or None; the suite asks when it loads); the spec is the
# suite's `atlas`; see `core.types.Method.needs`
RESOURCES = Registry("resource")

method = METHODS
dataset = DATASETS
scenario = SCENARIOS
experiment = EXPERIMENTS
resource = RESOURCES


def metric(name: str, columns: list[MetricSpec]) -> Callable[[Callable], Callable]:
    """Register a metric function and the columns it returns.

    The function is `fn(shape, observation, reconstruction, **options) -> {column: float}`.
    """

    def deco(fn: Callable) -> Callable:
        where = _where(fn)
        for spec in columns:
            METRICS.add(spec.name, spec, where=f"{where} ({spec.name})")
        fn.columns = tuple(columns)  # type: ignore[attr-defined]
        return METRIC_FUNCTIONS.add(name, fn, where=where)

    return deco
