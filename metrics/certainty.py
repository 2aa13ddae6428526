"""Cross-chamber certainty (the paper's Fig. 3) and per-node arrays (its Fig. 1 boxplots).

`rv_certainty`: on a regular grid around the true RV, the certainty of a voxel is the predictive
probability that |SDF_RV| is below the grid spacing h (the fraction of posterior samples, or the
Gaussian probability). Voxels with certainty >= `threshold` ("in most samples") are the predicted
RV surface; it is scored against the voxels that the true RV surface passes through.

`node_errors`: the per-node |true SDF| and predictive std at the reconstruction's mesh nodes, kept
as arrays (artifacts) so that the leaderboard can draw the paper's boxplots over nodes.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import SURFACES, ObservationError, Predictive
from shapeuq.metrics.geometry import reconstruction_mesh

RV_ENDO = SURFACES.index("rv_endo")


def band_probability(pred: Predictive, h: float) -> np.ndarray:
    """P(|S| < h) per point: the fraction of samples, or the Gaussian probability."""
    if pred.samples is not None:
        return np.mean(np.abs(pred.samples) < h, axis=0)
    mu, sd = pred.mean, pred.std
    with np.errstate(divide="ignore", invalid="ignore"):
        p = norm.cdf((h - mu) / sd) - norm.cdf((-h - mu) / sd)
    return np.where(sd > 0, p, (np.abs(mu) < h).astype(float))


def certainty_grid(shape, surface: int, resolution: int, margin_mm: float) -> tuple[np.ndarray, float, tuple]:
    """Grid points (n^3, 3) over the true surface's bounding box plus a margin, spacing h, axes."""
    v = shape.vertices[surface]
    lo, hi = v.min(axis=0) - margin_mm, v.max(axis=0) + margin_mm
    h = float(np.max(hi - lo) / (resolution - 1))
    axes = tuple(np.arange(lo[d], hi[d] + 0.5 * h, h) for d in range(3))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid, h, axes


def precision_recall(certainty: np.ndarray, true_sdf: np.ndarray, h: float, threshold: float,
                     certainty_2h: np.ndarray) -> tuple[float, float]:
    """Precision: predicted voxels within 2h of the true surface; recall: true-surface voxels
    (|f*| < h) whose probability of |S| < 2h reaches the threshold (the same 2h tolerance)."""
    predicted = certainty >= threshold
    true_near = np.abs(true_sdf) < h
    precision = float(np.mean(np.abs(true_sdf[predicted]) < 2 * h)) if predicted.any() else 0.0
    recall = float(np.mean(certainty_2h[true_near] >= threshold)) if true_near.any() else float("nan")
    return precision, recall


@metric("rv_certainty", columns=[
    MetricSpec("rv_cert_precision", "", "higher",
               "fraction of voxels certain to hold the RV endocardium (>= threshold of samples) within 2h of it"),
    MetricSpec("rv_cert_recall", "", "higher",
               "fraction of voxels on the true RV endocardium that the samples place within 2h"),
    MetricSpec("rv_cert_f1", "", "higher", "harmonic mean of rv_cert_precision and rv_cert_recall"),
    MetricSpec("rv_cert_mean_on_truth", "", "higher", "mean certainty of the voxels the true RV passes through"),
])
def rv_certainty(shape, observation, reconstruction, *, resolution: int = 32, margin_mm: float = 8.0,
                 threshold: float = 0.5, slice_resolution: int = 96) -> dict:
    """RV endocardium certainty map scores, plus a mid-long-axis slice kept as artifacts."""
    del observation
    if RV_ENDO not in reconstruction.covers:
        raise ObservationError("the reconstruction does not cover the RV endocardium")
    grid, h, axes = certainty_grid(shape, RV_ENDO, resolution, margin_mm)
    pred = reconstruction.predictive(grid, RV_ENDO)
    cert, cert2 = band_probability(pred, h), band_probability(pred, 2 * h)
    truth = shape.sdf(grid, RV_ENDO)
    precision, recall = precision_recall(cert, truth, h, threshold, cert2)
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    out = {"rv_cert_precision": precision, "rv_cert_recall": recall, "rv_cert_f1": f1,
           "rv_cert_mean_on_truth": float(np.mean(cert[np.abs(truth) < h]))}
    # a slice across the long axis (y) through the middle of the RV, at a finer in-plane spacing
    v = shape.vertices[RV_ENDO]
    y_mid = float(np.median(v[:, 1]))
    xs = np.linspace(axes[0][0], axes[0][-1], slice_resolution)
    zs = np.linspace(axes[2][0], axes[2][-1], slice_resolution)
    hs = max(xs[1] - xs[0], zs[1] - zs[0])
    X, Z = np.meshgrid(xs, zs, indexing="xy")
    plane = np.stack([X.ravel(), np.full(X.size, y_mid), Z.ravel()], axis=1)
    out["rv_certainty_slice"] = band_probability(reconstruction.predictive(plane, RV_ENDO), hs).reshape(X.shape)
    out["rv_true_sdf_slice"] = shape.sdf(plane, RV_ENDO).reshape(X.shape)
    out["rv_slice_extent_mm"] = np.array([xs[0], xs[-1], zs[0], zs[-1], y_mid])
    return out


@metric("node_errors", columns=[
    MetricSpec("node_abs_sdf_median_mm", "mm", "lower", "median |true SDF| at the reconstruction mesh's nodes"),
    MetricSpec("node_std_median_mm", "mm", "info", "median predictive std at the reconstruction mesh's nodes"),
])
def node_errors(shape, observation, reconstruction, *, resolution: int | None = None,
                max_nodes: int = 4000, seed: int = 0) -> dict:
    """Per-node |true SDF| and predictive std at the mesh nodes of the covered surfaces (arrays)."""
    del observation
    if not reconstruction.covers:
        raise ObservationError("the reconstruction covers no surface")
    err, std = [], []
    rng = np.random.default_rng(seed)
    per_surface = max(1, max_nodes // len(reconstruction.covers))
    for s in reconstruction.covers:
        nodes = reconstruction_mesh(reconstruction, s, resolution)[0]
        if len(nodes) > per_surface:  # subsample before the (costly) predictive
            nodes = nodes[np.sort(rng.choice(len(nodes), size=per_surface, replace=False))]
        err.append(np.abs(shape.sdf(nodes, s)))
        std.append(reconstruction.predictive(nodes, s).std)
    err, std = np.concatenate(err), np.concatenate(std)
    return {"node_abs_sdf_median_mm": float(np.median(err)), "node_std_median_mm": float(np.median(std)),
            "node_abs_sdf": err.astype(np.float32), "node_std": std.astype(np.float32)}
