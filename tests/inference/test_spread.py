"""`spread`: a deliberately mis-scaled posterior (the rows the control and the reference comparison
must reject) keeps the draws' mean and the method's key at its default, and scales every deviation."""

import numpy as np
import pytest

from shapeuq.core.params import key_values
from shapeuq.methods.latent_method import scaled_spread
from shapeuq.methods.laplace import LaplaceParams
from shapeuq.methods.mcmc_numpyro import NUTSNumPyro


def test_scaled_spread_scales_deviations_about_the_pooled_mean():
    draws = np.random.default_rng(0).normal(2.0, 3.0, size=(4, 250, 6)).astype(np.float32)
    for factor in (0.8, 1.25):
        out = scaled_spread(draws, factor)
        assert out.dtype == draws.dtype and out.shape == draws.shape
        pooled, scaled = draws.reshape(-1, 6).astype(np.float64), out.reshape(-1, 6).astype(np.float64)
        np.testing.assert_allclose(scaled.mean(0), pooled.mean(0), atol=1e-5)
        np.testing.assert_allclose(scaled.std(0), factor * pooled.std(0), rtol=1e-5)
        # a brute-force computation, draw by draw
        m = pooled.mean(0)
        np.testing.assert_allclose(scaled[17], m + factor * (pooled[17] - m), rtol=1e-5)
    assert scaled_spread(draws, 1.0) is draws


def test_spread_joins_the_key_only_when_it_is_not_one():
    assert "spread" not in key_values(LaplaceParams())
    assert key_values(LaplaceParams(spread=0.8))["spread"] == 0.8
    assert "spread" not in key_values(NUTSNumPyro.make_params({"chains": 4}))


def test_spread_must_be_positive_and_calibrated_rows_refuse_it():
    from shapeuq.core.params import ParamError
    from shapeuq.methods.calibrated import ConformalLaplace, calibration_key

    with pytest.raises(ParamError, match="spread"):
        NUTSNumPyro.make_params({"spread": 0.0})
    with pytest.raises(ValueError, match="leave spread at 1"):
        ConformalLaplace.make_params({"spread": 0.8})
    assert "spread" not in calibration_key(ConformalLaplace.make_params({}))


def test_a_mis_scaled_laplace_has_the_same_mean_and_a_scaled_spread(linear_atlas, make_obs):
    from shapeuq.core.types import Context
    from shapeuq.methods.laplace import Laplace

    obs = make_obs(linear_atlas, k=60)
    settings = {"n_maps": 2, "map_steps": 300, "map_lr": 0.05, "samples": 500, "zeta2": 0.5, "likelihood": "sum"}
    fits = {f: Laplace(Laplace.make_params({**settings, "spread": f})).run(obs, Context(seed=2, atlas=linear_atlas))
            for f in (1.0, 0.8)}
    base, scaled = (fits[f].artifacts["latent_samples"].reshape(-1, linear_atlas.latent_dim).astype(np.float64)
                    for f in (1.0, 0.8))
    np.testing.assert_allclose(scaled.mean(0), base.mean(0), atol=1e-4)
    np.testing.assert_allclose(scaled.std(0), 0.8 * base.std(0), rtol=1e-4)
    points = obs.points[:20]
    wide, narrow = (fits[f].predictive(points, 0) for f in (1.0, 0.8))
    np.testing.assert_allclose(narrow.std, 0.8 * wide.std, rtol=1e-3)  # the linear atlas: the predictive scales too
