"""What a method needs it declares (`needs`); the harness loads registered resources once per worker,
checks the declaration when a suite loads, and never imports the DeepSDF atlas itself."""

import ast
import dataclasses
from pathlib import Path

import pytest
from harness_helpers import toy_suite

from shapeuq.core import params as core_params
from shapeuq.core.registry import METHODS, RESOURCES
from shapeuq.runners import cell as cell_mod
from shapeuq.runners.suite import SuiteError, load_suite

RUNNERS = Path(__file__).resolve().parents[2] / "runners"


def test_the_harness_imports_no_method():
    bad = [f"{p.name}:{n.lineno}" for p in RUNNERS.glob("*.py") for n in ast.walk(ast.parse(p.read_text()))
           if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("shapeuq.methods")
           or isinstance(n, ast.Import) and any(a.name.startswith("shapeuq.methods") for a in n.names)]
    assert not bad, f"runners/ imports the methods layer at {', '.join(bad)}; go through core.registry.RESOURCES"


def test_atlas_is_a_registered_resource(discovered):
    atlas = RESOURCES.get("atlas")
    assert atlas.path("tiny").name == "tiny.safetensors" and len(atlas.digest("tiny")) == 64
    with pytest.raises(ValueError, match="unknown atlas 'no-such'.*allowed: tiny, default, paper"):
        atlas.digest("no-such")


class CountingResource:
    loads: list = []

    @classmethod
    def load(cls, spec):
        cls.loads.append(spec)
        return {"spec": spec}


def test_a_worker_loads_each_resource_once(monkeypatch):
    monkeypatch.setattr(cell_mod, "_RESOURCES", {})
    RESOURCES.add("counting-test", CountingResource)
    try:
        first = cell_mod.load_resource("counting-test", "a")
        assert cell_mod.load_resource("counting-test", "a") is first
        cell_mod.load_resource("counting-test", "b")
        assert CountingResource.loads == ["a", "b"]
    finally:
        RESOURCES.remove("counting-test")


def test_a_method_needing_an_unregistered_resource_is_refused_when_the_suite_loads(discovered, tmp_path,
                                                                                   monkeypatch):
    monkeypatch.setattr(METHODS.get("toy-mean"), "needs", frozenset({"latent-library"}))
    with pytest.raises(SuiteError, match=r"methods\[0\].method: method 'toy-mean' needs latent-library, which no "
                                         r"module registers as a resource; registered: atlas"):
        load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"'])))


def test_a_cells_parameters_are_checked_once(discovered, tmp_path, monkeypatch):
    """build() coerces the cell's parameters once (types and rules) and does not check them again."""
    (cell,) = [c for c in load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"']))).cells if c.shape == "s0"]
    calls = []
    for name in ("coerce", "check_values"):
        real = getattr(core_params, name)
        monkeypatch.setattr("shapeuq.core.types." + name, lambda *a, _real=real, _name=name, **k: (calls.append(_name), _real(*a, **k))[1])
    method, context = cell_mod.build(cell, shape=None)
    assert calls == ["coerce"]
    assert dataclasses.asdict(method.params) == cell.params and context.seed == cell.method_seed()
    built = type(method)(type(method).Params(jitter=0.5))  # Params built in code are still checked
    assert calls == ["coerce", "check_values"] and built.params.jitter == 0.5
