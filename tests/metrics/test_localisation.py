"""Sparsification, AUSE and Spearman against explicit loops and closed forms; the error-oracle row."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from shapeuq.core.registry import METHODS, METRIC_FUNCTIONS
from shapeuq.core.types import Context, MethodUnavailable, Observation, ObservationError
from shapeuq.methods.references import ErrorOracle, Oracle
from shapeuq.metrics.calibration import calibration
from shapeuq.metrics.localisation import (
    FRACTIONS,
    ause,
    ause_const,
    localisation,
    sparsification,
    sparsification_curve,
    spearman,
)

OBS = Observation(points=np.zeros((1, 3)), surface=[0], sdf=[0.0])


def loop_curve(order: list[int], err: list[float]) -> list[float]:
    """Mean error of the kept points, removing points in the given order, floor(m K / 20) at step m."""
    k = len(err)
    out = []
    for m in range(20):
        n = 0
        while (n + 1) * 20 <= m * k:  # n = floor(m K / 20) without division
            n += 1
        kept = [err[i] for i in order[n:]]
        out.append(sum(kept) / len(kept))
    return out


def loop_order_desc(values: list[float]) -> list[int]:
    """Indices by value descending (selection sort; values assumed distinct)."""
    left, order = list(range(len(values))), []
    while left:
        best = left[0]
        for i in left:
            if values[i] > values[best]:
                best = i
        order.append(best)
        left.remove(best)
    return order


def trapezoid_loop(y: list[float]) -> float:
    return sum(0.05 * (y[i] + y[i + 1]) / 2 for i in range(len(y) - 1))


@pytest.mark.parametrize("k", [20, 23])
def test_curves_and_ause_match_explicit_loops(k):
    rng = np.random.default_rng(5)
    err = np.abs(rng.normal(size=k))
    std = np.abs(err + rng.normal(scale=0.7, size=k))
    e, s = err.tolist(), std.tolist()
    total = sum(e) / k
    by_std = [v / total for v in loop_curve(loop_order_desc(s), e)]
    by_err = [v / total for v in loop_curve(loop_order_desc(e), e)]
    curve, oracle = sparsification(std, err)
    assert np.allclose(curve, by_std, rtol=1e-12) and np.allclose(oracle, by_err, rtol=1e-12)
    assert curve[0] == pytest.approx(1.0) and oracle[0] == pytest.approx(1.0)
    assert ause(curve, oracle) == pytest.approx(trapezoid_loop([a - b for a, b in zip(by_std, by_err)]), rel=1e-12)
    assert ause_const(oracle) == pytest.approx(trapezoid_loop([1 - b for b in by_err]), rel=1e-12)
    assert 0 < ause(curve, oracle) < ause_const(oracle)  # informative std beats a constant one
    assert len(FRACTIONS) == 20 and FRACTIONS[-1] == 0.95


def test_perfect_and_reversed_ordering_closed_form():
    # errors 1..20: removing the m largest leaves mean (21 - m)/2, the m smallest (21 + m)/2
    err = np.arange(1.0, 21.0)
    m = np.arange(20)
    curve, oracle = sparsification(3.0 * err, err)
    assert np.allclose(oracle, (21 - m) / 21) and np.array_equal(curve, oracle)
    assert ause(curve, oracle) == 0.0
    rev, oracle = sparsification(1.0 / err, err)
    assert np.allclose(rev, (21 + m) / 21)
    # difference 2m/21; trapezoid over m = 0..19 with step 0.05: 0.05 (sum 2m/21 - 19/21) = 361/420
    assert ause(rev, oracle) == pytest.approx(361 / 420, rel=1e-12)
    assert ause_const(oracle) == pytest.approx(361 / 840, rel=1e-12)


def test_ties_are_the_expectation_over_tie_orders_and_ignore_input_order():
    rng = np.random.default_rng(9)
    err = np.abs(rng.normal(size=20))
    std = rng.uniform(1, 2, size=20)
    tied = [2, 7, 11, 15]  # ranks 3..6 by std, so the cuts at m = 3, 4, 5 split the group
    std[[0, 5]] = [6.0, 7.0]
    std[tied] = 4.0
    e = err.tolist()
    others = [i for i in loop_order_desc(std.tolist()) if i not in tied]
    curves = [loop_curve(others[:2] + list(p) + others[2:], e) for p in itertools.permutations(tied)]
    expected = np.mean(curves, axis=0)
    assert np.allclose(sparsification_curve(std, err), expected, rtol=1e-12)
    perm = rng.permutation(20)
    assert np.allclose(sparsification_curve(std[perm], err[perm]), expected, rtol=1e-12)
    # all tied (a constant std): the curve is flat at 1, so AUSE equals ause_const
    curve, oracle = sparsification(np.full(20, 0.3), err)
    assert np.allclose(curve, 1.0, rtol=1e-12)
    assert ause(curve, oracle) == pytest.approx(ause_const(oracle), rel=1e-12)
    # no error at all: nothing to localise
    curve, oracle = sparsification(std, np.zeros(20))
    assert np.array_equal(curve, np.ones(20)) and ause(curve, oracle) == 0.0


def loop_ranks(x: list[float]) -> list[float]:
    """Average ranks (1-based): 1 + #smaller + (#equal - 1) / 2."""
    return [1 + sum(v < xi for v in x) + (sum(v == xi for v in x) - 1) / 2 for xi in x]


def test_spearman_against_brute_force_ranks():
    rng = np.random.default_rng(3)
    std = np.round(rng.uniform(size=30), 1)  # rounded: many ties
    err = np.round(np.abs(std + rng.normal(scale=0.3, size=30)), 1)
    rs, re = loop_ranks(std.tolist()), loop_ranks(err.tolist())
    ms, me = sum(rs) / 30, sum(re) / 30
    cov = sum((a - ms) * (b - me) for a, b in zip(rs, re))
    expected = cov / (sum((a - ms) ** 2 for a in rs) * sum((b - me) ** 2 for b in re)) ** 0.5
    assert spearman(std, err) == pytest.approx(expected, rel=1e-12)
    assert spearman(np.full(30, 0.5), err) is None and spearman(std, np.zeros(30)) is None
    with pytest.raises(ValueError, match="one score per error"):
        spearman(std, err[:-1])


def fit(cls, shape, seed=0, **params):
    return cls(cls.make_params(params)).run(OBS, Context(seed=seed, truth=shape))


def test_error_oracle_has_zero_ause_through_the_metric(shape20):
    cls = METHODS.get("error-oracle")
    assert cls is ErrorOracle and cls.reference and cls.needs == frozenset({"truth"})
    with pytest.raises(MethodUnavailable, match="ground-truth"):
        ErrorOracle().run(OBS, Context(seed=0))
    rec = fit(ErrorOracle, shape20, seed=2)
    out = localisation(shape20, OBS, rec, points="gt_band", max_points=500)
    assert METRIC_FUNCTIONS.get("localisation") is localisation
    assert {c.name for c in localisation.columns} >= {"ause", "ause_const", "spearman_std_err"}
    assert out["ause"] == 0.0 and out["ause_const"] > 0.1
    assert out["spearman_std_err"] == pytest.approx(1.0)
    assert all(out[f"spearman_std_err_{s}"] == pytest.approx(1.0) for s in ("lv_endo", "lv_epi", "rv_endo", "rv_epi"))
    assert out["sparsification_curve"].shape == (20,)
    assert np.array_equal(out["sparsification_curve"], out["sparsification_oracle"])
    # the truth lies exactly one std from the mean: AC(q) = 1[q >= 0.70], ECE = 0.28
    cal = calibration(shape20, OBS, rec, points="gt_band", max_points=500)
    assert cal["ac_q65"] == 0.0 and cal["ac_q70"] == 1.0 and cal["ece"] == pytest.approx(0.28, abs=1e-12)
    # same numbers for the same seed, and the error of its mean has the oracle's scale
    again = fit(ErrorOracle, shape20, seed=2).predictive(np.ones((5, 3)), 0)
    first = rec.predictive(np.ones((5, 3)), 0)
    assert np.array_equal(again.mean, first.mean) and np.array_equal(again.std, first.std)
    assert out["ause"] < localisation(shape20, OBS, fit(Oracle, shape20, n_samples=50),
                                      points="gt_band", max_points=500)["ause"]


def test_constant_std_reconstruction_and_not_applicable(shape20, sphere_rec):
    out = localisation(shape20, OBS, sphere_rec(radius=21.0, std=0.4), points="gt_band", max_points=300)
    assert out["spearman_std_err"] is None and out["spearman_std_err_lv_endo"] is None
    assert out["ause"] == pytest.approx(out["ause_const"], rel=1e-9, abs=1e-12)
    with pytest.raises(ObservationError, match="covers no surface"):
        localisation(shape20, OBS, sphere_rec(radius=21.0, covers=()))
