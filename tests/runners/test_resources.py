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
                                         r"module registers as a resource; registered: atlas, calibration, misfit"):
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


def _misfit_suite(tmp_path, atlas):
    return toy_suite(tmp_path, ['method = "laplace"\nlabel = "latent"',
                                'method = "laplace"\nlabel = "misfit"\nparams = { predictive = "misfit" }'],
                     extra=f'atlas = "{atlas}"')


def test_a_missing_misfit_model_makes_its_cells_unavailable_when_the_suite_loads(discovered, tmp_path):
    """The method declares the misfit models for predictive="misfit" only (`needs_for`); the suite asks
    the resource whether they are there and names the command that fits them."""
    cells = load_suite(str(_misfit_suite(tmp_path, "tiny"))).cells
    by_label = {c.method_label: c for c in cells}
    assert not (RESOURCES.get("atlas").path("tiny").parent / "tiny.misfit.json").exists()
    assert by_label["latent"].unavailable is None
    assert "shapeuq fit-misfit --atlas tiny" in by_label["misfit"].unavailable
    assert by_label["misfit"].inputs["misfit_sha256"] == "missing"
    assert "shapeuq.methods.deepsdf.resources" in by_label["misfit"].modules


def _loaded_once(tmp_path, monkeypatch, suite, label, resource, write):
    """On a copy of the tiny atlas: `write(ckpt, cell)` writes the resource's file for the first cell
    labelled `label` and returns its key in the file; then those cells are available, their input
    digest is the resource's, the worker hands them the object it loaded once in the Context field
    named after the resource, and the "latent" cell gets None there. Returns (the object, the key)."""
    from shapeuq.methods.deepsdf.atlas import resolve

    ckpt = tmp_path / "mine.safetensors"
    for ext in (".safetensors", ".json"):
        ckpt.with_suffix(ext).write_bytes(resolve("tiny").with_suffix(ext).read_bytes())

    def cells(lab):
        return [c for c in load_suite(str(suite(tmp_path, ckpt))).cells if c.method_label == lab]

    key = write(ckpt, cells(label)[0])
    found = cells(label)
    assert len(found) >= 2 and all(c.unavailable is None for c in found)
    assert found[0].inputs[f"{resource}_sha256"] == RESOURCES.get(resource).digest(str(ckpt)) != "missing"
    monkeypatch.setattr(cell_mod, "_RESOURCES", {})
    loaded = [getattr(cell_mod.build(c, shape=None)[1], resource) for c in found[:2]]
    assert loaded[0] is not None and loaded[1] is loaded[0]
    assert getattr(cell_mod.build(cells("latent")[0], shape=None)[1], resource) is None
    return loaded[0], key


def test_the_worker_hands_the_misfit_models_in_the_context_loaded_once(discovered, tmp_path, monkeypatch):
    from shapeuq.methods.deepsdf.misfit_model import N_THETA, MisfitModel, MisfitModels, model_key, save_models

    def write(ckpt, cell):
        key = model_key("laplace", METHODS.get("laplace").make_params(cell.params))
        save_models(ckpt, {key: MisfitModel([0.1] * N_THETA, {"method": "laplace"})})
        return key

    models, key = _loaded_once(tmp_path, monkeypatch, _misfit_suite, "misfit", "misfit", write)
    assert isinstance(models, MisfitModels) and models.model(key).theta == pytest.approx([0.1] * N_THETA)


def _calibrated_suite(tmp_path, atlas):
    return toy_suite(tmp_path, ['method = "laplace"\nlabel = "latent"',
                                'method = "inflated-laplace"\nlabel = "inflated"'], extra=f'atlas = "{atlas}"')


def test_a_missing_calibration_makes_the_calibrated_cells_unavailable_when_the_suite_loads(discovered, tmp_path):
    """The calibrated methods declare the calibration (`needs_for`); the base method does not."""
    by_label = {c.method_label: c for c in load_suite(str(_calibrated_suite(tmp_path, "tiny"))).cells}
    assert not RESOURCES.get("calibration").path("tiny").exists()
    assert by_label["latent"].unavailable is None
    assert "MethodUnavailable" in by_label["inflated"].unavailable
    assert "shapeuq calibrate --atlas tiny" in by_label["inflated"].unavailable
    assert by_label["inflated"].inputs["calibration_sha256"] == "missing"


def test_the_worker_hands_the_calibration_in_the_context_loaded_once(discovered, tmp_path, monkeypatch):
    import json

    from shapeuq.core.digest import file_sha256
    from shapeuq.methods.calibrated import calibration_key
    from shapeuq.methods.deepsdf.predictive_calibration import Calibrations

    def write(ckpt, cell):
        key = calibration_key(METHODS.get("inflated-laplace").make_params(cell.params))
        entry = {"atlas_sha256": file_sha256(ckpt), "inflation": {"scale": 1.25}}
        RESOURCES.get("calibration").path(str(ckpt)).write_text(json.dumps({"models": {key: entry}}))
        return key

    found, key = _loaded_once(tmp_path, monkeypatch, _calibrated_suite, "inflated", "calibration", write)
    assert isinstance(found, Calibrations) and found.entry(key, "inflation") == {"scale": 1.25}
