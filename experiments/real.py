"""`real`: reconstructions from cine-MRI contours, scored on held-out slices (no ground truth needed).

Cells observe a heart with `cmr_slices` and `hold_out="alternate"` (a method fits every other
short-axis slice and two long-axis views): on the real frames (dataset `real`) with
`contours="recorded"`, on synthetic hearts with simulated slices. `heldout_slices` scores the
predictive of an observation at the left-out slices' points; on the real frames the geometry,
calibration and volume columns compare with the fitted reference model (a fit to the same
contours, not a truth), on synthetic hearts with the truth, so that the label-free score can be
checked against it (`heldout_agrees_with_truth`).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from shapeuq.experiments.base import CAL, MESH, Experiment, Presentation, ok_rows, register, trend
from shapeuq.metrics import heldout, volumes  # noqa: F401  (register heldout_slices and volumes)
from shapeuq.publisher.findings import Finding

MIN_METHODS = 3


def _is_real(shape_id: str) -> bool:
    return shape_id.startswith("patient")


def heldout_agrees_with_truth(rows) -> Finding:
    """On synthetic hearts, methods rank alike by held-out-slice ECE and by truth-based ECE."""
    claim = ("on synthetic hearts under cmr_slices, the held-out-slice ECE ranks the methods as the "
             "truth-based ECE of the same fits does (Spearman rho across methods > 0.5)")
    by = defaultdict(lambda: ([], []))
    for r in ok_rows(rows, "real"):
        m = r["metrics"]
        if not _is_real(r["shape"]) and "heldout_ece" in m and "ece" in m:
            by[r["method_label"]][0].append(m["heldout_ece"])
            by[r["method_label"]][1].append(m["ece"])
    if len(by) < MIN_METHODS:
        return Finding("real", claim, "not enough cells",
                       f"{len(by)} method(s) with both scores on synthetic hearts; {MIN_METHODS} are needed")
    labels = sorted(by)
    held = np.array([np.mean(by[k][0]) for k in labels])
    truth = np.array([np.mean(by[k][1]) for k in labels])
    rho, _ = trend(held, truth)
    verdict = "agrees" if rho > 0.5 else "disagrees"
    per = ", ".join(f"{k}: {h:.3f} vs {t:.3f}" for k, h, t in zip(labels, held, truth))
    return Finding("real", claim, verdict, f"Spearman rho = {rho:.2f} over {len(labels)} methods "
                                           f"(held-out ECE vs truth ECE: {per}).")


REAL = register(Experiment(
    name="real",
    description=("cine-MRI contours: fit every other short-axis slice and two long-axis views, score the "
                 "predictive at the held-out slices (real frames of two people; synthetic hearts under "
                 "cmr_slices to check the held-out score against the truth)"),
    metrics=("heldout_slices", "calibration", "geometry", "volumes", "cost"),
    metric_options={"geometry": MESH, "calibration": CAL},
    show=Presentation(
        "Real contours: held-out slices",
        ("heldout_ece", "heldout_crps_mm", "heldout_ac90", "heldout_dist_mm", "ece", "cd_mm",
         "vol_lv_cavity_ml", "vol_lv_cavity_true_ml", "vol_lv_cavity_cover90", "runtime_s"),
        "heldout_ece",
        ("heldout_*: the predictive of an observation (observed value 0: a contour point lies on its surface) "
         "at the contour points of the slices the method did not see.",
         "On the real frames (patient*) ece, cd_mm and the volumes compare with biv-me's fitted model, a fit "
         "to the same contours and not a ground truth; on synthetic hearts with the truth."),
        "Every other short-axis slice and two long-axis views fitted, the rest held out.",
        findings=(heldout_agrees_with_truth,)),
))
