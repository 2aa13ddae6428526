"""SBC ranks, their uniformity test and the ECE floor against hand and brute-force computations."""

import numpy as np
import pytest
from scipy.stats import chi2

from shapeuq.core.types import ObservationError, Predictive
from shapeuq.metrics.control import ece_floor, sbc_ranks, sbc_uniformity, thinned


def test_sbc_ranks_brute_force():
    rng = np.random.default_rng(0)
    draws, truth = rng.normal(size=(19, 6)), rng.normal(size=6)
    dirs = np.linalg.qr(rng.normal(size=(6, 3)))[0].T
    want = [sum(float(d @ u) < float(truth @ u) for d in draws) for u in dirs]
    assert sbc_ranks(draws, truth, dirs).tolist() == want


def test_sbc_ranks_hand_case():
    draws = np.array([[0.0, 5.0], [1.0, 4.0], [2.0, 3.0]])
    dirs = np.array([[1.0, 0.0], [0.0, 1.0]])
    assert sbc_ranks(draws, np.array([1.5, 10.0]), dirs).tolist() == [2, 3]


def test_thinned_is_even_over_pooled_chains():
    x = np.arange(2 * 10 * 1, dtype=float).reshape(2, 10, 1)
    assert thinned(x, 3)[:, 0].tolist() == [0.0, 10.0, 19.0]
    with pytest.raises(ValueError, match="at least 30"):
        thinned(x, 30)


def test_sbc_uniformity_hand_case():
    # ranks 0..19 in 4 bins of 5 values each; 8 ranks: counts [4, 2, 1, 1], expected 2 each
    counts, p = sbc_uniformity([0, 1, 2, 4, 5, 9, 12, 19], n_draws=19, bins=4)
    assert counts.tolist() == [4, 2, 1, 1]
    stat = sum((c - 2.0) ** 2 / 2.0 for c in [4, 2, 1, 1])  # 3.0
    assert p == pytest.approx(chi2.sf(stat, df=3))
    with pytest.raises(ValueError, match="0..19"):
        sbc_uniformity([20], n_draws=19)


def test_sbc_ranks_of_exchangeable_draws_are_uniform_and_of_biased_ones_are_not():
    rng = np.random.default_rng(1)
    dirs = np.eye(3)[:2]
    good = [sbc_ranks(rng.normal(size=(19, 3)), rng.normal(size=3), dirs) for _ in range(1000)]
    bad = [sbc_ranks(rng.normal(scale=0.5, size=(19, 3)), rng.normal(size=3), dirs) for _ in range(1000)]
    assert sbc_uniformity(np.concatenate(good), n_draws=19, bins=4)[1] > 1e-3
    assert sbc_uniformity(np.concatenate(bad), n_draws=19, bins=4)[1] < 1e-6  # too narrow a posterior piles ranks at the ends


def _coverage_by_hand(samples, truth, q):
    lo, hi = np.quantile(samples, 0.5 - q / 2, axis=0), np.quantile(samples, 0.5 + q / 2, axis=0)
    return np.mean((truth >= lo) & (truth <= hi))


def test_ece_floor_matches_a_hand_computation():
    rng = np.random.default_rng(2)
    samples = rng.normal(size=(12, 40)) + rng.normal(size=(12, 1))  # a shared offset per draw
    pred = Predictive(samples=samples)
    levels = np.arange(1, 21) / 20
    picks = np.unique(np.linspace(0, 11, 8).round().astype(int))
    want = np.mean([np.mean([abs(_coverage_by_hand(np.delete(samples, m, 0), samples[m], q) - q) for q in levels])
                    for m in picks])
    assert ece_floor(pred) == pytest.approx(want, abs=1e-12)


def test_ece_floor_is_small_for_independent_points_and_needs_samples():
    rng = np.random.default_rng(3)
    assert ece_floor(Predictive(samples=rng.normal(size=(200, 4000)))) < 0.02
    with pytest.raises(ObservationError):
        ece_floor(Predictive(mean=np.zeros(3), std=np.ones(3)))
