"""The numbers `shapeuq calibrate` fits from validation hearts: split-conformal scales with a
heart-level guarantee, a constant std inflation and a likelihood temperature chosen by CRPS, and
the leave-one-heart-out comparison of those one-parameter baselines with the misfit model.

Conformal (exchangeable units = hearts). For heart i with per-point standardised residuals
t_ik = |y_ik - mu_ik| / (z sigma_ik), z = Phi^-1((1 + level) / 2), the central `level` interval
mu +- z c sigma covers point k iff t_ik <= c, so the heart's coverage is >= level iff c >= s_i, its
score: the ceil(level m_i)-th smallest t_ik. With n calibration scores and k = ceil((n + 1)(1 - alpha))
<= n, the scale c = s_(k) (k-th smallest) gives a new heart exchangeable with them
P(coverage >= level) = P(s_{n+1} <= s_(k)) >= k / (n + 1) (and < (k + 1) / (n + 1) without ties).
The smallest reachable alpha is 1 / (n + 1): with n = 8 hearts, k = 8 (the largest score) and the
guarantee is 8/9.

Inflation and temperature are chosen by the mean CRPS over the validation points of the Gaussian
N(mu, (c sigma)^2) (inflation; convex in c, so bounded Brent finds the minimum) and of each
tempered posterior's N(mu_T, sigma_T^2) (temperature, on a grid). The misfit model's predictive is
N(mu, sigma^2 + v(x)). All are scored in this one Gaussian form, so the comparison is like for like.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.stats import norm

from shapeuq.metrics.calibration import crps_gaussian

INFLATION_BOUNDS = (0.05, 200.0)  # the std multipliers searched (log-uniformly by Brent)


def _exact(x: float, name: str) -> Fraction:
    """A probability given as a float, as the fraction its decimal form says (0.1 -> 1/10)."""
    if not 0.0 < float(x) < 1.0:
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {x}")
    return Fraction(repr(float(x)))


def conformal_rank(n: int, alpha: float) -> int:
    """k = ceil((n + 1)(1 - alpha)), the rank of the conformal quantile among n scores (exact arithmetic)."""
    if n < 1:
        raise ValueError(f"conformal calibration needs at least one calibration heart, got {n}")
    k = math.ceil((n + 1) * (1 - _exact(alpha, "alpha")))
    if k > n:
        raise ValueError(f"with {n} calibration hearts alpha must be >= 1/(n + 1) = {1 / (n + 1):.4f} (got {alpha}); "
                         "raise alpha or add calibration hearts")
    return max(k, 1)


def standardised(residual: np.ndarray, std: np.ndarray, level: float) -> np.ndarray:
    """t = |residual| / (z std) with z the (1 + level) / 2 normal quantile (0 / 0 -> 0, r / 0 -> inf)."""
    r = np.abs(np.asarray(residual, dtype=np.float64).reshape(-1))
    s = np.asarray(std, dtype=np.float64).reshape(-1)
    if r.shape != s.shape:
        raise ValueError(f"need one std per residual, got {s.shape} and {r.shape}")
    z = norm.ppf(0.5 + float(_exact(level, "level")) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = r / (z * s)
    t[(r == 0) & (s == 0)] = 0.0
    return t


def heart_score(t: np.ndarray, level: float) -> float:
    """The smallest scale c at which the fraction of t <= c reaches `level`: the ceil(level m)-th smallest t."""
    t = np.sort(np.asarray(t, dtype=np.float64).reshape(-1))
    if len(t) == 0:
        raise ValueError("a heart score needs at least one evaluation point")
    return float(t[math.ceil(len(t) * _exact(level, "level")) - 1])


def conformal_scale(scores: np.ndarray, alpha: float) -> tuple[float, int, float]:
    """(scale = the k-th smallest score, k, the guarantee k / (n + 1)) from n heart scores."""
    s = np.sort(np.asarray(scores, dtype=np.float64).reshape(-1))
    k = conformal_rank(len(s), alpha)
    if not np.isfinite(s[k - 1]):
        raise ValueError("the conformal scale is infinite (a calibration heart has residuals where the std is 0); "
                         "use a base predictive with a positive spread")
    return float(s[k - 1]), k, k / (len(s) + 1)


def mean_crps(residual: np.ndarray, std: np.ndarray) -> float:
    """Mean CRPS (mm) of N(mu, std^2) at truths mu + residual."""
    r = np.asarray(residual, dtype=np.float64).reshape(-1)
    return float(np.mean(crps_gaussian(np.zeros_like(r), std, r)))


def choose_inflation(residual: np.ndarray, std: np.ndarray) -> float:
    """The c minimising the mean CRPS of N(mu, (c std)^2) (bounded Brent on log c within INFLATION_BOUNDS)."""
    r = np.asarray(residual, dtype=np.float64).reshape(-1)
    s = np.asarray(std, dtype=np.float64).reshape(-1)
    if not np.any(s > 0):
        raise ValueError("inflating a predictive needs a positive std somewhere; every std is 0")
    lo, hi = np.log(INFLATION_BOUNDS)
    res = minimize_scalar(lambda u: mean_crps(r, np.exp(u) * s), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-6})
    return float(np.exp(res.x))


def choose_temperature(grid: np.ndarray, crps_by_temperature: np.ndarray) -> float:
    """The grid temperature with the smallest validation CRPS (the smaller one on a tie)."""
    g = np.asarray(grid, dtype=np.float64).reshape(-1)
    c = np.asarray(crps_by_temperature, dtype=np.float64).reshape(-1)
    if g.shape != c.shape or len(g) == 0:
        raise ValueError(f"need one CRPS per grid temperature, got {c.shape} for {g.shape}")
    order = np.lexsort((g, c))
    return float(g[order[0]])


def jackknife(estimates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, standard error) over leave-one-out estimates (n, P): se = sqrt((n-1)/n sum (x_i - mean)^2)."""
    x = np.asarray(estimates, dtype=np.float64)
    n = len(x)
    if n < 2:
        raise ValueError("a jackknife needs at least two leave-one-out estimates")
    mean = x.mean(axis=0)
    return mean, np.sqrt((n - 1) / n * np.sum((x - mean) ** 2, axis=0))
