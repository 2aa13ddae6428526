"""core.types against independent references: scipy's normal quantiles, numpy's sample quantiles."""

from dataclasses import dataclass

import numpy as np
import pytest
from scipy import stats

from shapeuq.core.types import (Context, Method, Observation, ObservationError, Predictive, Reconstruction,
                                surface_index)


def test_gaussian_quantiles_match_scipy():
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=50), rng.uniform(0.1, 2, size=50)
    pred = Predictive(mean=mean, std=std)
    q = np.array([0.05, 0.5, 0.975])
    np.testing.assert_allclose(pred.quantile(q), stats.norm.ppf(q[:, None], mean, std), rtol=1e-12)
    lo, hi = pred.interval(0.9)
    np.testing.assert_allclose(lo, stats.norm.interval(0.9, mean, std)[0], rtol=1e-12)
    np.testing.assert_allclose(hi, stats.norm.interval(0.9, mean, std)[1], rtol=1e-12)
    point = Predictive.point(mean)
    np.testing.assert_array_equal(point.quantile(0.99), mean)
    np.testing.assert_array_equal(point.interval(1.0)[0], mean)


def test_sample_predictive_matches_numpy():
    samples = np.random.default_rng(1).normal(size=(200, 7))
    pred = Predictive(samples=samples)
    assert pred.kind == "samples" and len(pred) == 7
    np.testing.assert_allclose(pred.mean, samples.mean(0))
    np.testing.assert_allclose(pred.std, samples.std(0, ddof=1))
    np.testing.assert_allclose(pred.quantile(0.3), np.quantile(samples, 0.3, axis=0))
    with pytest.raises(ValueError, match="not both"):
        Predictive(samples=samples, mean=samples[0])
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        pred.quantile(1.5)


def test_observation_validation():
    obs = Observation(points=np.zeros((3, 3)), surface=[0, 0, 2], sdf=np.zeros(3))
    assert obs.surfaces_present == (0, 2) and obs.on("rv_endo").sum() == 1
    with pytest.raises(ValueError, match="3 points but 2 surface labels"):
        Observation(points=np.zeros((3, 3)), surface=[0, 0], sdf=np.zeros(3))
    with pytest.raises(ValueError, match="normals_source is 'none'"):
        Observation(points=np.zeros((1, 3)), surface=[0], sdf=[0], normals=np.ones((1, 3)))
    with pytest.raises(ValueError, match="choose one of lv_endo"):
        surface_index("lv")


class Toy(Method):
    @dataclass(frozen=True)
    class Params:
        steps: int = 10
        scale: float = 1.0
        flag: bool = False
        dims: tuple = (1, 2)

        def validate(self):
            if self.steps < 1:
                raise ValueError("steps must be >= 1")

    needs = frozenset({"normals"})

    def fit(self, observation, context):
        raise RuntimeError


def test_make_params_checks_types_and_names():
    p = Toy.make_params({"steps": 3.0, "scale": 2, "dims": [3, 4]})
    assert p == Toy.Params(steps=3, scale=2.0, dims=(3, 4)) and isinstance(p.steps, int)
    for bad, msg in [({"stepz": 1}, "unknown parameter(s) stepz"), ({"steps": 2.5}, "must be an integer"),
                     ({"flag": 1}, "must be true or false"), ({"scale": "x"}, "must be a number"),
                     ({"steps": 0}, "steps must be >= 1")]:
        with pytest.raises(ValueError) as err:
            Toy.make_params(bad, where="suite.toml")
        assert msg in str(err.value) and str(err.value).startswith("suite.toml: ")


def test_check_refuses_missing_normals_before_work():
    obs = Observation(points=np.zeros((1, 3)), surface=[0], sdf=[0])
    with pytest.raises(ObservationError, match="needs oriented normals"):
        Toy().check(obs, Context())


class Half(Reconstruction):
    def _predictive(self, points, surface):
        return Predictive.point(np.zeros(len(points)))

    def _mesh(self, surface, resolution):
        return np.zeros((3, 3)), np.array([[0, 1, 2]])


def test_reconstruction_refuses_uncovered_surfaces():
    rec = Half(covers=(1, 0))
    assert rec.covers == (0, 1) and len(rec.predictive(np.zeros((4, 3)), "lv_epi")) == 4
    with pytest.raises(ObservationError, match="does not cover surface rv_endo"):
        rec.predictive(np.zeros((1, 3)), 2)
    ctx = Context(seed=5)
    assert ctx.rng(1).normal() == Context(seed=5).rng(1).normal() != ctx.rng(2).normal()


class Recorder(Method):
    """Returns whatever `result` says and records whether fit ran."""

    name = "recorder"

    @dataclass(frozen=True)
    class Params:
        pass

    needs = frozenset({"normals"})

    def __init__(self, result=None):
        super().__init__()
        self.result, self.fitted = result, False

    def fit(self, observation, context):
        self.fitted = True
        if isinstance(self.result, Exception):
            raise self.result
        return self.result


def _with_normals():
    return Observation(points=np.zeros((1, 3)), surface=[0], sdf=[0], normals=np.ones((1, 3)), normals_source="oracle")


def test_run_is_final():
    with pytest.raises(TypeError, match="overrides Method.run, which is final"):
        class Sneaky(Toy):
            def run(self, observation, context):
                return None


def test_run_refuses_before_fit():
    method = Recorder(Half(covers=(0,)))
    with pytest.raises(ObservationError, match="needs oriented normals"):
        method.run(Observation(points=np.zeros((1, 3)), surface=[0], sdf=[0]), Context())
    assert not method.fitted
    assert method.run(_with_normals(), Context()).covers == (0,) and method.fitted


@pytest.mark.parametrize("result,error,message", [
    ({"mean": 0}, TypeError, "method 'recorder': fit() returned dict, not a Reconstruction"),
    (Half(covers=()), ValueError, "method 'recorder': the reconstruction covers no surface"),
    (Half(covers=(0, 4)), ValueError, "method 'recorder': covers (0, 4) must list distinct surface indices 0..3"),
    (Half(covers=(0,), diagnostics={"err": np.zeros(3)}), TypeError,
     "method 'recorder': diagnostic 'err' is a ndarray"),
    (ObservationError("too few points"), RuntimeError, "method 'recorder' refused the observation inside fit()"),
])
def test_run_validates_what_fit_returns(result, error, message):
    with pytest.raises(error) as err:
        Recorder(result).run(_with_normals(), Context())
    assert message in str(err.value)
