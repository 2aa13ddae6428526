"""`real` and `heldout-check`: reconstructions from cine-MRI contours, scored on held-out slices.

Cells observe a heart with `cmr_slices` and `hold_out="alternate"` (a method fits every other
short-axis slice and two long-axis views). `real`: the real frames (dataset `real`) by their
recorded contours (`contours="recorded"`); its geometry, calibration and volume columns compare
with the fitted reference model, a fit to the same contours and not a truth. `heldout-check`:
synthetic hearts under simulated slices, where the truth is known, so that the label-free
held-out score can be checked against the truth-based one of the same fits
(`heldout_agrees_with_truth`). `heldout_slices` needs no ground truth.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from shapeuq.experiments.base import CAL, MESH, Experiment, Presentation, ok_rows, register, trend
from shapeuq.metrics import heldout, volumes  # noqa: F401  (register heldout_slices and volumes)
from shapeuq.publisher.findings import Finding

MIN_METHODS = 3


def heldout_agrees_with_truth(rows) -> Finding:
    """On synthetic hearts, methods rank alike by held-out-slice ECE and by truth-based ECE."""
    claim = ("on synthetic hearts under cmr_slices, the held-out-slice ECE ranks the methods as the "
             "truth-based ECE of the same fits does (Spearman rho across methods > 0.5)")
    by = defaultdict(lambda: ([], []))
    for r in ok_rows(rows, "heldout-check"):
        m = r["metrics"]
        if "heldout_ece" in m and "ece" in m:
            by[r["method_label"]][0].append(m["heldout_ece"])
            by[r["method_label"]][1].append(m["ece"])
    if len(by) < MIN_METHODS:
        return Finding("heldout-check", claim, "not enough cells",
                       f"{len(by)} method(s) with both scores on synthetic hearts; {MIN_METHODS} are needed")
    labels = sorted(by)
    held = np.array([np.mean(by[k][0]) for k in labels])
    truth = np.array([np.mean(by[k][1]) for k in labels])
    rho, _ = trend(held, truth)
    verdict = "agrees" if rho > 0.5 else "disagrees"
    per = ", ".join(f"{k}: {h:.3f} vs {t:.3f}" for k, h, t in zip(labels, held, truth))
    return Finding("heldout-check", claim, verdict, f"Spearman rho = {rho:.2f} over {len(labels)} methods "
                                           f"(held-out ECE vs truth ECE: {per}).")


METRICS = ("heldout_slices", "calibration", "geometry", "volumes", "cost")
OPTIONS = {"geometry": MESH, "calibration": CAL}
COLUMNS = ("heldout_ece", "heldout_crps_mm", "heldout_ac90", "heldout_dist_mm", "ece", "crps_mm", "cd_mm",
           "vol_lv_cavity_ml", "vol_lv_cavity_true_ml", "vol_lv_cavity_cover90", "runtime_s")
HELDOUT_NOTE = ("heldout_*: the predictive of an observation (observed value 0: a contour point lies on its "
                "surface) at the contour points of the slices the method did not see.")

REAL = register(Experiment(
    name="real",
    description=("real cine-MRI contours of two people (end-diastole, end-systole): fit every other short-axis "
                 "slice and two long-axis views, score the predictive at the held-out slices"),
    metrics=METRICS, metric_options=OPTIONS,
    show=Presentation(
        "Real contours: held-out slices", COLUMNS, "heldout_ece",
        (HELDOUT_NOTE, "ece, crps_mm, cd_mm and the volumes compare with biv-me's fitted model, a fit to the same "
                       "contours and not a ground truth."),
        "biv-me contours of two people in the atlas frame; every other short-axis slice and two long-axis views "
        "fitted, the rest held out."),
))

HELDOUT_CHECK = register(Experiment(
    name="heldout-check",
    description=("does the label-free check agree with the truth? The held-out-slice score beside the "
                 "truth-based calibration of the same fits, on synthetic hearts under cmr_slices"),
    metrics=METRICS, metric_options=OPTIONS,
    show=Presentation(
        "Held-out slices against the truth (synthetic hearts, cmr_slices)", COLUMNS, "ece",
        (HELDOUT_NOTE, "ece and crps_mm: the same fits scored against the true signed distance."),
        "Simulated CMR slices (8 mm + 2 mm gap, 1.75 mm shifts, 1.4 mm noise) of synthetic hearts.",
        findings=(heldout_agrees_with_truth,)),
))
