"""Scores of the well-specified control: simulation-based calibration and the Monte Carlo floor of ECE.

When the observations come from the model itself (dataset `atlas-*`: truth S(., z*) with z* from
the prior), a correct sampler's posterior draws and z* are exchangeable. Two checks follow:

- SBC (Talts et al. 2018): along each of the prior's leading principal directions u_j, the rank
  of u_j . z* among L evenly thinned posterior draws is uniform on 0..L over replicates
  (`sbc_ranks`; pooled over cells and tested by `sbc_uniformity`, a chi-square test on B bins).
- Expected coverage of the predictive: at each evaluation point the truth's rank among the
  predictive's S samples is uniform on 0..S, so the mean distance of that rank from the centre has
  a known expectation; its excess per replicate (`coverage_excess`) has mean 0 over replicates,
  tested by `expected_coverage_test` (a t-test over the independent replicates).
- The ECE floor: all points of one replicate share one latent error, so even a perfect sampler's
  single-replicate ECE is not 0. Scoring the predictive against one of its own held-out draws
  (truth := S(x, z_m), predictive := the other draws) gives that floor (`ece_floor`).

Exact definitions: docs/metrics.md.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chisquare, ttest_1samp

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import ObservationError, Predictive
from shapeuq.metrics.calibration import (DEFAULT_MAX_POINTS, achieved_coverage, concat_predictives, ece,
                                         evaluation_points)

SBC_DIRECTIONS = 8  # the prior's leading principal directions ranked (the atlas-* shapes carry them)
SBC_DRAWS = 99  # L: ranks 0..99, 100 equally likely values under calibration
SBC_BINS = 10  # groups of 10 rank values in the pooled chi-square test
FLOOR_HOLDOUTS = 8


def thinned(latents: np.ndarray, n: int) -> np.ndarray:
    """n draws (n, D) evenly spaced over the pooled chains of (C, N, D) (or (N, D)) draws."""
    pooled = np.asarray(latents, dtype=np.float64).reshape(-1, np.shape(latents)[-1])
    if len(pooled) < n:
        raise ValueError(f"SBC needs at least {n} posterior draws, got {len(pooled)}")
    return pooled[np.linspace(0, len(pooled) - 1, n).round().astype(int)]


def sbc_ranks(draws: np.ndarray, truth: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Rank of u_j . truth among u_j . draws (count of draws strictly below), one per direction."""
    proj_draws = np.asarray(draws, dtype=np.float64) @ np.asarray(directions, dtype=np.float64).T  # (L, J)
    proj_truth = np.asarray(directions, dtype=np.float64) @ np.asarray(truth, dtype=np.float64)   # (J,)
    return (proj_draws < proj_truth[None, :]).sum(axis=0)


def sbc_uniformity(ranks: np.ndarray, n_draws: int = SBC_DRAWS, bins: int = SBC_BINS) -> tuple[np.ndarray, float]:
    """(counts per bin, chi-square p-value) of ranks in 0..n_draws against the uniform distribution.

    The n_draws + 1 rank values are split into `bins` groups of (nearly) equal size; expected counts
    are proportional to the number of rank values in each group.
    """
    r = np.asarray(ranks, dtype=np.int64).reshape(-1)
    if len(r) == 0:
        raise ValueError("no ranks to test")
    if np.any(r < 0) or np.any(r > n_draws):
        raise ValueError(f"ranks must lie in 0..{n_draws}")
    edges = np.linspace(0, n_draws + 1, bins + 1).round().astype(int)
    counts = np.array([np.sum((r >= lo) & (r < hi)) for lo, hi in zip(edges[:-1], edges[1:])])
    expected = len(r) * np.diff(edges) / (n_draws + 1)
    return counts, float(chisquare(counts, expected).pvalue)


def central_rank_distance(samples: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """|2 r_k - S| / (S + 1) per point, r_k the truth's rank among the S samples (ties count half).

    Under exchangeability r_k is uniform on 0..S, so this has mean `central_rank_expectation(S)`;
    truths far out in the predictive's tails (too narrow a predictive) make it larger.
    """
    x = np.asarray(samples, dtype=np.float64)
    y = np.asarray(truth, dtype=np.float64).reshape(-1)
    if x.ndim != 2 or x.shape[1] != len(y):
        raise ValueError(f"samples must be (S, K) for K = {len(y)} truths, got {x.shape}")
    rank = (x < y).sum(axis=0) + 0.5 * (x == y).sum(axis=0)
    return np.abs(2 * rank - len(x)) / (len(x) + 1)


def central_rank_expectation(n_samples: int) -> float:
    """E|2 r - S| / (S + 1) for r uniform on 0..S (exact)."""
    s = int(n_samples)
    r = np.arange(s + 1)
    return float(np.mean(np.abs(2 * r - s)) / (s + 1))


def coverage_excess(samples: np.ndarray, truth: np.ndarray) -> float:
    """E0 - mean_k |2 r_k - S| / (S + 1): 0 in expectation for a calibrated predictive, > 0 when it
    is too wide (truths near its centre), < 0 when too narrow. It is the signed area between the
    rank-based coverage curve and a calibrated one, int_0^1 (AC(q) - AC_0(q)) dq, AC_0(q) = q up to
    the discreteness of S samples."""
    return central_rank_expectation(len(samples)) - float(np.mean(central_rank_distance(samples, truth)))


def expected_coverage_test(excess: np.ndarray) -> tuple[float, float]:
    """(mean, two-sided p-value) of a t-test that the replicates' `coverage_excess` has mean 0.

    Replicates are independent (one truth each); the points within one are not, so the test runs
    over replicates, never over points.
    """
    e = np.asarray(excess, dtype=np.float64).reshape(-1)
    if len(e) < 3:
        raise ValueError(f"the expected-coverage test needs at least 3 replicates, got {len(e)}")
    if np.all(e == e[0]):
        return float(e[0]), (1.0 if e[0] == 0 else 0.0)
    return float(e.mean()), float(ttest_1samp(e, 0.0).pvalue)


def ece_floor(predictive: Predictive, holdouts: int = FLOOR_HOLDOUTS) -> float:
    """Mean ECE of the predictive's other draws against one held-out draw taken as the truth."""
    if predictive.samples is None or len(predictive.samples) < 3:
        raise ObservationError("the ECE floor needs a predictive of at least 3 samples")
    samples = predictive.samples
    picks = np.unique(np.linspace(0, len(samples) - 1, min(holdouts, len(samples))).round().astype(int))
    scores = [ece(achieved_coverage(Predictive(samples=np.delete(samples, m, axis=0)), samples[m])) for m in picks]
    return float(np.mean(scores))


@metric("control", columns=[
    *[MetricSpec(f"sbc_rank_pc{j + 1}", "", "info",
                 f"rank (0..{SBC_DRAWS}) of z* among {SBC_DRAWS} thinned posterior draws along prior direction {j + 1}")
      for j in range(SBC_DIRECTIONS)],
    MetricSpec("ece_floor", "", "info",
               "ECE against one of the predictive's own held-out draws: the Monte Carlo floor of one replicate's ECE"),
    MetricSpec("coverage_excess", "", "target:0",
               "expected coverage excess at the mesh nodes: 0 in expectation when calibrated, > 0 too wide, < 0 too narrow"),
])
def control(shape, observation, reconstruction, *, max_points: int | None = DEFAULT_MAX_POINTS,
            resolution: int | None = None, seed: int = 0) -> dict[str, float]:
    """SBC ranks (needs z* in the shape's params and latent draws), the ECE floor and the coverage
    excess at the `calibration` metric's mesh nodes (same options, same points)."""
    del observation
    out: dict[str, float] = {}
    params = getattr(shape, "params", {}) or {}
    latents = reconstruction.artifacts.get("latent_samples")
    n_draws = int(np.prod(np.shape(latents)[:-1])) if latents is not None and np.ndim(latents) >= 2 else 0
    if "latent" in params and n_draws >= SBC_DRAWS:  # fewer draws than L: no SBC ranks, the floor still
        directions = np.asarray(params["sbc_directions"])[:SBC_DIRECTIONS]
        ranks = sbc_ranks(thinned(latents, SBC_DRAWS), params["latent"], directions)
        out.update({f"sbc_rank_pc{j + 1}": int(r) for j, r in enumerate(ranks)})
    preds, truths = [], []
    for s in reconstruction.covers:
        pts, y = evaluation_points(shape, reconstruction, s, "mesh_nodes", max_points=max_points,
                                   resolution=resolution, seed=seed)
        preds.append(reconstruction.predictive(pts, s))
        truths.append(y)
    pooled = concat_predictives(preds) if preds else None
    if pooled is not None and pooled.samples is not None and len(pooled.samples) >= 3:
        out["ece_floor"] = ece_floor(pooled)
        out["coverage_excess"] = coverage_excess(pooled.samples, np.concatenate(truths))
    if not out:
        raise ObservationError("control scores need latent draws and z* (dataset atlas-*) or a sampled predictive")
    return out


@metric("near_surface", columns=[
    MetricSpec("ece_near", "", "lower", "ECE at points within band_mm of the true surfaces (the calibration metric's gt_band)"),
    MetricSpec("crps_near_mm", "mm", "lower", "CRPS at points within band_mm of the true surfaces"),
    MetricSpec("mean_std_near_mm", "mm", "info", "mean predictive std at points within band_mm of the true surfaces"),
])
def near_surface(shape, observation, reconstruction, *, band_mm: float = 2.0,
                 max_points: int | None = DEFAULT_MAX_POINTS, seed: int = 0) -> dict[str, float]:
    """`calibration` at points offset from the true surfaces by U(-band_mm, band_mm) along the
    normal, so that a run scores both the reconstruction's own nodes and the truth's neighbourhood."""
    from shapeuq.metrics.calibration import calibration

    out = calibration(shape, observation, reconstruction, points="gt_band", band_mm=band_mm,
                      max_points=max_points, seed=seed)
    return {"ece_near": out["ece"], "crps_near_mm": out["crps_mm"], "mean_std_near_mm": out["mean_std_mm"]}
