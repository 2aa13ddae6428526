"""Summary statistics for leaderboard cells: the mean and a seeded percentile-bootstrap interval."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Summary:
    """Mean of n finite values with a (1 - alpha) percentile-bootstrap interval (NaN when n < 2)."""

    mean: float
    lo: float
    hi: float
    n: int

    def format(self, digits: int = 3) -> str:
        if self.n == 0:
            return "—"
        m = _fmt(self.mean, digits)
        if self.n < 2 or not np.isfinite(self.lo):
            return m
        return f"{m} [{_fmt(self.lo, digits)}, {_fmt(self.hi, digits)}]"


def _fmt(x: float, digits: int) -> str:
    """`digits` significant digits in plain notation (0.00998, 12345); exponents only below 1e-4 and
    from 1e6 (with 3 digits), where plain numbers stop being readable."""
    if not np.isfinite(x):
        return "—"
    ax = abs(x)
    if ax != 0 and (ax >= 10 ** (digits + 3) or ax < 10 ** -(digits + 1)):
        return f"{x:.{digits - 1}e}"
    if ax >= 100:
        return f"{x:.0f}"
    return f"{x:.{digits}g}" if ax < 1 else f"{x:.{max(digits - int(np.floor(np.log10(ax))) - 1, 0)}f}"


def bootstrap_mean(values, *, alpha: float = 0.05, n_boot: int = 2000, seed: int = 0) -> Summary:
    """Mean and percentile-bootstrap CI of the mean; non-finite values are ignored (never averaged)."""
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return Summary(float("nan"), float("nan"), float("nan"), 0)
    if n == 1 or np.all(x == x[0]):
        return Summary(float(x.mean()), float(x.mean()) if n > 1 else float("nan"),
                       float(x.mean()) if n > 1 else float("nan"), n)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    means = x[idx].mean(axis=1)
    lo, hi = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return Summary(float(x.mean()), float(lo), float(hi), n)
