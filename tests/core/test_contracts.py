"""Contract tests: every registered method, scenario, metric function and experiment keeps the
interfaces that the runner and the leaderboard rely on (CONTRIBUTING.md, docs/design.md).

Parametrised over the registries after `discover()`, so a new plugin is checked without a new
test. Budgets are tiny (the `tiny` atlas, one chain of 5 + 5 draws, 16^3 grids, ~40 points):
these check shapes, validity and determinism, never accuracy.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

# One thread, as the harness pins each cell (multi-threaded torch/XLA spin-wait on 2 shared cores).
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import numpy as np
import pytest

from shapeuq.core import registry as core
from shapeuq.core.types import SURFACES, Context, MethodUnavailable, Observation, ObservationError, Reconstruction
from shapeuq.runners.discovery import discover, method_unavailable

discover()

SHAPE_ID = "test-0"
N_POINTS = 40
SEED = 7
#: Tiny budgets, applied to the parameters a method has (names shared across the method families).
TINY = {"chains": 1, "warmup": 5, "samples": 5, "n_maps": 1, "map_steps": 5, "n_inits": 1, "steps": 5,
        "grid": 16, "n_predictive": 5, "n_samples": 20, "mesh_resolution": 16, "modes": 4,
        "max_tree_depth": 3, "trajectory_length": 0.25}
#: Tiny options for the metric functions (applied where a function takes them).
TINY_METRIC_OPTIONS = {"n_points": 500, "resolution": 16, "max_points": 200, "max_nodes": 200,
                       "slice_resolution": 32}
K_QUERY = 25
#: Words a refusal must contain to name its fix (what to give, use, install, raise or lower).
FIX_WORDS = ("use ", "give ", "install", "need", "raise", "lower", "add ", "choose", "set ", "pass ")


def tiny_params(cls) -> dict:
    fields = {f.name for f in dataclasses.fields(cls.Params)}
    return {k: v for k, v in TINY.items() if k in fields}


@pytest.fixture(scope="module")
def shape():
    from shapeuq.datasets.cohort import get_shape

    return get_shape(SHAPE_ID)


@pytest.fixture(scope="module")
def observation(shape) -> Observation:
    """~40 points on all four surfaces of the test heart, with oracle normals."""
    fn = core.SCENARIOS.get("surface_points")
    return fn(shape, np.random.default_rng(SEED), n=N_POINTS, normals="oracle")


@pytest.fixture(scope="module")
def query(shape) -> np.ndarray:
    """K points in and around the heart's bounding box (mm)."""
    v = np.concatenate(shape.vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return np.random.default_rng(1).uniform(lo, hi, size=(K_QUERY, 3))


def _context(cls, shape, atlas_fixture) -> Context:
    return Context(seed=SEED, atlas=atlas_fixture() if "atlas" in cls.needs else None,
                   truth=shape if "truth" in cls.needs else None)


def _fit(name, observation, shape, get_atlas):
    """Run (check, fit, validate) method `name` with tiny budgets; skips when it is unavailable here."""
    why = method_unavailable(name)
    if why:
        pytest.skip(why)
    cls = core.METHODS.get(name)
    method = cls(cls.make_params(tiny_params(cls)))
    context = _context(cls, shape, get_atlas)
    try:
        return method.run(observation, context)
    except (ObservationError, MethodUnavailable) as exc:
        msg = str(exc)
        assert msg.strip(), f"{name}: check() raised {type(exc).__name__} with an empty message"
        assert any(w in msg.lower() for w in FIX_WORDS), f"{name}: refusal does not name the fix: {msg!r}"
        pytest.skip(f"{name} refuses the tiny observation: {msg}")


@pytest.fixture(scope="module")
def get_atlas():
    """The `tiny` atlas, loaded on first use (methods without `needs = {"atlas"}` never load it)."""
    cache = {}

    def get():
        if "atlas" not in cache:
            from shapeuq.methods.deepsdf.atlas import load_atlas

            cache["atlas"] = load_atlas("tiny")
        return cache["atlas"]

    return get


METHODS = core.METHODS.names()


@pytest.mark.parametrize("name", METHODS)
def test_method_defaults_are_valid(name):
    cls = core.METHODS.get(name)
    assert dataclasses.is_dataclass(cls.Params), f"{name}: Params must be a dataclass"
    params = cls.make_params({})
    assert params == cls.Params(), f"{name}: make_params({{}}) must give the dataclass defaults"
    assert cls.needs <= {"atlas", "normals", "truth"}, f"{name}: unknown needs {set(cls.needs)}"
    assert isinstance(cls.version, str) and cls.version, f"{name}: version must be a non-empty string"
    with pytest.raises(ValueError, match="unknown parameter"):
        cls.make_params({"no_such_parameter": 1})


@pytest.mark.parametrize("name", METHODS)
def test_method_fit_predictive_and_determinism(name, observation, shape, get_atlas, query):
    first = _fit(name, observation, shape, get_atlas)
    assert isinstance(first, Reconstruction), f"{name}: fit must return a Reconstruction"
    assert first.covers and set(first.covers) <= set(range(len(SURFACES))), f"{name}: covers {first.covers}"
    second = _fit(name, observation, shape, get_atlas)
    assert second.covers == first.covers
    for s in first.covers:
        a, b = first.predictive(query, s), second.predictive(query, s)
        assert len(a) == K_QUERY and a.mean.shape == (K_QUERY,) and a.std.shape == (K_QUERY,)
        assert np.all(np.isfinite(a.mean)), f"{name}: non-finite predictive mean on {SURFACES[s]}"
        assert np.all(np.isfinite(a.std)) and np.all(a.std >= 0), f"{name}: bad std on {SURFACES[s]}"
        np.testing.assert_array_equal(a.mean, b.mean, err_msg=f"{name}: same seed, different mean")
        np.testing.assert_array_equal(a.std, b.std, err_msg=f"{name}: same seed, different std")
    for key, val in first.artifacts.items():
        assert np.asarray(val).dtype.kind in "biufc", f"{name}: artifact {key!r} is not numeric"


@pytest.mark.parametrize("name", core.SCENARIOS.names())
def test_scenario_defaults_valid_and_deterministic(name, shape):
    fn = core.SCENARIOS.get(name)
    sig = inspect.signature(fn)
    params = list(sig.parameters.values())[2:]
    assert all(p.default is not inspect.Parameter.empty for p in params), f"{name}: every parameter needs a default"
    a = fn(shape, np.random.default_rng(3))
    b = fn(shape, np.random.default_rng(3))
    c = fn(shape, np.random.default_rng(4))
    assert isinstance(a, Observation) and len(a) > 0
    assert np.all(np.isfinite(a.points)) and np.all(np.isfinite(a.sdf))
    assert set(a.surfaces_present) <= set(range(len(SURFACES)))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.surface, b.surface)
    np.testing.assert_array_equal(a.sdf, b.sdf)
    assert not np.array_equal(a.points, c.points), f"{name}: another seed gave the same points"
    for p, spec in getattr(fn, "constraints", {}).items():
        assert p in sig.parameters, f"{name}: constraint on unknown parameter {p!r}"


def _sampler_like(reconstruction: Reconstruction) -> Reconstruction:
    """Add what a sample-based method reports (CONTRIBUTING.md conventions) to a reference row."""
    rng = np.random.default_rng(0)
    reconstruction.artifacts.update(latent_samples=rng.normal(size=(2, 20, 4)).astype(np.float32),
                                    zeta2_samples=rng.uniform(0.5, 2.0, size=(2, 20)).astype(np.float32))
    reconstruction.diagnostics.update(grad_evals=400, warmup_s=0.5, sampling_s=1.0, accept_rate=0.8,
                                      divergences=0, step_size=0.1, tree_depth_mean=2.0, zeta2_mean=1.2,
                                      zeta2_std=0.3, runtime_s=1.5, peak_rss_mb=100.0)
    return reconstruction


@pytest.fixture(scope="module")
def metric_observation(shape) -> Observation:
    """The scenario's default 200 points with oracle normals: enough for SPSR's closed surfaces
    (spsr_nodes refits SPSR, whose level set stays open with 10 points per surface)."""
    return core.SCENARIOS.get("surface_points")(shape, np.random.default_rng(SEED), normals="oracle")


@pytest.fixture(scope="module")
def tiny_reconstructions(metric_observation, shape):
    """A reference row with a sampler's artifacts and diagnostics, then a grid baseline (an implicit
    field, which `calibration_distance` needs): a metric must apply to at least one of them."""
    oracle = core.METHODS.get("oracle")
    bssd = core.METHODS.get("bssd")
    return [_sampler_like(oracle(oracle.make_params({"n_samples": 20})).run(metric_observation,
                                                                           Context(seed=SEED, truth=shape))),
            bssd(bssd.make_params({"grid": 24})).run(metric_observation, Context(seed=SEED))]


@pytest.mark.parametrize("name", core.METRIC_FUNCTIONS.names())
def test_metric_columns_cover_returned(name, shape, metric_observation, tiny_reconstructions):
    fn = core.METRIC_FUNCTIONS.get(name)
    declared = {spec.name for spec in getattr(fn, "columns", ())}
    assert declared, f"metric function {name!r} declares no columns"
    assert all(core.METRICS.get(col) is not None for col in declared)
    sig = inspect.signature(fn)
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
    opts = {k: v for k, v in TINY_METRIC_OPTIONS.items() if k in sig.parameters}
    if takes_any:  # options forwarded to another metric (e.g. calibration_distance)
        opts = {k: TINY_METRIC_OPTIONS[k] for k in ("resolution", "max_points")}
    values, refusals = None, []
    for rec in tiny_reconstructions:
        try:
            values = fn(shape, metric_observation, rec, **opts)
            break
        except ObservationError as exc:
            assert str(exc).strip(), f"{name}: ObservationError with an empty message"
            refusals.append(str(exc))
    if values is None:
        pytest.skip(f"{name} applies to none of the tiny reconstructions: {'; '.join(refusals)}")
    assert isinstance(values, dict) and values, f"{name}: must return a non-empty dict"
    # per-point arrays go to the cell's artifacts (runners/cell.py); every scalar is a declared column
    scalars = {k: v for k, v in values.items() if not (isinstance(v, np.ndarray) and v.ndim > 0)}
    undeclared = sorted(set(scalars) - declared)
    assert not undeclared, f"metric function {name!r} returns undeclared column(s) {undeclared}"
    bad = sorted(k for k, v in scalars.items() if v is not None and not np.isfinite(float(v)))
    assert not bad, f"metric function {name!r} returns non-finite column(s) {bad}"


@pytest.mark.parametrize("name", core.EXPERIMENTS.names())
def test_experiment_metrics_resolve(name):
    exp = core.EXPERIMENTS.get(name)
    names = exp.metric_names()
    assert names, f"experiment {name!r} runs no metric function"
    for fn_name in names:
        fn = core.METRIC_FUNCTIONS.get(fn_name)
        sig = inspect.signature(fn)
        takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
        for opt in exp.metric_options.get(fn_name, {}):
            assert takes_any or opt in sig.parameters, f"{name}: option {opt!r} is not a parameter of {fn_name!r}"


_SUBPROCESS_FIT = """
import json, os, sys
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
import numpy as np
from shapeuq.core import registry as core
from shapeuq.core.types import Context
from shapeuq.runners.discovery import discover
from shapeuq.datasets.cohort import get_shape
from shapeuq.methods.deepsdf.atlas import load_atlas
discover()
shape = get_shape("test-0")
obs = core.SCENARIOS.get("surface_points")(shape, np.random.default_rng(7), n=40)
cls = core.METHODS.get(sys.argv[1])
rec = cls(cls.make_params(json.loads(sys.argv[2]))).run(obs, Context(seed=7, atlas=load_atlas("tiny")))
pts = np.random.default_rng(1).uniform(-40, 40, size=(25, 3))
pred = rec.predictive(pts, rec.covers[0])
print(json.dumps({"mean": pred.mean.tolist(), "std": pred.std.tolist()}))
"""


def test_same_numbers_across_processes():
    """A sampler's predictive is bit-identical in two fresh processes (no hidden global state)."""
    name = "nuts-pyro"
    why = method_unavailable(name)
    if why:
        pytest.skip(why)
    params = json.dumps(tiny_params(core.METHODS.get(name)))
    env = dict(os.environ, PYTHONHASHSEED="random")
    root = Path(__file__).resolve().parents[2]
    procs = [subprocess.Popen([sys.executable, "-c", _SUBPROCESS_FIT, name, params], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env, cwd=root) for _ in range(2)]
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        outs.append(json.loads(out.strip().splitlines()[-1]))
    assert outs[0] == outs[1], "the same fit gave different numbers in two processes"
    assert len(outs[0]["mean"]) == 25 and np.all(np.isfinite(outs[0]["mean"]))
