"""Hierarchical bootstrap, paired tests, Holm and tied ranks against known cases and simulation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import binom, permutation_test

from shapeuq.metrics.comparison import (badness, hierarchical_bootstrap, holm, paired, paired_comparison,
                                        sign_flip_p, tied_ranks, wilcoxon_p)


def test_holm_matches_a_hand_computation():
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> monotone 0.06
    assert np.allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    assert np.allclose(holm([0.5, 0.9]), [1.0, 1.0])
    assert holm([]).size == 0


def test_sign_flip_p_is_exact_against_enumeration_and_scipy():
    d = np.array([1.0, 2.0, 3.0, -0.5, 0.7])
    flips = [abs(np.mean(np.array(s) * d)) >= abs(d.mean()) - 1e-12 for s in itertools.product([-1, 1], repeat=5)]
    assert sign_flip_p(d) == pytest.approx(np.mean(flips), abs=1e-15)
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=9), rng.normal(0.8, 1.0, size=9)
    ref = permutation_test((y, x), lambda a, b: np.mean(a - b), permutation_type="samples",
                           n_resamples=np.inf, alternative="two-sided").pvalue
    assert sign_flip_p(y - x) == pytest.approx(ref, rel=1e-12)
    # above the exact limit: the Monte Carlo p is close to the large-sample normal answer
    big = rng.normal(0.3, 1.0, size=40)
    from scipy.stats import norm
    z = abs(big.mean()) / (np.sqrt(np.mean(big ** 2)) / np.sqrt(40))
    assert sign_flip_p(big) == pytest.approx(2 * norm.sf(z), abs=0.02)


def test_wilcoxon_exact_small_cases():
    assert wilcoxon_p([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) == pytest.approx(2 / 64)  # all signs alike
    # ranks 1..5 with rank 2 negative: W- = 2, #{W- <= 2} = 3 subsets ({}, {1}, {2}) -> p = 2 * 3/32
    assert wilcoxon_p([0.1, -0.2, 0.3, 0.4, 0.5]) == pytest.approx(6 / 32)
    assert wilcoxon_p([0.0, 0.0]) == 1.0


def test_hierarchical_bootstrap_covers_the_mean_at_its_nominal_rate():
    true_mean, covered = 3.0, 0
    for k in range(200):
        rng = np.random.default_rng(k)
        hearts = np.repeat(np.arange(12), 3)
        x = true_mean + rng.normal(0, 1.0, 12)[hearts] + rng.normal(0, 0.5, len(hearts))
        iv = hierarchical_bootstrap(x, hearts, n_boot=1000, seed=k)
        covered += iv.lo <= true_mean <= iv.hi
    # 200 data sets: the count lies in the central 99.8 % of Binomial(200, 0.95)
    assert binom.ppf(0.001, 200, 0.95) <= covered <= binom.ppf(0.999, 200, 0.95)


def test_hierarchical_bootstrap_resamples_hearts_then_repetitions():
    # identical repetitions: the spread comes from the hearts alone, and the estimate is the mean
    # of heart means (a heart with more repetitions does not weigh more)
    hearts = ["a", "a", "a", "b", "c"]
    x = [1.0, 1.0, 1.0, 4.0, 7.0]
    iv = hierarchical_bootstrap(x, hearts, n_boot=4000, seed=1)
    assert iv.estimate == pytest.approx(4.0) and (iv.n_units, iv.n_cells) == (3, 5)
    flat = hierarchical_bootstrap([1.0, 4.0, 7.0], ["a", "b", "c"], n_boot=4000, seed=2)
    assert iv.lo == pytest.approx(flat.lo, abs=0.3) and iv.hi == pytest.approx(flat.hi, abs=0.3)
    # one heart: the repetitions are the units; one value: no interval
    one = hierarchical_bootstrap([1.0, 2.0, 3.0], ["h"] * 3)
    assert one.n_units == 3 and one.lo < 2.0 < one.hi
    assert np.isnan(hierarchical_bootstrap([2.0], ["h"]).lo)
    with pytest.raises(ValueError, match="finite"):
        hierarchical_bootstrap([1.0, np.nan], ["a", "b"])


def test_paired_matches_cells_and_compares_heart_means():
    ref = {("h1", 0): 1.0, ("h1", 1): 1.2, ("h2", 0): 2.0, ("h3", 0): 5.0}
    oth = {("h1", 0): 1.5, ("h1", 1): 1.6, ("h2", 0): 2.1, ("h4", 0): 9.0}
    a, b, hearts = paired(ref, oth)
    assert hearts == ["h1", "h1", "h2"] and np.allclose(b - a, [0.5, 0.4, 0.1])
    cmp = paired_comparison(a, b, hearts)
    assert cmp.difference.estimate == pytest.approx((0.45 + 0.1) / 2)
    assert cmp.p_permutation == pytest.approx(sign_flip_p([0.45, 0.1]))
    with pytest.raises(ValueError, match="match"):
        paired_comparison([1.0], [1.0, 2.0], ["a"])


def _rows(n_hearts, offsets, seed=0, noise=0.05):
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 1.0, n_hearts)  # hearts differ a lot; methods differ by their offsets
    return {name: {(h, r): base[h] + off + noise * rng.standard_normal() for h in range(n_hearts) for r in range(2)}
            for name, off in offsets.items()}


def test_tied_ranks_tie_exactly_the_rows_the_corrected_test_does_not_separate():
    rows = _rows(12, {"a": 0.0, "b": 0.5, "c": 0.5, "d": 1.5})
    assert tied_ranks(rows, "lower") == {"a": 1, "b": 2, "c": 2, "d": 4}
    # the direction turns the order around, and target:v ranks the distance to v
    assert tied_ranks(rows, "higher") == {"d": 1, "b": 2, "c": 2, "a": 4}
    assert tied_ranks({k: rows[k] for k in ("a", "d")}, "target:1.5") == {"d": 1, "a": 2}
    # four hearts: the smallest two-sided sign-flip p is 2/16 > 0.05, so nothing is separated
    assert set(tied_ranks(_rows(4, {"a": 0.0, "b": 0.5, "d": 1.5}), "lower").values()) == {1}
    assert np.allclose(badness(np.array([0.8, 1.0]), "target:0.9"), [0.1, 0.1])
    with pytest.raises(ValueError, match="direction"):
        badness(np.array([1.0]), "info")
