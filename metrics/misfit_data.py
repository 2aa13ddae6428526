"""What the misfit model is fitted from: per-point residuals and features of a method's fits.

`misfit_data` returns, at the `calibration` metric's evaluation points (same options, same
points), the residual truth - mean, the predictive std, the distance to the nearest observed
point, the surface index, the point itself (mm) and the fit's RMS residual at the observed points, as per-point arrays (stored as the cell's artifacts); `shapeuq
fit-misfit` reads them back from the validation runs and fits `methods.deepsdf.misfit_model`.
"""

from __future__ import annotations

import numpy as np

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import ObservationError
from shapeuq.datasets.shape import nearest_distance
from shapeuq.metrics.calibration import DEFAULT_MAX_POINTS, evaluation_points


@metric("misfit_data", columns=[
    MetricSpec("residual_rms_mm", "mm", "info", "RMS of truth - predictive mean at the evaluation points"),
    MetricSpec("residual_std_ratio", "", "info", "RMS residual / RMS predictive std: >1 means the spread is too small"),
])
def misfit_data(shape, observation, reconstruction, *, max_points: int | None = DEFAULT_MAX_POINTS,
                resolution: int | None = None, seed: int = 0) -> dict:
    """Per-point residual, std, data distance and surface (arrays) and two summary scalars."""
    if not reconstruction.covers:
        raise ObservationError("the reconstruction covers no surface")
    res, std, dist, surf, where = [], [], [], [], []
    fit_res = [observation.sdf[observation.surface == s] - reconstruction.predictive(
        observation.points[observation.surface == s], int(s)).mean for s in np.unique(observation.surface)
        if int(s) in reconstruction.covers]
    fit_rms = float(np.sqrt(np.mean(np.concatenate(fit_res) ** 2))) if fit_res else 0.0
    for s in reconstruction.covers:
        pts, truth = evaluation_points(shape, reconstruction, s, "mesh_nodes", max_points=max_points,
                                       resolution=resolution, seed=seed)
        pred = reconstruction.predictive(pts, s)
        res.append(truth - pred.mean)
        std.append(pred.std)
        dist.append(nearest_distance(pts, observation.points))
        surf.append(np.full(len(pts), s))
        where.append(pts)
    res, std = np.concatenate(res), np.concatenate(std)
    rms_std = float(np.sqrt(np.mean(std**2)))
    return {"residual_rms_mm": float(np.sqrt(np.mean(res**2))),
            "residual_std_ratio": float(np.sqrt(np.mean(res**2)) / rms_std) if rms_std > 0 else None,
            "misfit_residual": res.astype(np.float32), "misfit_std": std.astype(np.float32),
            "misfit_dist": np.concatenate(dist).astype(np.float32), "misfit_surface": np.concatenate(surf).astype(np.int8),
            "misfit_points": np.concatenate(where).astype(np.float32),
            "misfit_fit_rms": np.full(len(res), fit_rms, dtype=np.float32)}
