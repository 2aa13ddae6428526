"""Noise inference: zeta^2 ~ U(0, 10) sampled jointly with z recovers the exact marginal posterior of
zeta^2 on the linear atlas (computed by 1-D quadrature of the Gaussian marginal likelihood)."""

import numpy as np
import pytest

from shapeuq.core.types import Context
from shapeuq.methods.mcmc_numpyro import NUTSNumPyro
from shapeuq.methods.mcmc_pyro import NUTSPyro


def exact_zeta2_posterior(atlas, obs):
    """(mean, std) of zeta^2 | Y under the "sum" likelihood and the paper prior, by quadrature on (0, 10).

    Y ~ N(A mu + b, A Sigma A^T + zeta^2 I); one eigendecomposition of A Sigma A^T serves every zeta^2.
    """
    a, b = atlas.design(obs.points)
    rows = a[np.arange(len(obs)), obs.surface]
    off = b[np.arange(len(obs)), obs.surface]
    mu, cov = atlas.prior("paper")
    e, u = np.linalg.eigh(rows @ cov @ rows.T)
    y = u.T @ (obs.sdf - rows @ mu - off)
    grid = np.linspace(1e-3, 10.0, 20000)
    var = np.clip(e, 0.0, None)[None, :] + grid[:, None]
    logp = -0.5 * np.sum(y[None, :] ** 2 / var + np.log(var), axis=1)
    w = np.exp(logp - logp.max())
    w /= w.sum()
    m = np.sum(w * grid)
    return m, np.sqrt(np.sum(w * (grid - m) ** 2))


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
                              "zeta2": 1.0, "n_predictive": 20})
    rec = cls(params).fit(obs, Context(seed=4, atlas=linear_atlas))
    z2 = rec.artifacts["zeta2_samples"]
    assert z2.shape == (2, 200) and np.all((z2 > 0) & (z2 < 10))
    assert rec.artifacts["latent_samples"].shape == (2, 200, linear_atlas.latent_dim)
    d = rec.diagnostics
    # posterior mean within 4.5 MCSE (ESS-based, with a floor of 100 draws' worth of independence)
    import arviz as az

    ess = min(float(az.ess(z2[..., None].transpose(0, 1, 2)[..., 0], method="bulk")), 400.0)
    assert abs(d["zeta2_mean"] - m) < 4.5 * s / np.sqrt(min(ess, 100.0))
    assert d["zeta2_std"] == pytest.approx(s, rel=0.35)
