"""Every sampler on both engines recovers a known Gaussian within a few Monte Carlo standard errors.

Targets: a 64-dimensional correlated Gaussian (the sampler cores) and the exactly Gaussian
posterior of the linear test atlas (the registered methods, through `fit`). MCSEs use bulk ESS.
"""

import arviz as az
import numpy as np
import pytest

from shapeuq.core.types import Context
from shapeuq.methods.laplace import Laplace, laplace_components
from shapeuq.methods.deepsdf.posterior import TorchPosterior
from shapeuq.methods.mcmc_numpyro import DenseHMCNumPyro, DenseNUTSNumPyro, HMCNumPyro, NUTSNumPyro, WarmNUTSNumPyro
from shapeuq.methods.numpyro_engine import Kernel, Schedule, run_numpyro
from shapeuq.methods.mcmc_pyro import HMCPyro, NUTSPyro, run_pyro

Z_MAX = 4.5  # max |z-score| over all checked statistics (64-128 of them at once)


def _ess(draws):
    """Bulk ESS per coordinate of draws (chains, n, P), capped at the number of draws.

    The cap keeps the MCSE conservative where HMC's antithetic draws give ESS > N.
    """
    ess = az.ess(az.convert_to_dataset({"x": draws}), method="bulk")["x"].values
    return np.minimum(ess, draws.shape[0] * draws.shape[1])


def _mcse(x):
    """Conservative MCSE of the mean of x (chains, n, P): the larger of the ESS-based and the
    batch-means estimate (HMC with a fixed path length can fool the ESS estimator)."""
    flat = x.reshape(-1, x.shape[-1])
    by_ess = flat.std(0) / np.sqrt(_ess(x))
    c, n = x.shape[:2]
    nb = max(2, 20 // c)
    batches = x[:, : n - n % nb].reshape(c, nb, -1, x.shape[-1]).mean(2).reshape(c * nb, -1)
    return np.maximum(by_ess, batches.std(0, ddof=1) / np.sqrt(c * nb))


def assert_gaussian(draws, mean, cov):
    """Mean and the variance along each eigen-direction of cov agree within Z_MAX MCSEs."""
    lam, vec = np.linalg.eigh(cov)
    proj = (draws - mean) @ vec  # (chains, n, P), independent N(0, lam) coordinates under the target
    flat = proj.reshape(-1, proj.shape[-1])
    z_mean = flat.mean(0) / _mcse(proj)
    z_var = (np.mean(flat ** 2, 0) - lam) / _mcse(proj ** 2)
    assert np.abs(z_mean).max() < Z_MAX, f"means off by {np.abs(z_mean).max():.1f} MCSE"
    assert np.abs(z_var).max() < Z_MAX, f"variances off by {np.abs(z_var).max():.1f} MCSE"


@pytest.fixture(scope="module")
def gauss64():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(64, 64)))
    cov = (q * np.linspace(0.3, 3.0, 64)) @ q.T
    mean = rng.normal(size=64)
    return mean, cov, np.linalg.inv(cov), rng.normal(size=(2, 64)).astype(np.float32)


@pytest.mark.parametrize("kernel", ["nuts", pytest.param("hmc", marks=pytest.mark.slow)])
def test_pyro_64d_correlated_gaussian(gauss64, kernel):
    import torch

    mean, cov, prec, init = gauss64
    p, m = torch.tensor(prec, dtype=torch.float32), torch.tensor(mean, dtype=torch.float32)
    res = run_pyro(lambda z: 0.5 * (z - m) @ p @ (z - m), init, kernel=kernel, warmup=150, samples=250, seed=1)
    assert res.samples.shape == (2, 250, 64)
    assert_gaussian(res.samples, mean, cov)
    assert res.grad_evals >= res.num_steps.sum() and res.divergences == 0


@pytest.mark.parametrize("kernel", ["nuts", pytest.param("hmc", marks=pytest.mark.slow)])
def test_numpyro_64d_correlated_gaussian(gauss64, kernel):
    import jax.numpy as jnp

    mean, cov, prec, init = gauss64
    p, m = jnp.asarray(prec, jnp.float32), jnp.asarray(mean, jnp.float32)
    res = run_numpyro(lambda z: 0.5 * (z - m) @ p @ (z - m), init, Kernel(kernel), Schedule(150, 250), seed=1)
    assert res.samples.shape == (2, 250, 64)
    assert_gaussian(res.samples, mean, cov)
    assert 0.6 < res.accept_rate < 0.99 and res.divergences == 0


def test_dense_metric_recovers_an_ill_conditioned_correlated_gaussian_and_whitens_it():
    """Condition number 1000 along rotated axes: the dense adapted metric recovers the closed-form
    mean and covariance, and its trees are far shorter than the diagonal metric's on the same target."""
    import jax.numpy as jnp

    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    cov = (q * np.geomspace(0.01, 10.0, 6)) @ q.T
    mean = rng.normal(size=6)
    p, m = jnp.asarray(np.linalg.inv(cov), jnp.float32), jnp.asarray(mean, jnp.float32)
    init = rng.normal(size=(2, 6)).astype(np.float32)
    potential = lambda z: 0.5 * (z - m) @ p @ (z - m)  # noqa: E731
    dense = run_numpyro(potential, init, Kernel("nuts", dense_mass=True), Schedule(400, 400), seed=2)
    diag = run_numpyro(potential, init, Kernel("nuts"), Schedule(400, 400), seed=2)
    assert_gaussian(dense.samples, mean, cov)
    flat = dense.samples.reshape(-1, 6)
    np.testing.assert_allclose(np.cov(flat, rowvar=False), cov, atol=0.15 * np.sqrt(np.outer(np.diag(cov), np.diag(cov))).max())
    assert dense.divergences == 0
    assert dense.num_steps.mean() < 0.5 * diag.num_steps.mean(), (dense.num_steps.mean(), diag.num_steps.mean())


def test_nuts_reports_per_draw_tree_depth_and_saturation(gauss64):
    import jax.numpy as jnp

    mean, cov, prec, init = gauss64
    p = jnp.asarray(prec, jnp.float32)
    res = run_numpyro(lambda z: 0.5 * z @ p @ z, init, Kernel("nuts", max_tree_depth=2), Schedule(20, 30), seed=3)
    assert res.tree_depth.shape == (2, 30) and res.tree_depth.max() <= 2
    d = res.diagnostics()
    # depth 2 is reached by every tree of 2 or 3 leapfrog steps (the last doubling may stop early)
    assert d["tree_depth_saturation"] == pytest.approx(np.mean(res.num_steps >= 2))
    assert res.artifacts()["divergent"].shape == (2, 30) and d["divergences"] == res.artifacts()["divergent"].sum()


def test_numpyro_same_seed_same_numbers(gauss64):
    import jax.numpy as jnp

    mean, cov, prec, init = gauss64
    p = jnp.asarray(prec, jnp.float32)
    a = run_numpyro(lambda z: 0.5 * z @ p @ z, init, Kernel("hmc"), Schedule(10, 5), seed=3)
    b = run_numpyro(lambda z: 0.5 * z @ p @ z, init, Kernel("hmc"), Schedule(10, 5), seed=3)
    np.testing.assert_array_equal(a.samples, b.samples)


def test_laplace_is_exact_on_linear_atlas(linear_atlas, make_obs):
    obs = make_obs(linear_atlas, k=60)
    mean, cov = linear_atlas.exact_posterior(obs, zeta2=0.5, likelihood="sum")
    post = TorchPosterior(linear_atlas, obs, zeta2=0.5, likelihood="sum")
    comps = laplace_components(post, mean[None])
    np.testing.assert_allclose(comps.covariances[0], cov, rtol=1e-3, atol=1e-4 * np.abs(cov).max())
    assert comps.n_repaired == 0
    rec = Laplace(Laplace.make_params({"n_maps": 3, "map_steps": 400, "map_lr": 0.05, "samples": 2000,
                                       "zeta2": 0.5, "likelihood": "sum"})).run(obs, Context(seed=2, atlas=linear_atlas))
    draws = rec.artifacts["latent_samples"]
    assert draws.shape == (1, 2000, linear_atlas.latent_dim)
    np.testing.assert_allclose(rec.artifacts["map_latents"], np.broadcast_to(mean, (3, len(mean))),
                               atol=0.02 * np.sqrt(np.diag(cov)).min())
    assert_gaussian(draws, mean, cov)


def test_laplace_repairs_indefinite_hessian_and_evidence_weights():
    from shapeuq.methods.laplace import LaplaceComponents

    comps = LaplaceComponents(means=np.zeros((2, 2)), eigvals=np.array([[1.0, 4.0], [1.0, 1.0]]),
                              eigvecs=np.stack([np.eye(2)] * 2), values=np.array([0.0, 0.0]), n_repaired=0)
    # equal potentials: the component with the larger det(H) (narrower) has evidence ratio 1/2
    w = comps.weights("evidence")
    assert w[0] / w[1] == pytest.approx(0.5)
    np.testing.assert_allclose(comps.weights("equal"), [0.5, 0.5])


MCMC_METHODS = [NUTSPyro, HMCPyro, NUTSNumPyro, DenseNUTSNumPyro, pytest.param(HMCNumPyro, marks=pytest.mark.slow),
                pytest.param(WarmNUTSNumPyro, marks=pytest.mark.slow), pytest.param(DenseHMCNumPyro, marks=pytest.mark.slow)]


@pytest.mark.parametrize("cls", MCMC_METHODS, ids=lambda c: getattr(c, "name", None))
def test_methods_recover_linear_atlas_posterior(linear_atlas, make_obs, cls):
    obs = make_obs(linear_atlas, k=60)
    mean, cov = linear_atlas.exact_posterior(obs)
    params = cls.make_params({"chains": 2, "warmup": 100, "samples": 200, "n_predictive": 50, "map_steps": 150})
    rec = cls(params).run(obs, Context(seed=5, atlas=linear_atlas))
    draws = rec.artifacts["latent_samples"]
    assert draws.shape == (2, 200, linear_atlas.latent_dim) and draws.dtype == np.float32
    assert_gaussian(draws, mean, cov)
    d = rec.diagnostics
    for key in ("grad_evals", "warmup_s", "sampling_s", "accept_rate", "divergences", "step_size", "tree_depth_mean"):
        assert np.isfinite(d[key]), key
    # what a convergence check reads: per-chain draws, per-draw steps, tree depths and divergences
    for key in ("num_steps", "tree_depth", "divergent"):
        assert rec.artifacts[key].shape == (2, 200), key
    assert d["divergences"] == rec.artifacts["divergent"].sum() and d["chains"] == 2
    assert ("tree_depth_saturation" in d) == (cls.Params().__class__.__name__.find("NUTS") >= 0)
    assert d["grad_evals"] >= 2 * 300
    # the predictive is the atlas SDF over the (thinned) draws
    pts = obs.points[:7]
    pred = rec.predictive(pts, 1)
    assert pred.samples.shape == (50, 7)
    np.testing.assert_allclose(pred.mean, linear_atlas.sdf_mm_numpy(pts, rec.z_samples)[..., 1].mean(0), rtol=1e-5)


def test_pyro_and_numpyro_agree_in_distribution(linear_atlas, make_obs):
    """Two-sample test of means and variances of the two engines' NUTS draws on the same posterior."""
    obs = make_obs(linear_atlas, k=40, seed=7)
    out = []
    for cls in (NUTSPyro, NUTSNumPyro):
        params = cls.make_params({"chains": 2, "warmup": 100, "samples": 250, "prior": "data", "likelihood": "sum",
                                  "zeta2": 2.0})
        out.append(cls(params).run(obs, Context(seed=11, atlas=linear_atlas)).artifacts["latent_samples"])
    (a, b) = out
    ea, eb = _ess(a), _ess(b)
    va, vb = a.reshape(-1, a.shape[-1]).var(0), b.reshape(-1, b.shape[-1]).var(0)
    z = (a.mean((0, 1)) - b.mean((0, 1))) / np.sqrt(va / ea + vb / eb)
    assert np.abs(z).max() < Z_MAX
    z_var = (va - vb) / np.sqrt(2 * va**2 / ea + 2 * vb**2 / eb)
    assert np.abs(z_var).max() < Z_MAX


def test_compilation_cache_is_locked_and_bounded(tmp_path):
    """The persistent XLA cache is on, with a size limit (which bounds it on disk and makes JAX lock
    it around reads and writes). A given path (the benchmarks' fresh cache) replaces the default; a
    later plain call (a fit) keeps it."""
    import jax

    from shapeuq.methods.numpyro_engine import enable_compilation_cache

    enable_compilation_cache()
    assert jax.config.jax_compilation_cache_dir
    assert jax.config.jax_compilation_cache_max_size > 0
    enable_compilation_cache(str(tmp_path))
    enable_compilation_cache()
    assert jax.config.jax_compilation_cache_dir == str(tmp_path)
