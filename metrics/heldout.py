"""Held-out slices: a score that needs no ground truth.

A method fits the slices of a `SliceObservation`; the slices left out (`observation.held_out`)
are observations it has not seen. A contour point lies on its surface, so the observed value at
each held-out point is 0, and the method's predictive of an observation there (its signed
distance, with whatever noise or misfit term the method adds) is scored against 0: AC at the
20 levels, ECE, CRPS, and |predictive mean| (for a distance-valued predictive: the distance of
the held-out points to the mean surface). Pooled over the covered surfaces that have held-out
points. On synthetic hearts the same fits also have a truth, so the two can be compared.
"""

from __future__ import annotations

import numpy as np

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import ObservationError
from shapeuq.metrics.calibration import calibration_scores, concat_predictives


@metric("heldout_slices", columns=[
    MetricSpec("heldout_ece", "", "lower", "ECE of the predictive of an observation at the held-out slices' points "
                                           "(observed value 0)"),
    MetricSpec("heldout_crps_mm", "mm", "lower", "CRPS of the observed value 0 at the held-out points"),
    MetricSpec("heldout_ac90", "", "target:0.9", "share of held-out points whose 90 % interval holds 0"),
    MetricSpec("heldout_dist_mm", "mm", "lower", "mean |predictive mean| at the held-out points (their distance to "
                                                 "the mean surface, for a distance-valued predictive)"),
    MetricSpec("heldout_points", "", "info", "number of held-out points scored"),
])
def heldout_slices(shape, observation, reconstruction, *, max_points: int | None = 2000, seed: int = 0) -> dict:
    """Scores of the observed value 0 at the held-out slices' contour points (at most `max_points`,
    a seeded random subset), pooled over the covered surfaces."""
    del shape  # no ground truth: the held-out contours are the reference
    held = getattr(observation, "held_out", None)
    if held is None or not len(held):
        raise ObservationError("the observation holds no held-out slices; give a slice scenario with "
                               "hold_out='alternate' (cmr_slices)")
    covered = [s for s in held.surfaces_present if s in reconstruction.covers]
    if not covered:
        raise ObservationError(f"the reconstruction covers none of the held-out surfaces {held.surfaces_present}")
    on = np.isin(held.surface, covered)
    index = np.nonzero(on)[0]
    if max_points is not None and len(index) > max_points:
        index = np.sort(np.random.default_rng(seed).choice(index, size=int(max_points), replace=False))
    preds = []
    for s in covered:
        pts = held.points[index[held.surface[index] == s]]
        if len(pts):
            preds.append(reconstruction.predictive(pts, s))
    pooled = concat_predictives(preds)
    scores = calibration_scores(pooled, np.zeros(len(pooled)))
    return {"heldout_ece": scores["ece"], "heldout_crps_mm": scores["crps_mm"], "heldout_ac90": scores["ac_q90"],
            "heldout_dist_mm": float(np.mean(np.abs(pooled.mean))), "heldout_points": float(len(pooled))}
