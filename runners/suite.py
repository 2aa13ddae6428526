"""Suites: TOML files that define a grid of cells, validated against the registries, and the plan.

Schema (every key checked; unknown keys, names and bad values name the file, key and the
allowed values)::

    name = "smoke"            description = "..."     seed = 0     atlas = "default"
    [defaults]                # timeout_s, repetitions, dataset, shapes (list of ids or a split)
    [experiments.<experiment>]            # optional shapes, repetitions, timeout_s, dataset
    [[experiments.<experiment>.methods]]  # method, label, params = {...}, sweep = {param = [...]}, timeout_s
    [[experiments.<experiment>.scenarios]]# scenario, label, params = {...}, sweep = {...}

A cell is (experiment, method + params, shape, scenario + params, repetition); its key is a
sha256 over the canonical JSON of its definition: all of that, the seed, the method's code
version, the dataset's version, the metric functions with their options (defaults filled in),
and the atlas name with the sha256 of its checkpoint file, so that changing any of them
recomputes the cell instead of reusing an old row. Method and scenario parameters are checked by
the one coercer of `core.params` (a method's declared `Params`, a scenario's keyword defaults and
its `@constraints`).
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import inspect
import itertools
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shapeuq.core import registry as core
from shapeuq.core.params import ParamError, coerce, function_specs, key_values
from shapeuq.runners import discovery

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SUITES_DIR = Path(__file__).resolve().parents[1] / "suites"  # suites/ at the repository root
BUILTIN_NEEDS = ("normals", "truth")  # what a method's `needs` may name besides registered resources
SPLITS = ("train", "test", "all")  # a dataset may declare its own with a `split_names` attribute
TOP_KEYS = ("name", "description", "seed", "atlas", "defaults", "experiments")
DEFAULT_KEYS = ("timeout_s", "repetitions", "dataset", "shapes")
EXPERIMENT_KEYS = ("shapes", "repetitions", "timeout_s", "dataset", "methods", "scenarios")
ENTRY_KEYS = {"methods": ("method", "label", "params", "sweep", "timeout_s"),
              "scenarios": ("scenario", "label", "params", "sweep")}


class SuiteError(ValueError):
    """A suite file is invalid; the message names the file, the key and the allowed values."""


def canonical_json(obj: Any) -> str:
    """Stable JSON (sorted keys, no spaces; tuples as lists, numpy scalars as numbers)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_jsonable)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"value {obj!r} of type {type(obj).__name__} cannot go into a cell definition")


def _digest_words(text: str) -> list[int]:
    digest = hashlib.sha256(text.encode()).digest()
    return [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]


@dataclass(frozen=True)
class Cell:
    """Everything a worker needs to run one cell (picklable); `key` identifies it in the store."""

    suite: str
    experiment: str
    method: str
    method_label: str
    params: dict[str, Any]
    method_version: str
    dataset: str
    shape: str
    scenario: str
    scenario_label: str
    scenario_params: dict[str, Any]
    repetition: int
    seed: int
    atlas: str
    timeout_s: float
    metrics: tuple[str, ...]
    metric_options: dict[str, dict[str, Any]]
    modules: tuple[str, ...]
    reference: bool = False
    unavailable: str | None = None
    atlas_sha256: str = ""
    dataset_version: str = "unversioned"
    inputs: dict[str, str] = field(default_factory=dict)  # digests of files the method reads besides the atlas
    key: str = field(default="", compare=False)

    def definition(self) -> dict[str, Any]:
        """Everything that produced the cell's row (and so its key); stored readable beside it."""
        return {
            "experiment": self.experiment, "method": self.method, "params": self.params,
            "method_version": self.method_version, "dataset": self.dataset,
            "dataset_version": self.dataset_version, "shape": self.shape,
            "scenario": self.scenario, "scenario_params": self.scenario_params,
            "repetition": self.repetition, "seed": self.seed, "atlas": self.atlas,
            "atlas_sha256": self.atlas_sha256,
            "metrics": {name: self.metric_options.get(name, {}) for name in self.metrics},
            **({"inputs": self.inputs} if self.inputs else {}),
        }

    def with_key(self) -> Cell:
        key = hashlib.sha256(canonical_json(self.definition()).encode()).hexdigest()
        return dataclasses.replace(self, key=key)

    def observation_rng(self) -> np.random.Generator:
        """Same for every method and experiment that share dataset, shape, scenario and repetition."""
        text = canonical_json([self.dataset, self.shape, self.scenario, self.scenario_params, self.repetition])
        return np.random.default_rng(np.random.SeedSequence([self.seed, *_digest_words(text)]))

    def method_seed(self) -> int:
        """The method's seed, derived from (suite seed, cell key); fits in a signed 32-bit int."""
        seq = np.random.SeedSequence([self.seed, *_digest_words(self.key)])
        return int(seq.generate_state(1, dtype=np.uint32)[0] >> 1)


@dataclass
class Suite:
    """A validated suite and its cells (in a deterministic order)."""

    name: str
    description: str
    path: Path
    seed: int
    atlas: str
    cells: list[Cell]

    @property
    def experiments(self) -> list[str]:
        return list(dict.fromkeys(c.experiment for c in self.cells))

    def select(self, only: list[str] | None = None, methods: list[str] | None = None) -> list[Cell]:
        """The cells of the given experiments and methods (names or labels); unknown ones are errors."""
        cells = self.cells
        if only:
            known = self.experiments
            bad = [e for e in only if e not in known]
            if bad:
                raise SuiteError(f"--only {','.join(bad)}: not in suite {self.name!r}; "
                                 f"its experiments are {', '.join(known)}")
            cells = [c for c in cells if c.experiment in only]
        if methods:
            known = sorted({c.method for c in cells} | {c.method_label for c in cells})
            bad = [m for m in methods if m not in known]
            if bad:
                raise SuiteError(f"--methods {','.join(bad)}: not in the selected cells of suite "
                                 f"{self.name!r}; choose among {', '.join(known)}")
            cells = [c for c in cells if c.method in methods or c.method_label in methods]
        return cells


def suite_path(name_or_path: str) -> Path:
    """A suite name (a file in SUITES_DIR, the repository's `suites/`) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if path.is_dir():
            raise SuiteError(f"suite {path} is a directory; give the path of a suite .toml file (or a suite name)")
        if not path.is_file():
            raise SuiteError(f"suite file {path} does not exist")
        return path
    path = SUITES_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise SuiteError(f"unknown suite {name_or_path!r}; choose one of {', '.join(suite_names())} "
                         "or give a path to a .toml file")
    return path


def suite_names() -> list[str]:
    return sorted(p.stem for p in SUITES_DIR.glob("*.toml"))


class _Checker:
    """Helpers that raise SuiteError with the file and the key path."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, msg: str) -> SuiteError:
        return SuiteError(f"{self.path}: {where}: {msg}")

    def keys(self, table: Any, allowed: tuple[str, ...], where: str) -> dict:
        if not isinstance(table, dict):
            raise self.fail(where, f"must be a table, got {type(table).__name__}")
        unknown = sorted(set(table) - set(allowed))
        if unknown:
            raise self.fail(where, f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}")
        return table

    def integer(self, val: Any, where: str, minimum: int) -> int:
        if isinstance(val, bool) or not isinstance(val, int) or val < minimum:
            raise self.fail(where, f"must be an integer >= {minimum}, got {val!r}")
        return val

    def positive(self, val: Any, where: str) -> float:
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not val > 0:
            raise self.fail(where, f"must be a positive number of seconds, got {val!r}")
        return float(val)

    def string(self, val: Any, where: str) -> str:
        if not isinstance(val, str) or not val:
            raise self.fail(where, f"must be a non-empty string, got {val!r}")
        return val

    def name(self, val: Any, reg: core.Registry, where: str) -> str:
        val = self.string(val, where)
        if val not in reg:
            raise self.fail(where, f"unknown {reg.kind} {val!r}; allowed: {', '.join(reg.names()) or '(none)'}")
        return val


def _scenario_params(name: str, values: dict, check: _Checker, where: str) -> dict[str, Any]:
    """A scenario's parameters checked by `core.params.coerce` (its keyword defaults, typed, with its
    `@constraints`), defaults filled in, as canonical JSON values."""
    fn = core.SCENARIOS.get(name)
    try:
        out = coerce(function_specs(fn, skip=2), values, owner=name, kind="scenario",  # (shape, rng, **params)
                     where=f"{check.path}: {where}")
    except ParamError as exc:
        raise SuiteError(str(exc)) from None
    return json.loads(canonical_json(out))


def atlas_path(atlas: str) -> Path:
    """The file the suite's `atlas` stands for (the "atlas" resource's, `core.registry.RESOURCES`)."""
    return core.RESOURCES.get("atlas").path(atlas)


def atlas_digest(atlas: str, check: _Checker) -> str:
    """sha256 of the file the suite's `atlas` names (it joins every cell's key), as the "atlas"
    resource gives it: "missing" for a shipped name whose file is not there; a spec that names no
    atlas is refused here, before any cell is built."""
    try:
        return core.RESOURCES.get("atlas").digest(atlas)
    except ValueError as exc:
        raise check.fail("atlas", str(exc)) from None


def missing_resource(names: list[str], atlas: str) -> str | None:
    """Why a needed resource cannot be loaded (its `missing(spec)`, naming the command that makes it;
    the spec is the suite's atlas), or None: the cells that need it are then unavailable (skipped,
    with that reason) instead of failing in a worker."""
    for name in names:
        res = core.RESOURCES.get(name)
        reason = res.missing(atlas) if hasattr(res, "missing") else None
        if reason:
            return f"MethodUnavailable: {reason}"
    return None


def _check_needs(cls: Any, needs: frozenset[str], check: _Checker, where: str) -> None:
    """The resources a method needs (`Method.needs_for` its parameters) are registered (a method
    declares what it loads)."""
    unknown = sorted(n for n in needs if n not in BUILTIN_NEEDS and n not in core.RESOURCES)
    if unknown:
        raise check.fail(where, f"method {cls.name!r} needs {', '.join(unknown)}, which no module registers as a "
                                f"resource; registered: {', '.join(core.RESOURCES.names()) or '(none)'} "
                                f"(besides {', '.join(BUILTIN_NEEDS)})")


def _metric_options(names: tuple[str, ...], given: dict, check: _Checker, where: str) -> dict[str, dict]:
    """Each metric function's keyword options: its signature's defaults overridden by the experiment's."""
    out = {}
    for name in names:
        fn = core.METRIC_FUNCTIONS.get(name)
        params = list(inspect.signature(fn).parameters.values())[3:]  # (shape, observation, reconstruction)
        opts = {p.name: p.default for p in params if p.default is not inspect.Parameter.empty
                and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        opts.update(given.get(name, {}))
        try:
            canonical_json(opts)
        except TypeError as exc:
            raise check.fail(where, f"metric function {name!r}: {exc}") from None
        out[name] = opts
    return out


def _entries(table: dict, kind: str, reg: core.Registry, check: _Checker,
             where: str) -> list[tuple[dict, str, str]]:
    """The `[[...methods]]` or `[[...scenarios]]` entries of an experiment table as (entry, key path,
    registered name), each checked for unknown keys and its name key."""
    key = kind[:-1]
    out = []
    for i, entry in enumerate(table.get(kind, [])):
        ewhere = f"{where}.{kind}[{i}]"
        check.keys(entry, ENTRY_KEYS[kind], ewhere)
        if key not in entry:
            raise check.fail(ewhere, f"needs a {key!r} key")
        out.append((entry, ewhere, check.name(entry[key], reg, f"{ewhere}.{key}")))
    return out


def _variants(entry: dict, kind: str, check: _Checker, where: str) -> list[tuple[str, dict]]:
    """Expand an entry's `sweep` into (label, params) variants (cartesian product over sweep keys)."""
    base = entry.get("params", {})
    if not isinstance(base, dict):
        raise check.fail(f"{where}.params", "must be a table of parameter = value")
    sweep = entry.get("sweep", {})
    if not isinstance(sweep, dict):
        raise check.fail(f"{where}.sweep", "must be a table of parameter = [values]")
    for key, vals in sweep.items():
        if not isinstance(vals, list) or not vals:
            raise check.fail(f"{where}.sweep.{key}", f"must be a non-empty list of values, got {vals!r}")
        if key in base:
            raise check.fail(f"{where}.sweep.{key}", "is also set in params; set it in one place")
    label = entry.get("label", entry[kind[:-1]])
    check.string(label, f"{where}.label")
    if not sweep:
        return [(label, dict(base))]
    keys = list(sweep)
    out = []
    for combo in itertools.product(*(sweep[k] for k in keys)):
        params = {**base, **dict(zip(keys, combo))}
        suffix = ",".join(f"{k}={v}" for k, v in zip(keys, combo))
        out.append((f"{label}[{suffix}]", params))
    return out


def _shape_ids(dataset: Any, shapes: Any, name: str, check: _Checker, where: str) -> list[str]:
    splits = tuple(getattr(dataset, "split_names", SPLITS))
    if isinstance(shapes, str):
        if shapes not in splits:
            raise check.fail(where, f"unknown split {shapes!r}; give one of {', '.join(splits)} or a list of shape ids")
        ids = list(dataset.ids(shapes))
        if not ids:
            raise check.fail(where, f"split {shapes!r} of dataset {name!r} is empty")
        return ids
    if not isinstance(shapes, list) or not shapes or not all(isinstance(s, str) for s in shapes):
        raise check.fail(where, f"must be a split ({', '.join(splits)}) or a non-empty list of shape ids, got {shapes!r}")
    known = list(dataset.ids("all"))
    bad = [s for s in shapes if s not in known]
    if bad:
        raise check.fail(where, f"unknown shape id(s) {', '.join(bad)} in dataset {name!r}; {_shape_hint(dataset, bad, known, splits)}")
    return list(shapes)


def _shape_hint(dataset: Any, bad: list[str], known: list[str], splits: tuple[str, ...]) -> str:
    """All ids when they are few; else the ones a reader most likely meant: the closest matches of
    the unknown ones, then the test split's ids, and how many there are in all."""
    if len(known) <= 20:
        return f"allowed: {', '.join(known)}"
    close = list(dict.fromkeys(m for b in bad for m in difflib.get_close_matches(b, known, n=5, cutoff=0.6)))
    test = list(dataset.ids("test")) if "test" in splits else []
    parts = [f"closest: {', '.join(close)}"] if close else []
    if test:
        parts.append(f"test ids: {', '.join(test[:20])}{' ...' if len(test) > 20 else ''}")
    parts.append(f"{len(known)} ids in all (splits {', '.join(splits)})")
    return "; ".join(parts)


MethodVariant = tuple[str, str, Any, float]  # method name, label, params (canonical JSON values), timeout_s
ScenarioVariant = tuple[str, str, dict]  # scenario name, label, params with defaults filled in


def _method_and_scenario_variants(exp_name: str, table: dict, timeout_s: float, check: _Checker, where: str,
                                  path: Path) -> tuple[list[MethodVariant], list[ScenarioVariant]]:
    """An experiment table's method variants (name, label, params, timeout) and scenario variants
    (name, label, params), every value validated; each list is non-empty with distinct labels."""
    methods: list[MethodVariant] = []
    for entry, ewhere, mname in _entries(table, "methods", core.METHODS, check, where):
        cls = core.METHODS.get(mname)
        _check_needs(cls, cls.needs, check, f"{ewhere}.method")
        m_timeout = check.positive(entry.get("timeout_s", timeout_s), f"{ewhere}.timeout_s")
        for label, values in _variants(entry, "methods", check, ewhere):
            try:
                params = cls.make_params(values, where=f"{path}: {ewhere}.params")
            except (ValueError, TypeError) as exc:
                raise SuiteError(str(exc)) from None
            values = json.loads(canonical_json(key_values(params)))
            _check_needs(cls, cls.needs_for(values) - cls.needs, check, f"{ewhere}.params")
            methods.append((mname, label, values, m_timeout))
    scenarios: list[ScenarioVariant] = []
    for entry, ewhere, sname in _entries(table, "scenarios", core.SCENARIOS, check, where):
        for label, values in _variants(entry, "scenarios", check, ewhere):
            scenarios.append((sname, label, _scenario_params(sname, values, check, f"{ewhere}.params")))
    for kind, items in (("method", methods), ("scenario", scenarios)):
        if not items:
            raise check.fail(where, f"lists no {kind}s; add [[experiments.{exp_name}.{kind}s]] entries")
        labels = [item[1] for item in items]
        dup = sorted({lab for lab in labels if labels.count(lab) > 1})
        if dup:
            raise check.fail(where, f"{kind} label(s) {', '.join(dup)} used twice; give each entry a distinct 'label'")
    return methods, scenarios


@dataclass(frozen=True)
class _ExperimentSettings:
    """What an `[experiments.<name>]` table fixes for all its cells, validated."""

    metric_names: tuple[str, ...]
    metric_options: dict[str, dict]
    timeout_s: float
    repetitions: int
    dataset: str
    dataset_version: str
    shapes: list[str]


def _experiment_settings(exp_name: str, table: Any, defaults: dict, check: _Checker, where: str) -> _ExperimentSettings:
    """Validate an experiment table's keys, its metric functions with their options, and its dataset,
    shapes, timeout and repetitions (the table's own or the suite's `[defaults]`)."""
    check.keys(table, EXPERIMENT_KEYS, where)
    check.name(exp_name, core.EXPERIMENTS, where)
    experiment = core.EXPERIMENTS.get(exp_name)
    try:
        metric_names = experiment.metric_names()
    except (KeyError, ValueError) as exc:
        raise check.fail(where, str(exc)) from None
    options = _metric_options(metric_names, experiment.metric_options, check, where)
    merged = {**defaults, **{k: v for k, v in table.items() if k in DEFAULT_KEYS}}
    for key in ("dataset", "shapes"):
        if key not in merged:
            raise check.fail(where, f"no {key!r}: set it here or in [defaults]")
    def at(key: str) -> str:  # a bad value is reported where it was set
        return f"{where}.{key}" if key in table else f"[defaults].{key}"

    timeout_s = check.positive(merged.get("timeout_s", 600), at("timeout_s"))
    reps = check.integer(merged.get("repetitions", 1), at("repetitions"), 1)
    ds_name = check.name(merged["dataset"], core.DATASETS, at("dataset"))
    dataset = core.DATASETS.get(ds_name)
    shapes = _shape_ids(dataset, merged["shapes"], ds_name, check, at("shapes"))
    return _ExperimentSettings(tuple(metric_names), options, timeout_s, reps, ds_name,
                               str(getattr(dataset, "version", "unversioned")), shapes)


def _experiment_cells(exp_name: str, table: Any, defaults: dict, check: _Checker, *, path: Path, suite: str,
                      seed: int, atlas: str, atlas_sha256: str) -> list[Cell]:
    """Validate one `[experiments.<name>]` table and expand it into its cells (methods x scenarios
    x shapes x repetitions, in that order)."""
    where = f"[experiments.{exp_name}]"
    settings = _experiment_settings(exp_name, table, defaults, check, where)
    methods, scenarios = _method_and_scenario_variants(exp_name, table, settings.timeout_s, check, where, path)
    base_modules = [discovery.origin("experiments", exp_name), discovery.origin("datasets", settings.dataset)]
    base_modules += [discovery.origin("metrics", m) for m in settings.metric_names]
    cells: list[Cell] = []
    for mname, mlabel, mparams, m_timeout in methods:
        cls = core.METHODS.get(mname)
        resources = sorted(n for n in cls.needs_for(mparams) if n in core.RESOURCES)
        unavailable = discovery.method_unavailable(mname) or missing_resource(resources, atlas)
        inputs = cls.input_digests(mparams, str(atlas_path(atlas))) if atlas_sha256 != "missing" else {}
        for sname, slabel, sparams in scenarios:
            modules = tuple(dict.fromkeys(
                base_modules + [discovery.origin("scenarios", sname), discovery.origin("methods", mname)]
                + [discovery.origin("resources", n) for n in resources]))
            for shape in settings.shapes:
                for rep in range(settings.repetitions):
                    cells.append(Cell(
                        suite=suite, experiment=exp_name, method=mname, method_label=mlabel,
                        params=mparams, method_version=str(cls.version), dataset=settings.dataset,
                        shape=shape, scenario=sname, scenario_label=slabel,
                        scenario_params=sparams, repetition=rep, seed=seed, atlas=atlas,
                        timeout_s=m_timeout, metrics=settings.metric_names,
                        metric_options=settings.metric_options, modules=modules, reference=bool(cls.reference),
                        unavailable=unavailable, atlas_sha256=atlas_sha256,
                        dataset_version=settings.dataset_version, inputs=inputs,
                    ).with_key())
    return cells


def load_suite(name_or_path: str) -> Suite:
    """Read, validate and expand a suite into its cells. Call `discover()` first."""
    path = suite_path(name_or_path)
    check = _Checker(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"{path}: not valid TOML: {exc}") from None
    check.keys(data, TOP_KEYS, "top level")
    name = check.string(data.get("name", path.stem), "name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise check.fail("description", "must be a string")
    seed = check.integer(data.get("seed", 0), "seed", 0)
    atlas = check.string(data.get("atlas", "default"), "atlas")
    atlas_sha256 = atlas_digest(atlas, check)
    defaults = check.keys(data.get("defaults", {}), DEFAULT_KEYS, "[defaults]")
    experiments = data.get("experiments", {})
    if not isinstance(experiments, dict):
        raise check.fail("experiments", "must be a table of [experiments.<name>] tables")

    cells: list[Cell] = []
    for exp_name, table in experiments.items():
        cells += _experiment_cells(exp_name, table, defaults, check, path=path, suite=name, seed=seed,
                                   atlas=atlas, atlas_sha256=atlas_sha256)
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise SuiteError(f"{path}: two entries define the same cell; remove the duplicate method or scenario entry")
    return Suite(name=name, description=description, path=path, seed=seed, atlas=atlas, cells=cells)
