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
from shapeuq.experiments.real_figure import real_frames_figure
from shapeuq.metrics import heldout, sampling, volumes  # noqa: F401  (register heldout_slices, sampling, volumes)
from shapeuq.publisher.findings import Finding

MIN_METHODS = 3
CARRIES = 0.1  # a held-out ECE or a coverage within this of its synthetic value carries over
NOISE_MODEL = "noise model"  # the label part that names a row of the noise model


def _label_means(rows, experiment: str, column: str) -> dict[str, float]:
    """method label -> mean of `column` over the experiment's ok non-reference rows that have it."""
    acc = defaultdict(list)
    for r in ok_rows(rows, experiment):
        if r["metrics"].get(column) is not None:
            acc[r["method_label"]].append(r["metrics"][column])
    return {k: float(np.mean(v)) for k, v in acc.items()}


def _paired(rows, column: str) -> tuple[list[str], dict[str, float], dict[str, float]]:
    """(the method labels with `column` on both, real means, synthetic (heldout-check) means)."""
    real, synth = _label_means(rows, "real", column), _label_means(rows, "heldout-check", column)
    return sorted(set(real) & set(synth)), real, synth


def calibration_carries_over(rows) -> Finding:
    """Each method's held-out-slice ECE on real contours is within CARRIES of its value on synthetic slices."""
    claim = (f"a method's held-out-slice ECE on real contours is within {CARRIES} of its ECE on synthetic hearts "
             "under cmr_slices (the synthetic calibration carries over to real contours)")
    labels, real, synth = _paired(rows, "heldout_ece")
    if not labels:
        return Finding("real", claim, "not enough cells", "no method with held-out ECE on both real and synthetic slices")
    gaps = {k: real[k] - synth[k] for k in labels}
    n_ok = sum(abs(g) <= CARRIES for g in gaps.values())
    verdict = "agrees" if n_ok == len(labels) else "disagrees" if n_ok == 0 else "partly agrees"
    per = ", ".join(f"{k}: {real[k]:.3f} real vs {synth[k]:.3f} synthetic ({gaps[k]:+.3f})" for k in labels)
    return Finding("real", claim, verdict, f"{n_ok} of {len(labels)} methods within {CARRIES}: {per}.")


def noise_model_carries_over(rows) -> Finding:
    """The noise model's held-out ECE is lower than the paper likelihood's on real contours as on synthetic slices."""
    claim = ("the noise model (zeta^2 inferred, predictive of an observation) is better calibrated at held-out slices "
             "than the paper's likelihood, on real contours as on synthetic hearts")
    real, synth = _label_means(rows, "real", "heldout_ece"), _label_means(rows, "heldout-check", "heldout_ece")
    noise = [k for k in real if NOISE_MODEL in k and k in synth]
    paper = [k for k in real if NOISE_MODEL not in k and k in synth]
    if not noise or not paper:
        return Finding("real", claim, "not enough cells", "needs a noise-model row and a paper-likelihood row in "
                                                          "both real and heldout-check")
    d_real = min(real[k] for k in noise) - min(real[k] for k in paper)
    d_synth = min(synth[k] for k in noise) - min(synth[k] for k in paper)
    verdict = "agrees" if d_real < 0 and d_synth < 0 else "disagrees" if d_real >= 0 and d_synth >= 0 else "partly agrees"
    return Finding("real", claim, verdict,
                   f"best noise-model minus best paper-likelihood held-out ECE: {d_real:+.3f} on real contours, "
                   f"{d_synth:+.3f} on synthetic hearts ({', '.join(noise)} against {', '.join(paper)}).")


def volumes_carry_over(rows) -> Finding:
    """The LV-volume 90 % interval covers the reference on real frames as often as it covers the truth on synthetic hearts."""
    claim = (f"the LV cavity volume's 90 % interval covers the reference model's volume on real frames about as often "
             f"(within {CARRIES}) as it covers the true volume on synthetic hearts under cmr_slices")
    labels, real, synth = _paired(rows, "vol_lv_cavity_cover90")
    if not labels:
        return Finding("real", claim, "not enough cells", "no method with volume coverage on both real and synthetic")
    bias = {e: _label_means(rows, e, "vol_lv_cavity_ml") for e in ("real", "heldout-check")}
    truth = {e: _label_means(rows, e, "vol_lv_cavity_true_ml") for e in ("real", "heldout-check")}
    n_ok = sum(abs(real[k] - synth[k]) <= CARRIES for k in labels)
    verdict = "agrees" if n_ok == len(labels) else "disagrees" if n_ok == 0 else "partly agrees"
    per = ", ".join(f"{k}: coverage {real[k]:.2f} real vs {synth[k]:.2f} synthetic, mean bias "
                    f"{bias['real'][k] - truth['real'][k]:+.0f} mL real vs "
                    f"{bias['heldout-check'][k] - truth['heldout-check'][k]:+.0f} mL synthetic" for k in labels)
    return Finding("real", claim, verdict, f"{n_ok} of {len(labels)} methods within {CARRIES}: {per}.")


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
# the convergence gate (`sampling`) for the real frames: an MCMC row whose chains disagree there is marked
# unconverged in its notes and left unranked
REAL_METRICS = (*METRICS, "sampling")
OPTIONS = {"geometry": MESH, "calibration": CAL}
COLUMNS = ("heldout_ece", "heldout_crps_mm", "heldout_ac90", "heldout_dist_mm", "ece", "crps_mm", "cd_mm",
           "vol_lv_cavity_ml", "vol_lv_cavity_true_ml", "vol_lv_cavity_cover90", "runtime_s")
HELDOUT_NOTE = ("heldout_*: the predictive of an observation (observed value 0: a contour point lies on its "
                "surface) at the contour points of the slices the method did not see.")


def slices_experiment(name: str, description: str, title: str, rank_by: str, note: str, summary: str,
                      metrics: tuple[str, ...] = METRICS, **show) -> Experiment:
    """An experiment of held-out slices: `METRICS` with their options, the headline `COLUMNS`."""
    return register(Experiment(name=name, description=description, metrics=metrics, metric_options=OPTIONS,
                               show=Presentation(title, COLUMNS, rank_by, (HELDOUT_NOTE, note), summary, **show)))


REAL = slices_experiment(
    "real",
    "real cine-MRI contours of two people (end-diastole, end-systole): fit every other short-axis slice and two "
    "long-axis views, score the predictive at the held-out slices",
    "Real contours: held-out slices", "heldout_ece",
    "ece, crps_mm, cd_mm and the volumes compare with biv-me's fitted model, a fit to the same contours and not a "
    "ground truth.",
    "biv-me contours of two people in the atlas frame; every other short-axis slice and two long-axis views fitted, "
    "the rest held out.",
    metrics=REAL_METRICS, figures=(real_frames_figure,),
    findings=(calibration_carries_over, noise_model_carries_over, volumes_carry_over))

HELDOUT_CHECK = slices_experiment(
    "heldout-check",
    "does the label-free check agree with the truth? The held-out-slice score beside the truth-based calibration "
    "of the same fits, on synthetic hearts under cmr_slices",
    "Held-out slices against the truth (synthetic hearts, cmr_slices)", "ece",
    "ece and crps_mm: the same fits scored against the true signed distance.",
    "Simulated CMR slices (8 mm + 2 mm gap, 1.75 mm shifts, 1.4 mm noise) of synthetic hearts.",
    findings=(heldout_agrees_with_truth,))
