"""Calibration and proper scoring of a Predictive against the true signed distance.

Math (plain functions on a `Predictive` or arrays): `achieved_coverage` (the paper's eq. 12),
`ece` (eq. 13), `sharpness`, `crps_samples`, `crps_gaussian`, `crps`. The registered metric
`calibration` evaluates a reconstruction's predictive at a named set of evaluation points
(`mesh_nodes`, `gt_surface`, `gt_band`) against the exact SDF of the ground truth there.
Exact definitions: docs/metrics.md.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import SURFACES, ObservationError, Predictive, Reconstruction
from shapeuq.metrics.geometry import face_normals, reconstruction_mesh, sample_surface

#: The 20 nominal coverage levels q = 0.05, 0.10, ..., 1.00 of the paper (eq. 12-13).
LEVELS = np.round(np.arange(1, 21) * 0.05, 2)
POINT_SETS = ("mesh_nodes", "gt_surface", "gt_band")
DEFAULT_MAX_POINTS = 5000


def level_column(q: float) -> str:
    """Column name of AC at level q: 0.05 -> 'ac_q05', 1.0 -> 'ac_q100'."""
    return f"ac_q{int(round(q * 100)):02d}"


def _truth(predictive: Predictive, truth: np.ndarray) -> np.ndarray:
    y = np.asarray(truth, dtype=np.float64).reshape(-1)
    if len(y) != len(predictive):
        raise ValueError(f"predictive has {len(predictive)} points but truth has {len(y)}; give one truth per point")
    if not np.all(np.isfinite(predictive.mean)):
        bad = int(np.sum(~np.isfinite(predictive.mean)))
        raise ValueError(f"predictive is not finite at {bad} of {len(y)} points; check the method's output")
    return y


def achieved_coverage(predictive: Predictive, truth: np.ndarray, levels: np.ndarray = LEVELS) -> np.ndarray:
    """AC(q): fraction of points whose truth lies in the central q-interval (closed), per level.

    Intervals are [Q(0.5 - q/2), Q(0.5 + q/2)]: empirical quantiles (linear interpolation) for
    samples, Gaussian quantiles for mean/std predictives.
    """
    y = _truth(predictive, truth)
    levels = np.asarray(levels, dtype=np.float64).reshape(-1)
    if np.any((levels <= 0) | (levels > 1)):
        raise ValueError("coverage levels must lie in (0, 1]")
    probs = np.concatenate([0.5 - levels / 2, 0.5 + levels / 2])
    quant = predictive.quantile(probs)  # (2L, K)
    lo, hi = quant[: len(levels)], quant[len(levels):]
    return np.mean((lo <= y[None, :]) & (y[None, :] <= hi), axis=1)


def ece(coverage: np.ndarray, levels: np.ndarray = LEVELS) -> float:
    """Expected calibration error (eq. 13): mean over levels of |AC(q_m) - q_m|."""
    coverage = np.asarray(coverage, dtype=np.float64).reshape(-1)
    levels = np.asarray(levels, dtype=np.float64).reshape(-1)
    if coverage.shape != levels.shape:
        raise ValueError(f"got {len(coverage)} coverages for {len(levels)} levels; give one per level")
    return float(np.mean(np.abs(coverage - levels)))


def sharpness(predictive: Predictive, q: float = 0.9) -> float:
    """Mean width (mm) of the central q-interval over the points."""
    lo, hi = predictive.interval(q)
    return float(np.mean(hi - lo))


def crps_samples(samples: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Unbiased ("fair") sample CRPS per point, (K,), from samples (S, K).

    CRPS = mean_i |X_i - y| - 1/(2 S (S-1)) sum_{i != j} |X_i - X_j|, the pair sum computed in
    O(S log S) from the sorted samples: sum_{i != j} |X_i - X_j| = 2 sum_k (2k - S + 1) X_(k).
    With S = 1 it is |X_1 - y|, the CRPS of a point mass.
    """
    x = np.asarray(samples, dtype=np.float64)
    y = np.asarray(truth, dtype=np.float64).reshape(-1)
    if x.ndim != 2 or x.shape[1] != len(y):
        raise ValueError(f"samples must have shape (S, K) with K = {len(y)}, got {x.shape}")
    s = x.shape[0]
    first = np.mean(np.abs(x - y[None, :]), axis=0)
    if s == 1:
        return first
    xs = np.sort(x, axis=0)
    weights = 2 * np.arange(s) - s + 1
    pair_sum = 2.0 * (weights @ xs)
    return first - pair_sum / (2.0 * s * (s - 1))


def crps_gaussian(mean: np.ndarray, std: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Closed-form CRPS of N(mean, std^2) per point: std [z(2 Phi(z) - 1) + 2 phi(z) - 1/sqrt(pi)].

    std = 0 gives |y - mean| (a point mass).
    """
    mu = np.asarray(mean, dtype=np.float64).reshape(-1)
    sd = np.broadcast_to(np.asarray(std, dtype=np.float64), mu.shape)
    y = np.asarray(truth, dtype=np.float64).reshape(-1)
    out = np.abs(y - mu)
    pos = sd > 0
    z = (y[pos] - mu[pos]) / sd[pos]
    out[pos] = sd[pos] * (z * (2 * norm.cdf(z) - 1) + 2 * norm.pdf(z) - 1 / np.sqrt(np.pi))
    return out


def crps(predictive: Predictive, truth: np.ndarray) -> np.ndarray:
    """CRPS per point (mm): the unbiased sample estimator or the Gaussian closed form."""
    y = _truth(predictive, truth)
    if predictive.samples is not None:
        return crps_samples(predictive.samples, y)
    return crps_gaussian(predictive.mean, predictive.std, y)


def calibration_scores(predictive: Predictive, truth: np.ndarray, levels: np.ndarray = LEVELS) -> dict[str, float]:
    """All calibration columns (AC per level, ECE, CRPS, sharpness, mean std) for one point set."""
    ac = achieved_coverage(predictive, truth, levels)
    out = {level_column(q): float(a) for q, a in zip(levels, ac)}
    out["ece"] = ece(ac, levels)
    out["crps_mm"] = float(np.mean(crps(predictive, truth)))
    out["sharpness90_mm"] = sharpness(predictive, 0.9)
    out["mean_std_mm"] = float(np.mean(predictive.std))
    return out


def _subsample(n_total: int, max_points: int | None, rng: np.random.Generator) -> np.ndarray:
    if max_points is None or n_total <= max_points:
        return np.arange(n_total)
    return np.sort(rng.choice(n_total, size=max_points, replace=False))


def evaluation_points(shape, reconstruction, surface: int, points: str = "mesh_nodes", *,
                      band_mm: float = 2.0, max_points: int | None = DEFAULT_MAX_POINTS,
                      resolution: int | None = None, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Evaluation points (K, 3) of one surface and the true SDF there (K,), in mm.

    mesh_nodes: the nodes of the reconstruction's mean/MAP mesh (the paper's choice), at most
                `max_points` of them (a seeded subset);
    gt_surface: `max_points` area-uniform points on the ground-truth surface (true SDF 0);
    gt_band:    `max_points` points offset from area-uniform ground-truth surface points along the
                face normal by U(-band_mm, band_mm); their exact true SDF.
    The same arguments give the same (read-only) arrays once per reconstruction (see
    `Reconstruction.memo`), so metrics that score the same points share them and their predictive.
    """
    if points not in POINT_SETS:
        raise ValueError(f"unknown evaluation point set {points!r}; choose one of {', '.join(POINT_SETS)}")
    memo = getattr(reconstruction, "memo", None)
    if memo is None:  # not a Reconstruction (duck-typed): nothing to share
        return _evaluation_points(shape, reconstruction, surface, points, band_mm, max_points, resolution, seed)
    key = ("evaluation_points", id(shape), surface, points, float(band_mm), max_points, resolution, seed)
    return memo(key, lambda: _readonly(*_evaluation_points(shape, reconstruction, surface, points, band_mm,
                                                           max_points, resolution, seed)))


def _readonly(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for arr in arrays:
        arr.setflags(write=False)
    return arrays


def _evaluation_points(shape, reconstruction, surface: int, points: str, band_mm: float,
                       max_points: int | None, resolution: int | None, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(np.random.SeedSequence([seed, surface, POINT_SETS.index(points)]))
    if points == "mesh_nodes":
        nodes = reconstruction_mesh(reconstruction, surface, resolution)[0]
        nodes = nodes[_subsample(len(nodes), max_points, rng)]
        return nodes, shape.sdf(nodes, surface)
    if max_points is None or max_points < 1:
        raise ValueError(f"points={points!r} samples max_points points on the ground truth; give max_points >= 1")
    v, f = shape.mesh(surface)
    pts, tri = sample_surface(v, f, max_points, rng, return_faces=True)
    if points == "gt_surface":
        return pts, np.zeros(len(pts))
    if not band_mm > 0:
        raise ValueError(f"band_mm must be > 0 for points='gt_band', got {band_mm}")
    offset = rng.uniform(-band_mm, band_mm, size=len(pts))
    pts = pts + offset[:, None] * face_normals(v, f)[tri]
    return pts, shape.sdf(pts, surface)


def _calibration_columns() -> list[MetricSpec]:
    cols = [MetricSpec(level_column(q), "", f"target:{q:g}", f"achieved coverage of the central {q:g}-interval")
            for q in LEVELS]
    cols += [
        MetricSpec("ece", "", "lower", "expected calibration error, mean |AC(q) - q| over 20 levels"),
        MetricSpec("crps_mm", "mm", "lower", "continuous ranked probability score, mean over points"),
        MetricSpec("sharpness90_mm", "mm", "lower", "mean width of the central 90% interval (judge with ECE)"),
        MetricSpec("mean_std_mm", "mm", "info", "mean predictive std"),
    ]
    for s in SURFACES:
        cols += [
            MetricSpec(f"ece_{s}", "", "lower", f"ECE on the {s} evaluation points"),
            MetricSpec(f"crps_{s}_mm", "mm", "lower", f"CRPS on the {s} evaluation points"),
        ]
    return cols


@metric("calibration", columns=_calibration_columns())
def calibration(shape, observation, reconstruction, *, points: str = "mesh_nodes", band_mm: float = 2.0,
                max_points: int | None = DEFAULT_MAX_POINTS, resolution: int | None = None,
                seed: int = 0) -> dict[str, float]:
    """AC(q) for 20 levels, ECE, CRPS, sharpness and mean std, pooled over the covered surfaces.

    Pooling: the evaluation points of all covered surfaces are concatenated and scored as one set;
    `ece_<surface>` and `crps_<surface>_mm` score each covered surface on its own.
    """
    del observation  # calibration is judged against the ground truth only
    if not reconstruction.covers:
        raise ObservationError("the reconstruction covers no surface: calibration is not applicable")
    out: dict[str, float] = {}
    pooled_pred, pooled_truth = [], []
    for s in reconstruction.covers:
        pts, truth = evaluation_points(shape, reconstruction, s, points, band_mm=band_mm,
                                       max_points=max_points, resolution=resolution, seed=seed)
        pred = reconstruction.predictive(pts, s)
        y = _truth(pred, truth)
        out[f"ece_{SURFACES[s]}"] = ece(achieved_coverage(pred, y))
        out[f"crps_{SURFACES[s]}_mm"] = float(np.mean(crps(pred, y)))
        pooled_pred.append(pred)
        pooled_truth.append(y)
    out.update(calibration_scores(concat_predictives(pooled_pred), np.concatenate(pooled_truth)))
    return out


def concat_predictives(preds: list[Predictive]) -> Predictive:
    """One Predictive over the union of the points of several (all samples with equal S, or Gaussian)."""
    if len(preds) == 1:
        return preds[0]
    if all(p.samples is not None for p in preds) and len({p.samples.shape[0] for p in preds}) == 1:
        return Predictive(samples=np.concatenate([p.samples for p in preds], axis=1))
    if any(p.samples is not None for p in preds):
        raise ValueError("cannot pool predictives of different kinds or sample counts across surfaces; "
                         "return the same number of samples for every surface")
    return Predictive(mean=np.concatenate([p.mean for p in preds]), std=np.concatenate([p.std for p in preds]))


@metric("calibration_distance", columns=[
    MetricSpec("ece_dist", "", "lower", "ECE with the implicit's mean and std divided by |grad mean| (mm)"),
    MetricSpec("crps_dist_mm", "mm", "lower", "CRPS in distance units (implicit / |grad mean|)"),
    MetricSpec("sharpness90_dist_mm", "mm", "lower", "sharpness in distance units (implicit / |grad mean|)"),
])
def calibration_distance(shape, observation, reconstruction, **options) -> dict[str, float]:
    """Calibration of an implicit-field reconstruction converted to distance units.

    Neither SPSR's nor BSSD's implicit is a distance, so besides the raw implicit's std (the
    paper's choice) they are scored with mean and std divided by |grad mean|. Applies to
    reconstructions that offer `in_units("distance")`; others are not applicable.
    """
    in_units = getattr(reconstruction, "in_units", None)
    if in_units is None:
        raise ObservationError("the reconstruction has no implicit field to convert to distance units")
    converted = in_units("distance")
    if isinstance(converted, Reconstruction) and isinstance(reconstruction, Reconstruction):
        converted.share_meshes(reconstruction)  # same fields, same level sets: mesh them once
    out = calibration(shape, observation, converted, **options)
    return {"ece_dist": out["ece"], "crps_dist_mm": out["crps_mm"], "sharpness90_dist_mm": out["sharpness90_mm"]}


TRUTH_SETS = {"truth": "gt_surface", "band": "gt_band"}


@metric("calibration_truth", columns=[
    MetricSpec(f"{c}_{tag}{unit and '_' + unit}", unit, direction, f"{doc} on {where}")
    for tag, where in (("truth", "area-uniform points of the true surfaces"),
                       ("band", "points within band_mm of the true surfaces"))
    for c, unit, direction, doc in (("ece", "", "lower", "ECE"), ("crps", "mm", "lower", "CRPS"),
                                    ("sharpness90", "mm", "lower", "mean width of the central 90% interval"),
                                    ("ac90", "", "target:0.9", "achieved coverage of the central 90% interval"))])
def calibration_truth(shape, observation, reconstruction, *, band_mm: float = 2.0,
                      max_points: int | None = DEFAULT_MAX_POINTS, seed: int = 0) -> dict[str, float]:
    """The headline calibration: scored on points that depend on the heart only, never on the method
    (the true surfaces, `_truth`, and the band around them, `_band`), so that every method of a cell
    is judged on the same points and a surface a method failed to mesh is still scored."""
    out: dict[str, float] = {}
    for tag, points in TRUTH_SETS.items():
        got = calibration(shape, observation, reconstruction, points=points, band_mm=band_mm,
                          max_points=max_points, seed=seed)
        out.update({f"ece_{tag}": got["ece"], f"crps_{tag}_mm": got["crps_mm"],
                    f"sharpness90_{tag}_mm": got["sharpness90_mm"], f"ac90_{tag}": got[level_column(0.9)]})
    return out
