"""The data prior's covariance candidates against brute force, its selection file and the SBC directions."""

import json

import numpy as np
import pytest
from scipy import optimize, stats

from shapeuq.methods.deepsdf.covariance import (candidate, gaussian_loglik, heldout_scores, ledoit_wolf_weight,
                                                oas_weight, ppca, shrunk)


def test_gaussian_loglik_matches_scipy():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 5))
    cov, mean, x = a @ a.T + np.eye(5), rng.normal(size=5), rng.normal(size=(7, 5))
    np.testing.assert_allclose(gaussian_loglik(x, mean, cov), stats.multivariate_normal(mean, cov).logpdf(x))


def _oracle_weight(true_cov, n, rng, reps=300):
    """argmin over a grid of the Monte Carlo mean Frobenius error of the shrunk sample covariance."""
    grid = np.linspace(0, 1, 101)
    err = np.zeros_like(grid)
    weights = []
    for _ in range(reps):
        x = rng.multivariate_normal(np.zeros(len(true_cov)), true_cov, size=n)
        xc = x - x.mean(0)
        s = xc.T @ xc / n
        err += [np.sum((shrunk(s, w) - true_cov) ** 2) for w in grid]
        weights.append((oas_weight(x), ledoit_wolf_weight(x)))
    return grid[np.argmin(err)], np.mean(weights, axis=0)


@pytest.mark.parametrize("spectrum", [np.ones(12), np.geomspace(4, 0.25, 12)])
def test_oas_and_ledoit_wolf_weights_approach_the_oracle(spectrum):
    oracle, (oas, lw) = _oracle_weight(np.diag(spectrum), 15, np.random.default_rng(1))
    assert abs(oas - oracle) < 0.12 and abs(lw - oracle) < 0.2


def test_ppca_is_the_maximum_likelihood_low_rank_plus_noise_covariance():
    rng = np.random.default_rng(2)
    w_true = rng.normal(size=(5, 2))
    x = rng.normal(size=(200, 2)) @ w_true.T + 0.3 * rng.normal(size=(200, 5))
    mean, cov = candidate(x, {"kind": "ppca", "rank": 2})

    def nll(theta):  # W (5 x 2) and log s2, optimised numerically
        w, s2 = theta[:10].reshape(5, 2), np.exp(theta[10])
        return -gaussian_loglik(x, mean, w @ w.T + s2 * np.eye(5)).sum()

    best = min((optimize.minimize(nll, rng.normal(size=11), method="BFGS") for _ in range(3)), key=lambda r: r.fun)
    assert -nll(np.zeros(11)) < -best.fun  # the optimiser did move
    assert gaussian_loglik(x, mean, cov).sum() == pytest.approx(-best.fun, abs=1e-3)
    with pytest.raises(ValueError, match="rank"):
        ppca(np.eye(3), 3)


def test_selection_prefers_the_structure_the_held_out_data_have():
    rng = np.random.default_rng(3)
    basis = np.linalg.qr(rng.normal(size=(20, 3)))[0]
    draw = lambda n: (rng.normal(size=(n, 3)) * 2.0) @ basis.T + 0.2 * rng.normal(size=(n, 20))  # noqa: E731
    scores = heldout_scores(draw(30), draw(40))
    names = [s["name"] for s in scores]
    assert names[0].startswith("ppca") and names.index("shrinkage-1") > 5
    iso = heldout_scores(rng.normal(size=(30, 20)), rng.normal(size=(40, 20)))
    best = {s["name"]: s["heldout_loglik"] for s in iso}
    assert best["shrinkage-1"] > best["ppca-8"] and best["shrinkage-1"] > best["shrinkage-0.05"]
    with pytest.raises(ValueError, match="unknown covariance candidate"):
        candidate(rng.normal(size=(4, 3)), {"kind": "wishart"})


def test_atlas_data_prior_follows_its_prior_file(toy_atlas, toy_atlas_path):
    from shapeuq.methods.deepsdf.atlas import ledoit_wolf
    from shapeuq.methods.deepsdf.prior_file import prior_digests, prior_path
    from shapeuq.methods.deepsdf.prior_fit import write_prior_file

    file = prior_path(toy_atlas_path)
    file.unlink(missing_ok=True)
    lw_mean, lw_cov, _ = ledoit_wolf(toy_atlas.training_latents)
    assert prior_digests(toy_atlas_path) == {"prior_sha256": "missing"}
    np.testing.assert_array_equal(toy_atlas.prior("data")[1], lw_cov)  # no file: Ledoit-Wolf
    try:
        rng = np.random.default_rng(4)
        held = toy_atlas.training_latents[:3] + 0.01 * rng.normal(size=(3, toy_atlas.latent_dim))
        write_prior_file(toy_atlas, ["a", "b", "c"], held, np.zeros(3), {"steps": 0})
        entry = json.loads(file.read_text())
        mean, cov = toy_atlas.prior("data")
        np.testing.assert_array_equal(cov, candidate(toy_atlas.training_latents, entry["choice"])[1])
        np.testing.assert_allclose(entry["spectrum"], sorted(np.linalg.eigvalsh(cov), reverse=True))
        np.testing.assert_array_equal(toy_atlas.prior("data-lw")[1], lw_cov)  # the old choice, by name
        assert len(prior_digests(toy_atlas_path)["prior_sha256"]) == 64
        file.write_text(json.dumps({**entry, "atlas_sha256": "0" * 64}))
        with pytest.raises(ValueError, match="another version of atlas"):
            toy_atlas.prior("data")
    finally:
        file.unlink(missing_ok=True)


def test_sbc_directions_are_the_sample_covariance_eigenvectors_with_a_fixed_sign():
    from shapeuq.methods.deepsdf.draws import sbc_directions

    rng = np.random.default_rng(5)
    x = rng.normal(size=(30, 10)) * np.arange(10, 0, -1)  # variance decreasing with the coordinate
    dirs = sbc_directions(x, 4)
    np.testing.assert_allclose(dirs @ dirs.T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(np.abs(dirs), np.abs(np.linalg.eigh(np.cov(x.T, ddof=0))[1][:, ::-1][:, :4].T),
                               atol=1e-10)
    assert np.all(dirs[np.arange(4), np.argmax(np.abs(dirs), axis=1)] > 0)
    assert sbc_directions(x[:5], 8).shape == (4, 10)  # 5 latents: 4 directions with variance
