"""Laplace at converged, distinct modes with evidence weights (`laplace-evidence`), against closed forms:
a Gaussian mixture's modes, covariances and weights, the repair count at a saddle, and the linear
atlas's exactly Gaussian posterior."""

import numpy as np
import pytest
import torch

from shapeuq.core.types import Context
from shapeuq.methods.laplace import LaplaceEvidence, components_at, refine_maps


class GaussianMixture:
    """U(z) = -log sum_i w_i N(z; m_i, S_i), for z (P,) or (M, P)."""

    def __init__(self, weights, means, covs):
        self.weights = np.asarray(weights, dtype=np.float64)
        self.means = np.asarray(means, dtype=np.float64)
        self.covs = np.asarray(covs, dtype=np.float64)
        prec = np.linalg.inv(self.covs)
        self._m = torch.tensor(self.means, dtype=torch.float32)
        self._p = torch.tensor(prec, dtype=torch.float32)
        d = self.means.shape[1]
        self._log_norm = torch.tensor(np.log(self.weights) - 0.5 * d * np.log(2 * np.pi)
                                      - 0.5 * np.linalg.slogdet(self.covs)[1], dtype=torch.float32)

    def potential(self, z):
        diff = z[..., None, :] - self._m  # (..., C, P)
        quad = torch.einsum("...ci,cij,...cj->...c", diff, self._p, diff)
        return -torch.logsumexp(self._log_norm - 0.5 * quad, dim=-1)


def test_evidence_weights_recover_a_mixtures_weights_after_merging_duplicate_maps():
    rng = np.random.default_rng(0)
    weights = [0.5, 0.3, 0.2]
    means = [[0.0, 0.0], [12.0, 3.0], [-4.0, 15.0]]
    covs = [[[1.0, 0.6], [0.6, 0.8]], [[0.3, -0.1], [-0.1, 0.5]], [[2.0, 0.0], [0.0, 0.4]]]
    target = GaussianMixture(weights, means, covs)
    # three or four starts near each mode, up to about one sd away: the MAPs of one mode must merge
    starts = np.concatenate([np.asarray(m) + 0.7 * rng.standard_normal((n, 2)) for m, n in zip(means, (4, 3, 3))])
    refined = refine_maps(target, starts.astype(np.float32), grad_tol=1e-4, max_iter=100, floor=1e-6)
    assert refined.converged.all(), refined.grad_norms
    comps = components_at(target, refined.z, floor=1e-6)
    assert comps.n_repaired == 0 and comps.n_repaired_eigenvalues == 0
    kept = comps.subset(comps.distinct(1.0))
    assert len(kept.means) == 3
    order = np.argsort(kept.means[:, 0])  # modes sorted by x: means[2], means[0], means[1]
    np.testing.assert_allclose(kept.means[order], np.asarray(means)[[2, 0, 1]], atol=1e-3)
    np.testing.assert_allclose(kept.covariances[order], np.asarray(covs)[[2, 0, 1]], rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(kept.weights("evidence")[order], np.asarray(weights)[[2, 0, 1]], atol=1e-3)
    # without merging, the equal-weight mixture over the ten MAPs weights the modes 0.4 / 0.3 / 0.3
    np.testing.assert_allclose(np.sort(comps.weights("equal")), np.full(10, 0.1))


def test_repaired_eigenvalues_at_a_saddle_are_counted():
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    a = (q * np.array([2.0, -1.0, 0.5, -3.0])) @ q.T

    class Saddle:
        def __init__(self):
            self.a = torch.tensor(a, dtype=torch.float32)

        def potential(self, z):
            return 0.5 * torch.einsum("...i,ij,...j->...", z, self.a, z)

    comps = components_at(Saddle(), np.zeros((2, 4)), floor=1.0)
    assert comps.n_repaired == 2 and comps.n_repaired_eigenvalues == 6  # -1, 0.5 and -3 in each
    np.testing.assert_allclose(comps.eigvals[0], [1.0, 1.0, 1.0, 2.0], atol=1e-5)


def test_refine_maps_leaves_a_saddle_for_a_minimum():
    """U = (z1^2 - 1)^2 + z2^2 has a saddle at 0 and minima at (+-1, 0); started beside the saddle,
    L-BFGS and the saddle-free Newton steps end at a minimum within the tolerance."""

    class DoubleWell:
        def potential(self, z):
            return (z[..., 0] ** 2 - 1.0) ** 2 + z[..., 1] ** 2

    refined = refine_maps(DoubleWell(), np.array([[1e-3, 0.2], [-0.4, -0.3]], np.float32), 1e-4, 50, floor=1e-3)
    assert refined.converged.all()
    np.testing.assert_allclose(np.abs(refined.z), [[1.0, 0.0], [1.0, 0.0]], atol=1e-4)


def test_laplace_evidence_is_exact_on_the_linear_atlas(linear_atlas, make_obs):
    obs = make_obs(linear_atlas, k=60)
    mean, cov = linear_atlas.exact_posterior(obs, zeta2=0.5, likelihood="sum")
    params = LaplaceEvidence.make_params({"n_maps": 4, "map_steps": 50, "samples": 4000, "zeta2": 0.5,
                                          "likelihood": "sum", "grad_tol": 1e-3})
    rec = LaplaceEvidence(params).run(obs, Context(seed=2, atlas=linear_atlas))
    d = rec.diagnostics
    assert d["n_maps_converged"] == 4 and d["n_modes"] == 1 and d["map_grad_norm_max"] <= 2e-3
    assert d["n_repaired_hessians"] == 0 and d["n_repaired_eigenvalues"] == 0
    assert d["grad_evals"] > 4 * 50 + 4 * linear_atlas.latent_dim  # Adam, Hessians and the L-BFGS/Newton steps
    np.testing.assert_allclose(rec.artifacts["mixture_weights"], [1.0])
    np.testing.assert_allclose(rec.artifacts["map_latents"][0], mean, atol=1e-3 * np.sqrt(np.diag(cov)).min() + 1e-4)
    draws = rec.artifacts["latent_samples"].reshape(-1, linear_atlas.latent_dim)
    sd = np.sqrt(np.diag(cov))
    assert np.abs((draws.mean(0) - mean) / sd).max() < 4.5 / np.sqrt(4000)  # iid draws
    err = np.linalg.norm(np.cov(draws, rowvar=False) - cov) / np.linalg.norm(cov)
    assert err < 0.1


def test_laplace_evidence_refuses_equal_weights():
    with pytest.raises(ValueError, match="weights"):
        LaplaceEvidence.make_params({"weights": "equal"})
