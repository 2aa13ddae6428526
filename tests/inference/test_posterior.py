"""The one posterior: torch and JAX agree in value and gradient, and both match a numpy hand computation."""

import numpy as np
import pytest
import torch

from shapeuq.methods.deepsdf.posterior import TorchPosterior, jax_potential, zeta2_to_unconstrained


def _numpy_potential(atlas, obs, z, zeta2, prior, sigma, likelihood):
    s = atlas.sdf_mm_numpy(obs.points, z)[np.arange(len(obs)), obs.surface]
    r = s - obs.sdf
    mu, cov = atlas.prior(prior, sigma)
    c = len(obs) if likelihood == "mean" else 1
    d = z - mu
    return 0.5 * np.sum(r * r) / (c * zeta2) + 0.5 * d @ np.linalg.solve(cov, d)


@pytest.mark.parametrize("likelihood,prior,zeta2", [("mean", "paper", 1.0), ("sum", "data", 0.3)])
def test_torch_jax_numpy_agree(linear_atlas, make_obs, likelihood, prior, zeta2):
    import jax

    obs = make_obs(linear_atlas, k=50)
    z = np.random.default_rng(3).normal(size=linear_atlas.latent_dim)
    post = TorchPosterior(linear_atlas, obs, zeta2=zeta2, prior=prior, likelihood=likelihood)
    u_t, g_t = post.potential_and_grad(torch.tensor(z, dtype=torch.float32))
    fn = jax_potential(linear_atlas, obs, zeta2=zeta2, prior=prior, likelihood=likelihood)
    u_j, g_j = jax.jit(jax.value_and_grad(fn))(np.float32(z))
    expected = _numpy_potential(linear_atlas, obs, z, zeta2, prior, None, likelihood)
    assert float(u_t) == pytest.approx(expected, rel=1e-4)
    assert float(u_j) == pytest.approx(expected, rel=1e-4)
    np.testing.assert_allclose(np.asarray(g_j), g_t.numpy(), rtol=1e-3, atol=1e-3 * np.abs(g_t.numpy()).max())
    # the gradient against central finite differences of the float64 numpy potential
    eps = 1e-5
    fd = np.array([(_numpy_potential(linear_atlas, obs, z + eps * e, zeta2, prior, None, likelihood)
                    - _numpy_potential(linear_atlas, obs, z - eps * e, zeta2, prior, None, likelihood)) / (2 * eps)
                   for e in np.eye(len(z))])
    np.testing.assert_allclose(g_t.numpy(), fd, rtol=1e-3, atol=1e-3 * np.abs(fd).max())
    assert post.n_evals == 1


def test_batched_potential_and_counter(linear_atlas, make_obs):
    obs = make_obs(linear_atlas, k=30)
    post = TorchPosterior(linear_atlas, obs)
    zs = torch.randn(5, linear_atlas.latent_dim)
    batch = post.potential(zs)
    single = torch.stack([post.potential(z) for z in zs])
    assert batch.shape == (5,)
    torch.testing.assert_close(batch, single)
    assert post.n_evals == 10


def test_noise_potential_agrees_and_has_jacobian(linear_atlas, make_obs):
    import jax

    obs = make_obs(linear_atlas, k=40)
    for likelihood, n in (("sum", 40), ("mean", 1)):
        post = TorchPosterior(linear_atlas, obs, likelihood=likelihood)
        z = np.random.default_rng(4).normal(size=linear_atlas.latent_dim)
        zeta2 = 0.7
        u = zeta2_to_unconstrained(zeta2)
        theta = np.append(z, u).astype(np.float32)
        u_t = float(post.potential_noise(torch.tensor(theta)))
        u_j = float(jax_potential(linear_atlas, obs, likelihood=likelihood, infer_noise=True)(theta))
        # -log p(zeta2) under U(0,10) is constant; the Jacobian of zeta2 = 10 sigmoid(u) is zeta2 (1 - zeta2/10)
        expected = (_numpy_potential(linear_atlas, obs, z, zeta2, "paper", None, likelihood)
                    + 0.5 * n * np.log(zeta2) - np.log(zeta2 * (1 - zeta2 / 10)))
        assert u_t == pytest.approx(expected, rel=1e-4)
        assert u_j == pytest.approx(expected, rel=1e-4)


def test_clear_errors(linear_atlas, make_obs):
    obs = make_obs(linear_atlas, k=5)
    with pytest.raises(ValueError, match="likelihood"):
        TorchPosterior(linear_atlas, obs, likelihood="median")
    with pytest.raises(ValueError, match="prior"):
        jax_potential(linear_atlas, obs, prior="flat")
    with pytest.raises(ValueError, match="zeta2"):
        zeta2_to_unconstrained(12.0)


@pytest.mark.parametrize("zeta2_max", [10.0, 40.0])
def test_noise_prior_bound_is_a_parameter(linear_atlas, make_obs, zeta2_max):
    """zeta^2 ~ U(0, zeta2_max): the Jacobian of zeta2 = zeta2_max sigmoid(u) is zeta2 (1 - zeta2 / zeta2_max),
    and the transform round-trips for values the paper's bound of 10 refuses."""
    from shapeuq.methods.deepsdf.posterior import zeta2_from_unconstrained

    obs = make_obs(linear_atlas, k=30)
    z = np.random.default_rng(5).normal(size=linear_atlas.latent_dim)
    zeta2 = 0.7 * zeta2_max
    u = zeta2_to_unconstrained(zeta2, zeta2_max)
    assert float(zeta2_from_unconstrained(u, zeta2_max)) == pytest.approx(zeta2, rel=1e-12)
    theta = np.append(z, u).astype(np.float32)
    post = TorchPosterior(linear_atlas, obs, likelihood="sum", zeta2_max=zeta2_max)
    u_t = float(post.potential_noise(torch.tensor(theta)))
    u_j = float(jax_potential(linear_atlas, obs, likelihood="sum", infer_noise=True, zeta2_max=zeta2_max)(theta))
    expected = (_numpy_potential(linear_atlas, obs, z, zeta2, "paper", None, "sum")
                + 0.5 * 30 * np.log(zeta2) - np.log(zeta2 * (1 - zeta2 / zeta2_max)))
    assert u_t == pytest.approx(expected, rel=1e-4)
    assert u_j == pytest.approx(expected, rel=1e-4)
    if zeta2_max > 10:
        with pytest.raises(ValueError, match="zeta2_max"):
            zeta2_to_unconstrained(zeta2)  # the default bound of 10 refuses 28 mm^2
