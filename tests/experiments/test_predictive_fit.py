"""The calibration fits of `shapeuq calibrate` on simulated data: the conformal rank and heart score
against brute force, heart-level coverage against its finite-sample guarantee (calibrated and
over-confident bases), and recovery of a known std inflation and likelihood temperature."""

from fractions import Fraction

import numpy as np
import pytest
from scipy.stats import norm

from shapeuq.core.types import Predictive
from shapeuq.experiments import predictive_fit as pf
from shapeuq.metrics.calibration import crps_gaussian


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.2, 0.25, 0.5, 1 / 9, 0.9])
def test_conformal_rank_is_the_smallest_rank_with_the_guarantee(alpha):
    for n in range(1, 41):
        # brute force: the smallest k whose k/(n+1) reaches 1 - alpha, in exact arithmetic
        target = 1 - Fraction(repr(alpha))
        ok = [k for k in range(1, n + 1) if Fraction(k, n + 1) >= target]
        if not ok:
            with pytest.raises(ValueError, match="raise alpha or add calibration hearts"):
                pf.conformal_rank(n, alpha)
        else:
            assert pf.conformal_rank(n, alpha) == ok[0], (n, alpha)
    assert pf.conformal_rank(9, 0.1) == 9  # (n + 1)(1 - alpha) = 9 exactly: no float round-up to 10


def test_heart_score_is_the_smallest_scale_whose_intervals_cover_the_level():
    rng = np.random.default_rng(0)
    for m in (1, 7, 10, 333):
        std = rng.uniform(0.1, 2.0, m)
        residual = rng.normal(0.0, 3.0 * std)
        score = pf.heart_score(pf.standardised(residual, std, 0.9), 0.9)

        def coverage(c):  # the 90 % central intervals of N(mu, (c std)^2), as the metrics compute them
            pred = Predictive(mean=np.zeros(m), std=c * std)
            return np.mean((residual >= pred.quantile(0.05)) & (residual <= pred.quantile(0.95)))

        assert coverage(score * (1 + 1e-9)) >= 0.9 > coverage(score * (1 - 1e-9))
        # brute force over every candidate scale (the points' own thresholds)
        cands = np.sort(np.abs(residual) / (norm.ppf(0.95) * std))
        assert score == pytest.approx(min(c for c in cands if np.mean(cands <= c) >= 0.9), rel=1e-12)


def _hearts(rng, trials, hearts, points, miscalibration):
    """Standardised residuals of simulated hearts: each heart's errors are its own multiple of the
    base std (hearts differ), on average `miscalibration` times what the base predicts."""
    std = rng.uniform(0.2, 1.0, (trials, hearts, points))
    factor = miscalibration * np.exp(rng.normal(0.0, 0.3, (trials, hearts, 1)))
    residual = rng.standard_t(6, (trials, hearts, points)) * factor * std
    return residual, std


@pytest.mark.parametrize("miscalibration", [1.0, 4.0])  # a calibrated and an over-confident base
@pytest.mark.parametrize("n,alpha", [(8, 0.2), (19, 0.2)])
def test_conformal_heart_coverage_meets_its_finite_sample_guarantee(miscalibration, n, alpha):
    rng = np.random.default_rng(1)
    trials, points = 2000, 120
    residual, std = _hearts(rng, trials, n + 1, points, miscalibration)
    t = pf.standardised(residual.ravel(), std.ravel(), 0.9).reshape(residual.shape)
    covered, raw = [], []
    for ti in t:
        scale, k, guarantee = pf.conformal_scale([pf.heart_score(ti[i], 0.9) for i in range(n)], alpha)
        covered.append(np.mean(ti[n] <= scale) >= 0.9)  # t <= c: inside mu +- z c std
        raw.append(np.mean(ti[n] <= 1.0) >= 0.9)
    p, se = np.mean(covered), np.sqrt(guarantee * (1 - guarantee) / trials)
    assert guarantee == k / (n + 1) and k == pf.conformal_rank(n, alpha)
    # exchangeable continuous scores: P = k/(n+1) .. (k+1)/(n+1), whatever the base's calibration
    assert guarantee - 3.5 * se <= p <= (k + 1) / (n + 1) + 3.5 * se
    if miscalibration > 1:
        assert np.mean(raw) < 0.05  # the base alone almost never covers


def test_inflation_recovers_a_known_scale_and_matches_a_grid():
    rng = np.random.default_rng(2)
    std = rng.uniform(0.1, 2.0, 20_000)
    residual = rng.normal(0.0, 2.5 * std)
    c = pf.choose_inflation(residual, std)
    assert c == pytest.approx(2.5, rel=0.03)
    grid = np.linspace(2.2, 2.8, 301)
    brute = grid[np.argmin([np.mean(crps_gaussian(np.zeros_like(std), g * std, residual)) for g in grid])]
    assert c == pytest.approx(brute, abs=2e-3)


def test_temperature_recovers_the_noise_the_data_have():
    """A linear-Gaussian model whose data carry T0 times the assumed noise variance: the tempered
    posterior at T0 is the exact one, whose latent predictive has the least expected CRPS."""
    rng = np.random.default_rng(3)
    grid = np.array([1.0, 3.0, 10.0, 30.0, 100.0])
    t0, zeta2, tau2, d, n_obs, n_test, hearts = 10.0, 0.05, 1.0, 4, 12, 40, 300
    crps = np.zeros(len(grid))
    for _ in range(hearts):
        beta = rng.normal(0.0, np.sqrt(tau2), d)
        x, xs = rng.normal(size=(n_obs, d)), rng.normal(size=(n_test, d))
        y = x @ beta + rng.normal(0.0, np.sqrt(t0 * zeta2), n_obs)
        for i, t in enumerate(grid):
            cov = np.linalg.inv(x.T @ x / (t * zeta2) + np.eye(d) / tau2)
            mean = cov @ x.T @ y / (t * zeta2)
            mu, sd = xs @ mean, np.sqrt(np.einsum("ki,ij,kj->k", xs, cov, xs))
            crps[i] += np.mean(crps_gaussian(mu, sd, xs @ beta)) / hearts
    assert pf.choose_temperature(grid, crps) == t0
    assert pf.choose_temperature(np.array([1.0, 2.0]), np.array([0.3, 0.3])) == 1.0  # a tie: the smaller


def test_jackknife_of_leave_one_out_means_is_the_standard_error_of_the_mean():
    x = np.random.default_rng(4).normal(size=(9, 3))
    loo = np.array([np.delete(x, i, axis=0).mean(axis=0) for i in range(len(x))])
    mean, se = pf.jackknife(loo)
    np.testing.assert_allclose(mean, x.mean(axis=0))
    np.testing.assert_allclose(se, x.std(axis=0, ddof=1) / np.sqrt(len(x)))


def test_clear_errors():
    with pytest.raises(ValueError, match="alpha must lie"):
        pf.conformal_rank(8, 1.5)
    with pytest.raises(ValueError, match="infinite"):
        pf.conformal_scale([1.0, np.inf], 0.4)
    with pytest.raises(ValueError, match="positive std"):
        pf.choose_inflation(np.ones(3), np.zeros(3))


def _cells(rng, hearts, grid, boost=None):
    """Simulated validation cells {(zeta2, heart, scenario): misfit arrays}: residuals 2x the std
    (tempered fits: the std grows with sqrt(T)); heart `boost` gets 10x larger residuals."""
    out = {}
    for h in hearts:
        for sc in ("surface_points", "lv_only"):
            for t in (grid if sc == "surface_points" else (1.0,)):
                m = 80
                std = rng.uniform(0.2, 1.0, m) * np.sqrt(t)
                res = rng.normal(0.0, 2.0 * std / np.sqrt(t)) * (10.0 if h == boost else 1.0)
                out[(t, h, sc)] = {"residual": res, "std": std, "dist": rng.uniform(0, 30, m),
                                   "surface": rng.integers(0, 4, m), "points": rng.normal(size=(m, 3)),
                                   "fit_rms": np.full(m, 0.3)}
    return out


def test_leave_one_heart_out_never_fits_on_the_held_out_heart():
    from types import SimpleNamespace

    from shapeuq.experiments.calibrate import cross_validate

    atlas = SimpleNamespace(center=np.zeros(3), scale=1.0)
    grid, hearts = (1.0, 4.0, 16.0), [f"val-{i}" for i in range(4)]
    plain = cross_validate(atlas, _cells(np.random.default_rng(5), hearts, grid), grid, ["surface_points", "lv_only"])
    boosted = cross_validate(atlas, _cells(np.random.default_rng(5), hearts, grid, boost="val-2"), grid,
                             ["surface_points", "lv_only"])
    for name in ("inflations", "temperatures", "misfit_theta_loho"):
        a, b = np.asarray(plain[name]), np.asarray(boosted[name])
        np.testing.assert_allclose(a[2], b[2], err_msg=name)  # val-2's own fit never saw its data
        assert name == "temperatures" or not np.allclose(a[[0, 1, 3]], b[[0, 1, 3]]), name
    sp = plain["scenarios"]["surface_points"]
    assert sp["hearts"] == hearts and set(sp["mean_crps_mm"]) == {"latent", "inflated", "misfit", "tempered"}
    assert set(plain["scenarios"]["lv_only"]["mean_crps_mm"]) == {"latent", "inflated", "misfit"}
    assert np.all(np.asarray(plain["inflations"]) > 1.5)  # the residuals are twice the std
