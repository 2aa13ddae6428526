"""The convergence gate against brute-force formulas (Vehtari et al. 2021) and on synthetic chains."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from shapeuq.metrics.convergence import (ESS_BULK_MIN, RHAT_MAX, chain_diagnostics, ess_bulk, ess_cap, ess_tail,
                                         fraction_at_cap, rhat, tree_depth_saturation, unconverged_reason)


# ---- brute force, written from the paper's equations ---------------------------------------------
def split(x):  # (chains, draws) -> (2 chains, draws // 2): first and last halves
    half = x.shape[1] // 2
    return np.concatenate([x[:, :half], x[:, -half:]])


def rank_normal(x):
    r = stats.rankdata(x.reshape(-1)).reshape(x.shape)
    return stats.norm.ppf((r - 3 / 8) / (x.size + 1 / 4))


def plain_rhat(x):
    n = x.shape[1]
    b = n * np.var(x.mean(axis=1), ddof=1)
    w = np.mean(np.var(x, axis=1, ddof=1))
    return np.sqrt(((n - 1) / n * w + b / n) / w)


def brute_rhat(x):
    s = split(x)
    folded = np.abs(s - np.median(s))
    return max(plain_rhat(rank_normal(s)), plain_rhat(rank_normal(folded)))


def brute_ess(x):
    """Multi-chain ESS with Geyer's initial positive then monotone sequence and the 1/log10 N clamp."""
    m, n = x.shape
    xc = x - x.mean(axis=1, keepdims=True)
    acov = np.array([[np.dot(c[: n - t], c[t:]) / n for t in range(n)] for c in xc])  # biased autocovariance
    w = np.mean(acov[:, 0]) * n / (n - 1)
    var_plus = w * (n - 1) / n + (np.var(x.mean(axis=1), ddof=1) if m > 1 else 0.0)
    rho = 1 - (w - acov.mean(axis=0)) / var_plus
    rho[0] = 1.0
    pairs = []
    for t in range(0, n - 1, 2):
        p = rho[t] + rho[t + 1]
        if p < 0:
            break
        pairs.append(p)
    for i in range(1, len(pairs)):  # initial monotone sequence
        pairs[i] = min(pairs[i], pairs[i - 1])
    tau = -1 + 2 * sum(pairs)
    # ArviZ's loop stops one pair early at the series' end and adds the last positive even term;
    # on chains long against their autocorrelation the two agree to rounding
    return m * n / max(tau, 1 / np.log10(m * n))


def brute_ess_bulk(x):
    return brute_ess(rank_normal(split(x)))


def brute_ess_tail(x):
    out = []
    for p in (0.05, 0.95):
        q = np.quantile(x, p)
        out.append(brute_ess(split((x <= q).astype(float))))
    return min(out)


# ---- tests ------------------------------------------------------------------------------------------
def test_rhat_matches_brute_force(ar1):
    rng = np.random.default_rng(0)
    x = ar1(rng, 0.6, 4, 400, dims=3) + np.array([0.0, 0.1, 0.0, 0.3])[:, None, None]
    want = [brute_rhat(x[:, :, d]) for d in range(3)]
    np.testing.assert_allclose(rhat(x), want, rtol=1e-10)


@pytest.mark.parametrize("phi", [0.0, 0.7])
def test_bulk_and_tail_ess_match_brute_force(phi, ar1):
    x = ar1(np.random.default_rng(1), phi, 4, 1000, dims=2)
    np.testing.assert_allclose(ess_bulk(x), [brute_ess_bulk(x[:, :, d]) for d in range(2)], rtol=0.01)
    np.testing.assert_allclose(ess_tail(x), [brute_ess_tail(x[:, :, d]) for d in range(2)], rtol=0.01)


def test_ess_is_capped_at_n_log10_n_as_arviz_does(ar1):
    # antithetic chains: true ESS = N (1 - phi) / (1 + phi) = 19 N, far above the cap
    x = ar1(np.random.default_rng(2), -0.9, 4, 501, dims=5)
    cap = ess_cap(4, 501)
    assert cap == pytest.approx(2000 * np.log10(2000))  # 4 x 501 draws: the split drops each middle one
    np.testing.assert_allclose(ess_bulk(x), cap, rtol=1e-12)
    assert fraction_at_cap(ess_bulk(x), 4, 501) == 1.0
    iid = np.random.default_rng(3).standard_normal((4, 500, 5))
    assert fraction_at_cap(ess_bulk(iid), 4, 500) == 0.0


def test_tree_depth_saturation_hand_case():
    # depths ceil(log2(n + 1)): 1 -> 1, 3 -> 2, 7 -> 3, 5 -> 3, 15 -> 4
    assert tree_depth_saturation(np.array([[1, 3, 7], [5, 15, 7]]), 3) == pytest.approx(4 / 6)
    with pytest.raises(ValueError, match="max_tree_depth"):
        tree_depth_saturation(np.ones(3), 0)


def test_converged_chains_pass_the_gate():
    x = np.random.default_rng(4).standard_normal((4, 1000, 6))
    out = chain_diagnostics(x)
    assert out["rhat_max"] <= RHAT_MAX and out["ess_bulk_min"] >= ESS_BULK_MIN
    assert unconverged_reason({**out, "divergences": 0.0}) == ""


def test_unconverged_chains_are_flagged_with_the_reason(ar1):
    rng = np.random.default_rng(5)
    stuck = ar1(rng, 0.98, 4, 300, dims=4) + np.array([0.0, 0.0, 0.0, 1.0])[:, None, None]
    out = chain_diagnostics(stuck)
    reason = unconverged_reason(out)
    assert "R-hat" in reason and "bulk ESS" in reason and "tail ESS" in reason
    ok = chain_diagnostics(rng.standard_normal((4, 1000, 2)))
    assert "3 divergent transitions" == unconverged_reason({**ok, "divergences": 3.0})
    one_chain = chain_diagnostics(rng.standard_normal((1, 4000, 2)))
    assert "fewer than 2 chains" in unconverged_reason(one_chain)
