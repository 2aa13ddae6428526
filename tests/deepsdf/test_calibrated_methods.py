"""The calibrated Laplace methods with the tiny atlas and a calibration file written here: the
conformal and inflated predictives are Laplace's latent Gaussian with its std scaled, the tempered
one is Laplace at zeta2 times the temperature; without a calibration (or for another scenario)
they are unavailable before any work, and the file's digest joins their cell keys."""

import dataclasses
import json

import numpy as np
import pytest

from shapeuq.core.digest import file_sha256
from shapeuq.core.registry import METHODS, SCENARIOS
from shapeuq.core.types import Context, MethodUnavailable
from shapeuq.methods.deepsdf.predictive_calibration import calibration_path, scenario_key
from shapeuq.runners.discovery import discover

discover()
TINY = dict(n_maps=2, map_steps=20, samples=40, n_predictive=20)
SCALES = [1.5, 2.0, 3.0, 4.0]


@pytest.fixture
def setup(tiny_atlas_copy):
    from shapeuq.datasets.cohort import get_shape

    obs = SCENARIOS.get("surface_points")(get_shape("test-0"), np.random.default_rng(0), n=60)
    return (*tiny_atlas_copy, obs)


def write_calibration(ckpt, obs, params):
    from shapeuq.methods.calibrated import calibration_key

    entry = {"atlas_sha256": file_sha256(ckpt),
             "conformal": {"scenarios": {scenario_key(obs.scenario, obs.params): {
                 "n": 8, "k": 8, "guarantee": 8 / 9, "surface": {"scales": SCALES}, "heart": {"scale": 2.5}}}},
             "inflation": {"scale": 1.7}, "temperature": {"temperature": 4.0}}
    calibration_path(ckpt).write_text(json.dumps({"models": {calibration_key(params): entry}}))


def run(name, params, obs, atlas):
    cls = METHODS.get(name)
    method = cls(cls.make_params(params))
    return method, method.run(obs, Context(seed=3, atlas=atlas))


def test_scaled_predictives_are_the_base_gaussian_with_scaled_std(setup):
    atlas, ckpt, obs = setup
    cls = METHODS.get("conformal-laplace")
    write_calibration(ckpt, obs, cls.make_params(TINY))
    _, base = run("laplace", {**TINY, "prior": "data", "likelihood": "sum"}, obs, atlas)
    pts = atlas.center + np.random.default_rng(1).normal(scale=25.0, size=(30, 3))
    for name, params, scales in (("conformal-laplace", TINY, SCALES),
                                 ("conformal-laplace", {**TINY, "scope": "heart"}, [2.5] * 4),
                                 ("inflated-laplace", TINY, [1.7] * 4)):
        _, rec = run(name, params, obs, atlas)
        for s in range(4):
            want, got = base.predictive(pts, s), rec.predictive(pts, s)
            assert got.kind == "gaussian"
            np.testing.assert_allclose(got.mean, want.mean, rtol=1e-12)
            np.testing.assert_allclose(got.std, scales[s] * want.std, rtol=1e-12)
        np.testing.assert_array_equal(rec.mesh(0, 16)[0], base.mesh(0, 16)[0])
        _, again = run(name, params, obs, atlas)  # same seed, same numbers
        np.testing.assert_array_equal(again.predictive(pts, 2).std, rec.predictive(pts, 2).std)


def test_tempered_is_laplace_at_the_tempered_noise(setup):
    atlas, ckpt, obs = setup
    cls = METHODS.get("tempered-laplace")
    write_calibration(ckpt, obs, cls.make_params(TINY))
    _, rec = run("tempered-laplace", TINY, obs, atlas)
    _, want = run("laplace", {**TINY, "prior": "data", "likelihood": "sum", "zeta2": 4.0}, obs, atlas)
    np.testing.assert_array_equal(rec.artifacts["latent_samples"], want.artifacts["latent_samples"])
    assert rec.diagnostics["temperature"] == 4.0


def test_unavailable_without_calibration_and_for_other_scenarios(setup):
    atlas, ckpt, obs = setup
    for name in ("conformal-laplace", "inflated-laplace", "tempered-laplace"):
        cls = METHODS.get(name)
        with pytest.raises(MethodUnavailable, match="shapeuq calibrate"):
            cls(cls.make_params(TINY)).check(obs, Context(seed=0, atlas=atlas))
    cls = METHODS.get("conformal-laplace")
    write_calibration(ckpt, obs, cls.make_params(TINY))
    other = dataclasses.replace(obs, params={**obs.params, "n": 61})
    with pytest.raises(MethodUnavailable, match="calibrated on"):
        cls(cls.make_params(TINY)).check(other, Context(seed=0, atlas=atlas))
    with pytest.raises(MethodUnavailable, match="has no conformal calibration"):  # other Laplace settings
        cls(cls.make_params({**TINY, "samples": 41})).check(obs, Context(seed=0, atlas=atlas))
    with pytest.raises(ValueError, match="infer_noise"):
        cls.make_params({**TINY, "infer_noise": True})


def test_defaults_are_the_calibrated_validation_settings():
    from shapeuq.experiments import fit_misfit
    from shapeuq.methods.calibrated import BASE_FIELDS, calibration_key
    from shapeuq.methods.deepsdf.predictive_calibration import base_key
    import tomllib

    given = tomllib.loads(f"p = {{ {fit_misfit.METHODS['laplace']} }}")["p"]
    val = METHODS.get("laplace").make_params(given)
    for name in ("conformal-laplace", "inflated-laplace", "tempered-laplace"):
        assert calibration_key(METHODS.get(name).make_params({})) == base_key("laplace", val, BASE_FIELDS)


def test_cell_keys_follow_the_calibration_file(setup, cell_keys):
    atlas, ckpt, obs = setup

    def keys():
        return cell_keys('method = "conformal-laplace"', 'method = "laplace"')

    before = keys()
    assert before["conformal-laplace"][1]["calibration_sha256"] == "missing"
    write_calibration(ckpt, obs, METHODS.get("conformal-laplace").make_params({}))
    after = keys()
    assert after["conformal-laplace"][0] != before["conformal-laplace"][0]
    assert after["laplace"][0] == before["laplace"][0]
