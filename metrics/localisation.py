"""Uncertainty localisation: does the predictive std point at the points with the largest error?

Calibration (ECE, CRPS) asks whether the spread is right on average; localisation asks whether
it ranks the points correctly. Math (plain functions on arrays): `sparsification_curve`
(mean |error| left after removing the points ranked highest, Ilg et al., ECCV 2018),
`sparsification` (method and oracle curves normalised to 1 at f = 0), `ause`, `ause_const`
and `spearman`. The registered metric `localisation` scores them at the evaluation points of
`calibration` (same options, same points). Exact definitions: docs/metrics.md.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import SURFACES, ObservationError
from shapeuq.metrics.calibration import DEFAULT_MAX_POINTS, evaluation_points

#: Removed fractions f_m = m / 20, m = 0..19 (0, 0.05, ..., 0.95).
N_STEPS = 20
FRACTIONS = np.arange(N_STEPS) / N_STEPS


def removed_counts(k: int) -> np.ndarray:
    """Points removed at each fraction: floor(m K / 20), in integer arithmetic (no float rounding)."""
    return (np.arange(N_STEPS) * int(k)) // N_STEPS


def _arrays(score: np.ndarray, abs_error: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(score, dtype=np.float64).reshape(-1)
    e = np.asarray(abs_error, dtype=np.float64).reshape(-1)
    if s.shape != e.shape or len(e) == 0:
        raise ValueError(f"need one score per error and at least one point, got {len(s)} scores, {len(e)} errors")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(e))):
        raise ValueError("scores and errors must be finite; check the predictive mean and std")
    if np.any(e < 0):
        raise ValueError("abs_error must be non-negative (pass |mean - truth|)")
    return s, e


def sparsification_curve(score: np.ndarray, abs_error: np.ndarray) -> np.ndarray:
    """Mean |error| of the points kept after removing floor(m K / 20) points of largest score, m = 0..19.

    Ties: points with equal score are removed in an expected random order, i.e. a tie group cut
    by the removal contributes its mean error per removed point (the exact expectation over the
    orderings of the tied points), so the result does not depend on the order of the points.
    """
    s, e = _arrays(score, abs_error)
    order = np.argsort(-s, kind="stable")
    s_sorted, e_sorted = s[order], e[order]
    group = np.cumsum(np.r_[True, s_sorted[1:] != s_sorted[:-1]]) - 1
    e_tied = (np.bincount(group, weights=e_sorted) / np.bincount(group))[group]
    kept_sum = np.cumsum(e_tied[::-1])[::-1]  # kept_sum[n]: expected error sum of the points after the n removed
    n = removed_counts(len(e))
    return kept_sum[n] / (len(e) - n)


def sparsification(std: np.ndarray, abs_error: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(method curve, oracle curve), each divided by the mean |error| of all points (1 at f = 0).

    The method removes points by predictive std, the oracle by |error| itself. If every error is
    zero there is nothing to localise: both curves are 1.
    """
    s, e = _arrays(std, abs_error)
    total = float(np.mean(e))
    if total == 0.0:
        return np.ones(N_STEPS), np.ones(N_STEPS)
    return sparsification_curve(s, e) / total, sparsification_curve(e, e) / total


def ause(curve: np.ndarray, oracle: np.ndarray) -> float:
    """Area between the normalised method and oracle curves: trapezoid rule over f in [0, 0.95]."""
    return float(np.trapezoid(np.asarray(curve) - np.asarray(oracle), FRACTIONS))


def ause_const(oracle: np.ndarray) -> float:
    """AUSE of a constant std (every point tied: the method curve is exactly 1): area between 1 and the oracle."""
    return ause(np.ones(N_STEPS), oracle)


def spearman(std: np.ndarray, abs_error: np.ndarray) -> float | None:
    """Spearman rank correlation of std and |error| (average ranks for ties); None if either is constant."""
    s, e = _arrays(std, abs_error)
    if len(s) < 2 or np.ptp(s) == 0 or np.ptp(e) == 0:
        return None
    return float(spearmanr(s, e).statistic)


def localisation_scores(std: np.ndarray, abs_error: np.ndarray) -> dict:
    """AUSE, its constant-std reference, Spearman, and the two normalised curves (arrays) for one point set."""
    curve, oracle = sparsification(std, abs_error)
    return {"ause": ause(curve, oracle), "ause_const": ause_const(oracle),
            "spearman_std_err": spearman(std, abs_error),
            "sparsification_curve": curve, "sparsification_oracle": oracle}


def _columns() -> list[MetricSpec]:
    cols = [
        MetricSpec("ause", "", "lower",
                   "area between the sparsification curve (remove largest std first) and the oracle's (largest |error| first)"),
        MetricSpec("ause_const", "", "info",
                   "AUSE a constant std would get at the same points (area between 1 and the oracle curve)"),
        MetricSpec("spearman_std_err", "", "higher", "Spearman rank correlation of predictive std and |mean - truth|"),
    ]
    cols += [MetricSpec(f"spearman_std_err_{s}", "", "higher", f"Spearman of std and |error| on the {s} points")
             for s in SURFACES]
    return cols


@metric("localisation", columns=_columns())
def localisation(shape, observation, reconstruction, *, points: str = "mesh_nodes", band_mm: float = 2.0,
                 max_points: int | None = DEFAULT_MAX_POINTS, resolution: int | None = None,
                 seed: int = 0) -> dict:
    """AUSE, constant-std AUSE and Spearman(std, |error|), pooled over the covered surfaces.

    The points and options are those of `calibration`; pooling concatenates the surfaces' points.
    `spearman_std_err_<surface>` scores each covered surface alone. The normalised curves are
    returned as arrays `sparsification_curve` and `sparsification_oracle` (artifacts, 20 values).
    """
    del observation  # judged against the ground truth only
    if not reconstruction.covers:
        raise ObservationError("the reconstruction covers no surface: localisation is not applicable")
    out: dict = {}
    stds, errors = [], []
    for s in reconstruction.covers:
        pts, truth = evaluation_points(shape, reconstruction, s, points, band_mm=band_mm,
                                       max_points=max_points, resolution=resolution, seed=seed)
        pred = reconstruction.predictive(pts, s)
        err = np.abs(pred.mean - np.asarray(truth, dtype=np.float64))
        out[f"spearman_std_err_{SURFACES[s]}"] = spearman(pred.std, err)
        stds.append(pred.std)
        errors.append(err)
    out.update(localisation_scores(np.concatenate(stds), np.concatenate(errors)))
    return out
