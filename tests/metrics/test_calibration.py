"""AC/ECE against closed-form coverage, CRPS against numerical integration of its definition."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate
from scipy.stats import norm

from shapeuq.core.types import ObservationError, Predictive
from shapeuq.metrics.calibration import (
    LEVELS,
    achieved_coverage,
    calibration,
    crps,
    crps_gaussian,
    crps_samples,
    ece,
    evaluation_points,
    level_column,
    sharpness,
)


def narrow_coverage(levels, ratio):
    """Closed-form AC(q) of a Gaussian predictive whose std is `ratio` times the truth's spread."""
    return 2 * norm.cdf(norm.ppf(0.5 + levels / 2) * ratio) - 1


def test_levels_and_column_names():
    assert len(LEVELS) == 20 and LEVELS[0] == 0.05 and LEVELS[-1] == 1.0
    assert level_column(0.05) == "ac_q05" and level_column(1.0) == "ac_q100"


def test_calibrated_gaussian_has_ac_equal_q():
    rng = np.random.default_rng(0)
    k = 40_000
    mean, std = rng.normal(size=k), rng.uniform(0.2, 2.0, size=k)
    truth = mean + std * rng.standard_normal(k)
    ac = achieved_coverage(Predictive(mean=mean, std=std), truth)
    tol = 4 * np.sqrt(LEVELS * (1 - LEVELS) / k) + 1e-12
    assert np.all(np.abs(ac - LEVELS) <= tol)
    assert ac[-1] == 1.0  # the Gaussian's 100% interval is the real line


def test_calibrated_samples_have_ac_equal_q():
    rng = np.random.default_rng(1)
    k, s = 10_000, 200
    mean = rng.normal(size=k)
    samples = mean[None, :] + rng.standard_normal((s, k))
    truth = mean + rng.standard_normal(k)
    ac = achieved_coverage(Predictive(samples=samples), truth)
    # sampling error of AC plus the O(1/S) bias of empirical quantiles
    tol = 4 * np.sqrt(LEVELS * (1 - LEVELS) / k) + 2.0 / s
    assert np.all(np.abs(ac[:-1] - LEVELS[:-1]) <= tol[:-1])
    # exchangeable truth and samples: P(truth within the sample range) = (S - 1) / (S + 1)
    p = (s - 1) / (s + 1)
    assert abs(ac[-1] - p) <= 4 * np.sqrt(p * (1 - p) / k)
    assert ece(ac) < 0.01


@pytest.mark.parametrize("ratio", [0.25, 0.5, 2.0])
def test_miscalibrated_gaussian_matches_closed_form_coverage(ratio):
    rng = np.random.default_rng(2)
    k = 40_000
    truth = rng.standard_normal(k)
    pred = Predictive(mean=np.zeros(k), std=np.full(k, ratio))
    ac = achieved_coverage(pred, truth)
    expected = narrow_coverage(LEVELS, ratio)
    assert np.allclose(ac, expected, atol=4 * np.sqrt(0.25 / k))
    assert ece(ac) == pytest.approx(np.mean(np.abs(expected - LEVELS)), abs=0.01)


def test_ece_is_mean_absolute_gap():
    levels = np.array([0.25, 0.5, 1.0])
    assert ece(np.array([0.35, 0.5, 0.8]), levels) == pytest.approx((0.1 + 0.0 + 0.2) / 3)
    with pytest.raises(ValueError, match="one per level"):
        ece(np.array([0.1, 0.2]), levels)


def crps_by_integration(cdf, y, lo, hi):
    """CRPS(F, y) = int (F(x) - 1{x >= y})^2 dx, numerically."""
    left = integrate.quad(lambda x: cdf(x) ** 2, lo, y, limit=200)[0]
    right = integrate.quad(lambda x: (cdf(x) - 1) ** 2, y, hi, limit=200)[0]
    return left + right


@pytest.mark.parametrize("mu,sd,y", [(0.0, 1.0, 0.3), (2.0, 0.5, -1.0), (-1.0, 3.0, 4.0)])
def test_crps_gaussian_matches_numerical_integration(mu, sd, y):
    ref = crps_by_integration(lambda x: norm.cdf(x, mu, sd), y, mu - 40 * sd, mu + 40 * sd)
    assert crps_gaussian(np.array([mu]), np.array([sd]), np.array([y]))[0] == pytest.approx(ref, rel=1e-6)


def test_crps_gaussian_with_zero_std_is_absolute_error():
    assert np.allclose(crps_gaussian(np.array([1.0, 2.0]), np.zeros(2), np.array([0.0, 5.0])), [1.0, 3.0])


def test_crps_samples_matches_brute_force_and_the_integral_of_the_empirical_cdf():
    rng = np.random.default_rng(3)
    s, k = 7, 5
    x = rng.normal(size=(s, k))
    y = rng.normal(size=k)
    pair = np.abs(x[:, None, :] - x[None, :, :]).sum(axis=(0, 1))  # sum over i != j (i == j adds 0)
    brute = np.abs(x - y).mean(axis=0) - pair / (2 * s * (s - 1))
    ours = crps_samples(x, y)
    assert np.allclose(ours, brute, atol=1e-12)
    # the integral definition applied to the empirical CDF gives the biased V-statistic
    for j in range(k):
        xs = np.sort(x[:, j])

        def ecdf(t, xs=xs):
            return np.searchsorted(xs, t, side="right") / s

        # piecewise-constant integrand: integrate exactly between consecutive breakpoints
        pts = np.sort(np.append(xs, y[j]))
        total = 0.0
        for a, b in zip(pts[:-1], pts[1:]):
            m = 0.5 * (a + b)
            total += (ecdf(m) - float(m >= y[j])) ** 2 * (b - a)
        assert ours[j] == pytest.approx(total - pair[j] / (2 * s * s * (s - 1)), abs=1e-12)


def test_crps_samples_is_unbiased_for_the_gaussian_crps():
    rng = np.random.default_rng(4)
    reps, s = 40_000, 4
    x = rng.standard_normal((s, reps))
    y = np.full(reps, 0.7)
    unbiased = crps_samples(x, y)
    exact = crps_gaussian(np.zeros(1), np.ones(1), np.array([0.7]))[0]
    se = unbiased.std() / np.sqrt(reps)
    assert abs(unbiased.mean() - exact) < 4 * se
    # the plug-in (V-statistic) version is biased by far more than that at S = 4
    pair = np.abs(x[:, None, :] - x[None, :, :]).sum(axis=(0, 1))
    plug_in = unbiased + pair / (2 * s * s * (s - 1))
    assert plug_in.mean() - exact > 10 * se


def test_crps_dispatches_on_predictive_kind():
    y = np.array([0.1, -0.2])
    g = Predictive(mean=np.zeros(2), std=np.ones(2))
    assert np.allclose(crps(g, y), crps_gaussian(np.zeros(2), np.ones(2), y))
    samples = np.random.default_rng(5).normal(size=(50, 2))
    assert np.allclose(crps(Predictive(samples=samples), y), crps_samples(samples, y))


def test_sharpness_of_a_gaussian_is_the_interval_width():
    std = np.array([0.5, 1.0, 2.0])
    assert sharpness(Predictive(mean=np.zeros(3), std=std)) == pytest.approx(2 * norm.ppf(0.95) * std.mean())


def test_non_finite_or_mismatched_predictive_is_rejected():
    with pytest.raises(ValueError, match="not finite"):
        achieved_coverage(Predictive(mean=np.array([np.nan, 0.0]), std=np.ones(2)), np.zeros(2))
    with pytest.raises(ValueError, match="one truth per point"):
        crps(Predictive(mean=np.zeros(3), std=np.ones(3)), np.zeros(2))


def test_evaluation_point_sets(shape20, sphere_rec):
    rec = sphere_rec(21.0)
    pts, truth = evaluation_points(shape20, rec, 0, "gt_surface", max_points=500)
    assert pts.shape == (500, 3) and np.all(truth == 0)
    assert np.allclose(np.abs(shape20.sdf(pts, 0)), 0, atol=1e-4)
    pts, truth = evaluation_points(shape20, rec, 0, "gt_band", band_mm=2.0, max_points=2000)
    assert np.all(np.abs(truth) <= 2.0 + 1e-6) and truth.min() < -1.5 and truth.max() > 1.5
    # the band is symmetric: about half the points lie inside
    assert 0.45 < np.mean(truth < 0) < 0.55
    pts, truth = evaluation_points(shape20, rec, 1, "mesh_nodes", max_points=100)
    assert pts.shape == (100, 3) and np.allclose(np.linalg.norm(pts, axis=1), 21.0)
    assert np.allclose(truth, shape20.sdf(pts, 1))
    with pytest.raises(ValueError, match="mesh_nodes, gt_surface, gt_band"):
        evaluation_points(shape20, rec, 0, "nodes")


def test_calibration_metric_pools_covered_surfaces(shape20, sphere_rec):
    # predictive mean = SDF of a sphere of radius 21 vs truth radius 20: mean -1 mm everywhere on
    # the truth, std 1 mm -> the truth 0 is covered exactly when z_{(1+q)/2} >= 1
    rec = sphere_rec(21.0, covers=(1, 3), std=1.0)
    out = calibration(shape20, None, rec, points="gt_surface", max_points=3000)
    assert "ece_lv_endo" not in out and "crps_lv_epi_mm" in out and "crps_rv_epi_mm" in out
    z = norm.ppf(0.5 + LEVELS / 2)
    expected = (z >= 1.0).astype(float)
    got = np.array([out[level_column(q)] for q in LEVELS])
    assert np.allclose(got, expected, atol=0.01)
    assert out["crps_mm"] == pytest.approx(crps_gaussian(np.array([-1.0]), np.ones(1), np.zeros(1))[0], abs=0.01)
    assert out["sharpness90_mm"] == pytest.approx(2 * norm.ppf(0.95))
    assert out["mean_std_mm"] == pytest.approx(1.0)
    assert out == calibration(shape20, None, rec, points="gt_surface", max_points=3000)


def test_calibration_without_covered_surfaces_is_not_applicable(shape20, sphere_rec):
    with pytest.raises(ObservationError):
        calibration(shape20, None, sphere_rec(21.0, covers=()))
