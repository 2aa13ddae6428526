"""Statistics for comparing rows of a table: hierarchical bootstrap, paired tests, Holm, tied ranks.

Plain functions on values keyed by cell, `(heart, repetition)`:
`hierarchical_bootstrap` (the mean of heart means with an interval from resampling hearts, then
the repetitions of each drawn heart), `paired` (two rows matched on their common cells),
`paired_comparison` (the mean paired difference with that interval, a Wilcoxon signed-rank p and a
sign-flip permutation p, exact up to 2^16 units), `holm` (step-down adjusted p values) and
`tied_ranks` (rank = 1 + the rows that a Holm-corrected paired test finds better). Definitions:
docs/metrics.md ("Comparing rows").
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Hashable, Mapping, Sequence

import numpy as np

EXACT_MAX_UNITS = 16  # up to 2^16 sign patterns the permutation test enumerates; above, 20,000 seeded flips
N_FLIPS = 20_000


@dataclass(frozen=True)
class Interval:
    """An estimate with a (1 - alpha) bootstrap interval over `n_units` hearts (`n_cells` cells)."""

    estimate: float
    lo: float
    hi: float
    n_units: int
    n_cells: int


def _grouped(values: Sequence[float], groups: Sequence[Hashable]) -> list[np.ndarray]:
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    g = list(groups)
    if len(g) != len(x):
        raise ValueError(f"got {len(x)} values but {len(g)} group labels; give one heart label per value")
    if not np.all(np.isfinite(x)):
        raise ValueError("values must be finite; drop missing cells before comparing")
    order: dict[Hashable, list[float]] = {}
    for key, val in zip(g, x):
        order.setdefault(key, []).append(val)
    return [np.asarray(v) for v in order.values()]


def hierarchical_bootstrap(values: Sequence[float], groups: Sequence[Hashable], *, alpha: float = 0.05,
                           n_boot: int = 2000, seed: int = 0) -> Interval:
    """Mean of the heart means and its percentile interval from a two-level bootstrap.

    Each resample draws as many hearts as there are, with replacement, and for each drawn heart as
    many of its repetitions, with replacement; the statistic is the mean of the drawn hearts'
    means. The interval's half-widths are scaled by sqrt(n / (n - 1)) for n hearts, the usual
    small-sample correction of the percentile bootstrap's variance (whose resampled mean has
    variance (n - 1)/n s^2/n), and kept within the range of the heart means (so that a rate stays in
    [0, 1]). One heart: the repetitions are the units. One value: no interval.
    """
    parts = _grouped(values, groups)
    if len(parts) == 1:  # one heart: its repetitions are all there is to resample
        parts = [np.array([v]) for v in parts[0]]
    n, cells = len(parts), sum(len(p) for p in parts)
    if n == 0:
        raise ValueError("no values to summarise")
    estimate = float(np.mean([p.mean() for p in parts]))
    if n == 1:
        return Interval(estimate, float("nan"), float("nan"), 1, cells)
    sizes = np.array([len(p) for p in parts])
    padded = np.full((n, sizes.max()), np.nan)
    for i, p in enumerate(parts):
        padded[i, :len(p)] = p
    rng = np.random.default_rng(seed)
    hearts = rng.integers(0, n, size=(n_boot, n))
    reps = np.floor(rng.random((n_boot, n, sizes.max())) * sizes[hearts][..., None]).astype(np.int64)
    drawn = padded[hearts[..., None], reps]  # (n_boot, n, m_max); columns beyond a heart's size are masked
    valid = np.arange(sizes.max())[None, None, :] < sizes[hearts][..., None]
    means = (np.where(valid, drawn, 0.0).sum(axis=2) / sizes[hearts]).mean(axis=1)
    lo, hi = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    scale = np.sqrt(n / (n - 1))
    heart_means = [p.mean() for p in parts]  # the widened interval stays within their range (e.g. a rate in [0, 1])
    return Interval(estimate, float(max(estimate - scale * (estimate - lo), min(heart_means))),
                    float(min(estimate + scale * (hi - estimate), max(heart_means))), n, cells)


def paired(reference: Mapping[tuple, float], other: Mapping[tuple, float]) -> tuple[np.ndarray, np.ndarray, list]:
    """(reference values, other values, heart of each) on the cells both rows have, in key order.

    Keys are (heart, repetition, ...) tuples: the first element names the heart.
    """
    keys = sorted(set(reference) & set(other), key=repr)
    return (np.array([reference[k] for k in keys], dtype=np.float64),
            np.array([other[k] for k in keys], dtype=np.float64), [k[0] for k in keys])


def unit_differences(differences: Sequence[float], groups: Sequence[Hashable]) -> np.ndarray:
    """Mean paired difference per heart: the units of the paired tests (repetitions of one heart
    share its anatomy, so they are not independent units)."""
    return np.array([p.mean() for p in _grouped(differences, groups)])


def sign_flip_p(d: Sequence[float], *, seed: int = 0) -> float:
    """Two-sided paired permutation p of mean(d) = 0: every sign pattern when there are at most
    `EXACT_MAX_UNITS` values (exact), else `N_FLIPS` seeded random patterns, p = (1 + #)/(1 + N)."""
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    n = len(d)
    if n == 0:
        raise ValueError("no paired differences")
    observed = abs(d.mean())
    tol = 1e-12 * max(1.0, float(np.abs(d).max()))
    if n <= EXACT_MAX_UNITS:
        signs = 1.0 - 2.0 * ((np.arange(2 ** n)[:, None] >> np.arange(n)[None, :]) & 1)
        return float(np.mean(np.abs(signs @ d) / n >= observed - tol))
    rng = np.random.default_rng(seed)
    signs = rng.choice([-1.0, 1.0], size=(N_FLIPS, n))
    return float((1 + np.sum(np.abs(signs @ d) / n >= observed - tol)) / (1 + N_FLIPS))


def wilcoxon_p(d: Sequence[float]) -> float:
    """Two-sided Wilcoxon signed-rank p (scipy; exact for small samples without ties or zeros);
    1 when every difference is zero."""
    from scipy.stats import wilcoxon

    d = np.asarray(d, dtype=np.float64).reshape(-1)
    if np.all(d == 0):
        return 1.0
    return float(wilcoxon(d).pvalue)


@dataclass(frozen=True)
class Comparison:
    """Paired comparison of a row with the reference: the mean difference (other - reference) with
    its hierarchical bootstrap interval, and the two paired tests' p values on the heart means."""

    difference: Interval
    p_wilcoxon: float
    p_permutation: float


def paired_comparison(reference: Sequence[float], other: Sequence[float], groups: Sequence[Hashable], *,
                      alpha: float = 0.05, n_boot: int = 2000, seed: int = 0) -> Comparison:
    """Compare `other` with `reference` on matched cells (same heart, scenario and repetition)."""
    ref, oth = np.asarray(reference, dtype=np.float64), np.asarray(other, dtype=np.float64)
    if ref.shape != oth.shape:
        raise ValueError(f"paired values must match cell by cell, got {ref.shape} and {oth.shape}; match them "
                         "with `paired` first")
    d = oth - ref
    units = unit_differences(d, groups)
    return Comparison(hierarchical_bootstrap(d, groups, alpha=alpha, n_boot=n_boot, seed=seed),
                      wilcoxon_p(units), sign_flip_p(units, seed=seed))


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p values: sorted ascending, p_(i) * (m - i + 1), made monotone and
    capped at 1, returned in the input order."""
    p = np.asarray(pvalues, dtype=np.float64).reshape(-1)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adjusted = np.minimum(1.0, np.maximum.accumulate(p[order] * (m - np.arange(m))))
    out = np.empty(m)
    out[order] = adjusted
    return out


def badness(values: np.ndarray, direction: str) -> np.ndarray:
    """Values turned so that lower is better: x (lower), -x (higher), |x - v| (target:v)."""
    x = np.asarray(values, dtype=np.float64)
    if direction == "lower":
        return x
    if direction == "higher":
        return -x
    if direction.startswith("target:"):
        return np.abs(x - float(direction[7:]))
    raise ValueError(f"cannot rank a column of direction {direction!r}; use lower, higher or target:<v>")


def tied_ranks(rows: Mapping[str, Mapping[tuple, float]], direction: str, *, alpha: float = 0.05,
               seed: int = 0) -> dict[str, int]:
    """Rank of each row: 1 + the number of rows that are better than it by a Holm-corrected paired
    permutation test (over all pairs of rows, on their common cells' heart means) at level alpha.

    Rows that no such test finds worse than another share rank 1, and so on: ranks are tied exactly
    where the corrected tests do not separate the rows. A pair without common cells is not separated.
    """
    names = list(rows)
    pairs = list(itertools.combinations(names, 2))
    pvals, signs = [], []
    for a, b in pairs:
        va, vb, hearts = paired(rows[a], rows[b])
        if len(va) == 0:
            pvals.append(1.0)
            signs.append(0.0)
            continue
        units = unit_differences(badness(vb, direction) - badness(va, direction), hearts)
        pvals.append(sign_flip_p(units, seed=seed))
        signs.append(float(np.sign(units.mean())))
    adjusted = holm(pvals) if pairs else np.array([])
    better_than = {name: 0 for name in names}
    for (a, b), p, s in zip(pairs, adjusted, signs):
        if p <= alpha and s != 0:
            better_than[b if s > 0 else a] += 1  # s > 0: b is worse (larger badness)
    return {name: 1 + better_than[name] for name in names}
