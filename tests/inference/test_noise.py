"""Noise inference: zeta^2 ~ U(0, 10) sampled jointly with z recovers the exact marginal posterior of
zeta^2 on the linear atlas (computed by 1-D quadrature of the Gaussian marginal likelihood), and the
"observation" predictive S(x, z) + N(0, zeta^2) matches the exact posterior predictive there."""

import numpy as np
import pytest

from shapeuq.core.types import Context
from shapeuq.methods.laplace import Laplace
from shapeuq.methods.mcmc_numpyro import NUTSNumPyro
from shapeuq.methods.mcmc_pyro import NUTSPyro


def _zeta2_weights(atlas, obs, n_grid=20000):
    """(grid of zeta^2 on (0, 10), normalised posterior weights) under the "sum" likelihood and the
    paper prior: Y ~ N(A mu + b, A Sigma A^T + zeta^2 I), one eigendecomposition for every zeta^2."""
    a, b = atlas.design(obs.points)
    rows = a[np.arange(len(obs)), obs.surface]
    off = b[np.arange(len(obs)), obs.surface]
    mu, cov = atlas.prior("paper")
    e, u = np.linalg.eigh(rows @ cov @ rows.T)
    y = u.T @ (obs.sdf - rows @ mu - off)
    grid = np.linspace(1e-3, 10.0, n_grid)
    var = np.clip(e, 0.0, None)[None, :] + grid[:, None]
    logp = -0.5 * np.sum(y[None, :] ** 2 / var + np.log(var), axis=1)
    w = np.exp(logp - logp.max())
    return grid, w / w.sum()


def exact_zeta2_posterior(atlas, obs):
    """(mean, std) of zeta^2 | Y by quadrature (see `_zeta2_weights`)."""
    grid, w = _zeta2_weights(atlas, obs)
    m = np.sum(w * grid)
    return m, np.sqrt(np.sum(w * (grid - m) ** 2))


def exact_predictive_var(atlas, obs, query, surface):
    """Var[S(x, z) + eps] of the joint posterior at query points (Q, 3): a mixture over zeta^2 of the
    Gaussians z | zeta^2, Y (precision A^T A / zeta^2 + Sigma^-1), each plus its noise zeta^2."""
    grid, w = _zeta2_weights(atlas, obs, n_grid=400)
    a, b = atlas.design(obs.points)
    rows, off = a[np.arange(len(obs)), obs.surface], b[np.arange(len(obs)), obs.surface]
    mu, cov = atlas.prior("paper")
    qa, qb = atlas.design(query)
    q = qa[:, surface]
    prior_prec = np.linalg.inv(cov)
    means, vars_ = [], []
    for g in grid:
        c = np.linalg.inv(rows.T @ rows / g + prior_prec)
        m = c @ (rows.T @ (obs.sdf - off) / g + prior_prec @ mu)
        means.append(q @ m + qb[:, surface])
        vars_.append(np.einsum("qd,de,qe->q", q, c, q) + g)
    means, vars_ = np.array(means), np.array(vars_)
    mean = w @ means
    return w @ (vars_ + means**2) - mean**2


def test_quadrature_matches_scipy(linear_atlas, make_obs):
    from scipy.stats import multivariate_normal

    obs = make_obs(linear_atlas, k=30, noise=0.6, seed=3)
    a, b = linear_atlas.design(obs.points)
    rows, off = a[np.arange(30), obs.surface], b[np.arange(30), obs.surface]
    _, cov = linear_atlas.prior("paper")
    grid = np.linspace(0.05, 3.0, 300)
    lp = np.array([multivariate_normal(off, rows @ cov @ rows.T + g * np.eye(30)).logpdf(obs.sdf) for g in grid])
    w = np.exp(lp - lp.max())
    m_ref = np.sum(w * grid) / w.sum()
    m, _ = exact_zeta2_posterior(linear_atlas, obs)
    assert m == pytest.approx(m_ref, rel=2e-2)


@pytest.mark.parametrize("cls", [NUTSPyro, pytest.param(NUTSNumPyro, marks=pytest.mark.slow)],
                         ids=lambda c: getattr(c, "name", None))
def test_noise_inference_recovers_zeta2(linear_atlas, make_obs, cls):
    noise = 0.6
    obs = make_obs(linear_atlas, k=120, noise=noise, seed=3)
    m, s = exact_zeta2_posterior(linear_atlas, obs)
    assert abs(m - noise**2) < 3 * s + 0.05  # identifiable: the exact posterior sits at the true variance
    params = cls.make_params({"chains": 2, "warmup": 100, "samples": 200, "infer_noise": True, "likelihood": "sum",
                              "zeta2": 1.0, "n_predictive": 400, "predictive": "observation"})
    rec = cls(params).run(obs, Context(seed=4, atlas=linear_atlas))
    z2 = rec.artifacts["zeta2_samples"]
    assert z2.shape == (2, 200) and np.all((z2 > 0) & (z2 < 10))
    assert rec.artifacts["latent_samples"].shape == (2, 200, linear_atlas.latent_dim)
    d = rec.diagnostics
    # posterior mean within 4.5 MCSE (ESS-based, with a floor of 100 draws' worth of independence)
    import arviz as az

    ess = min(float(az.ess(z2[..., None].transpose(0, 1, 2)[..., 0], method="bulk")), 400.0)
    assert abs(d["zeta2_mean"] - m) < 4.5 * s / np.sqrt(min(ess, 100.0))
    assert d["zeta2_std"] == pytest.approx(s, rel=0.35)

    # the observation predictive: each draw's S(x, z) plus its own N(0, zeta^2), the exact posterior predictive
    query = obs.points[:40] + 0.5
    var = rec.predictive(query, 0).std**2
    exact = exact_predictive_var(linear_atlas, obs, query, 0)
    assert np.mean(var / exact) == pytest.approx(1.0, abs=0.15)
    np.testing.assert_array_equal(rec.predictive(query, 0).samples, rec.predictive(query, 0).samples)


def test_laplace_noise_inference(linear_atlas, make_obs):
    """Laplace in (z, u): its zeta^2 draws centre on the exact posterior of zeta^2."""
    noise = 0.6
    obs = make_obs(linear_atlas, k=120, noise=noise, seed=3)
    m, s = exact_zeta2_posterior(linear_atlas, obs)
    rec = Laplace(Laplace.make_params({"n_maps": 3, "map_steps": 400, "samples": 2000, "infer_noise": True,
                                       "likelihood": "sum", "n_predictive": 50})).run(obs, Context(seed=0, atlas=linear_atlas))
    z2 = rec.artifacts["zeta2_samples"]
    assert z2.shape == (1, 2000) and np.all((z2 > 0) & (z2 < 10))
    assert rec.diagnostics["zeta2_mean"] == pytest.approx(m, abs=0.5 * s + 0.02)
    assert rec.diagnostics["zeta2_std"] == pytest.approx(s, rel=0.3)
    assert rec.diagnostics["grad_evals"] == 3 * 400 + 3 + 3 * (linear_atlas.latent_dim + 1)


def test_observation_predictive_adds_each_draws_noise(linear_atlas):
    """LatentReconstruction(noise_var=...) adds N(0, noise_var_i) to draw i, seeded by the query points."""
    from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction

    rng = np.random.default_rng(0)
    z = rng.normal(size=(4000, linear_atlas.latent_dim)).astype(np.float32)
    noise = np.where(np.arange(4000) % 2 == 0, 0.5, 2.5)
    pts = rng.normal(size=(30, 3)) * 20
    plain = LatentReconstruction(linear_atlas, z).predictive(pts, 1)
    noisy = LatentReconstruction(linear_atlas, z, noise_var=noise).predictive(pts, 1)
    np.testing.assert_allclose(noisy.std**2 - plain.std**2, 1.5, atol=0.25)
    np.testing.assert_allclose(noisy.mean, plain.mean, atol=0.12)
    with pytest.raises(ValueError, match="non-negative"):
        LatentReconstruction(linear_atlas, z, noise_var=-1.0)
    with pytest.raises(ValueError, match="posterior samples"):
        LatentReconstruction(linear_atlas, z[0], noise_var=1.0)
