"""The control's power on a linear-Gaussian model whose posterior is known in closed form.

z* ~ N(0, Sigma0) in D = 16 dimensions, y = A z* + N(0, I): the posterior is N(m(y), C). Over 120
replicates, draws of the exact posterior pass SBC (8 principal directions, 99 draws, 10 bins) and
the expected-coverage test of a linear predictive f_k(z) = b_k . z; draws mis-scaled about the
mean by 0.8 or 1.25 fail both at p < 0.01.
"""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.metrics.control import (SBC_DIRECTIONS, SBC_DRAWS, central_rank_distance, central_rank_expectation,
                                     coverage_excess, expected_coverage_test, sbc_ranks, sbc_uniformity)

D, M, K, S, REPLICATES = 16, 6, 40, 100, 120


def _model(rng):
    spectrum = np.geomspace(4.0, 0.25, D)
    q = np.linalg.qr(rng.standard_normal((D, D)))[0]
    prior_cov = (q * spectrum) @ q.T
    a = rng.standard_normal((M, D))
    post_cov = np.linalg.inv(np.linalg.inv(prior_cov) + a.T @ a)
    w, v = np.linalg.eigh(prior_cov)
    directions = v[:, np.argsort(-w)[:SBC_DIRECTIONS]].T
    return prior_cov, a, post_cov, directions


def _replicates(scale: float, seed: int = 0):
    """(SBC ranks (R, 8), coverage excess (R,)) of draws m + scale (z - m), z ~ the exact posterior."""
    rng = np.random.default_rng(seed)
    prior_cov, a, post_cov, directions = _model(rng)
    lp, lc = np.linalg.cholesky(prior_cov), np.linalg.cholesky(post_cov)
    b = rng.standard_normal((K, D))
    ranks, excess = [], []
    for _ in range(REPLICATES):
        z_true = lp @ rng.standard_normal(D)
        y = a @ z_true + rng.standard_normal(M)
        mean = post_cov @ a.T @ y
        draws = mean + scale * rng.standard_normal((max(S, SBC_DRAWS), D)) @ lc.T
        ranks.append(sbc_ranks(draws[:SBC_DRAWS], z_true, directions))
        excess.append(coverage_excess(draws[:S] @ b.T, b @ z_true))
    return np.array(ranks), np.array(excess)


def test_central_rank_expectation_is_exact():
    for s in (1, 2, 7, 100):
        r = np.arange(s + 1)
        samples = np.arange(s, dtype=float)[:, None] + 0.5  # truth r sits above exactly r samples
        want = np.mean([central_rank_distance(samples, np.array([t]))[0] for t in r])
        assert central_rank_expectation(s) == pytest.approx(want)
    assert central_rank_expectation(100) == pytest.approx(0.5, abs=1e-4)


def test_expected_coverage_hand_cases():
    samples = np.arange(9, dtype=float)[:, None] * np.ones((1, 3))  # 9 samples 0..8 at 3 points
    d = central_rank_distance(samples, np.array([4.0, -1.0, 100.0]))
    # truth 4.0 ties sample 4: rank 4.5 of 9 -> |9 - 9| / 10 = 0; outside below/above: |0 - 9| / 10 = 0.9
    np.testing.assert_allclose(d, [0.0, 0.9, 0.9])
    mean, p = expected_coverage_test(np.zeros(5))
    assert mean == 0 and p == 1.0
    with pytest.raises(ValueError, match="at least 3 replicates"):
        expected_coverage_test([0.1, 0.2])


def test_correct_posterior_passes_both_tests():
    ranks, excess = _replicates(1.0)
    assert sbc_uniformity(ranks)[1] > 0.05
    assert expected_coverage_test(excess)[1] > 0.05


@pytest.mark.parametrize("scale", [0.8, 1.25])
def test_mis_scaled_posteriors_are_rejected(scale):
    ranks, excess = _replicates(scale)
    assert sbc_uniformity(ranks)[1] < 0.01
    mean, p = expected_coverage_test(excess)
    assert p < 0.01
    assert (mean < 0) == (scale < 1)  # too narrow: truths in the tails
