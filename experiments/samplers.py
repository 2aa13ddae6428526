"""`samplers` (the paper's Fig. 2): Laplace, HMC and NUTS on Pyro and NumPyro, on the same observations.

Its findings check the samplers' calibration and whether the best DeepSDF method says where it errs.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from shapeuq.experiments.base import (DEEPSDF, REFERENCE_NOTE, SAMPLERS, SCORING, Experiment, Presentation,
                                      label_means, ok_rows, register)
from shapeuq.experiments.reference_runs import reference_extras
from shapeuq.publisher.figures import ac_boxplots_by_condition
from shapeuq.publisher.findings import Finding
from shapeuq.publisher.layout import CALIBRATION_NOTE, GEOMETRY_NOTE
from shapeuq.publisher.volumes import volume_extras

# the goals a calibrated and localising UQ method should reach on the healthy hearts
GOAL_ECE, GOAL_SPEARMAN, GOAL_AUSE_SHARE = 0.05, 0.4, 0.5


def samplers_finding(rows) -> Finding:
    """Laplace, HMC and NUTS reach ECE < 0.1 on the mesh nodes."""
    claim = "Laplace, HMC and NUTS are well calibrated on the MAP/MMSE mesh nodes (ECE < 0.1)"
    ece = defaultdict(list)
    for r in ok_rows(rows, "samplers"):
        if r["method"] in SAMPLERS and "ece" in r["metrics"]:
            ece[r["method_label"]].append(r["metrics"]["ece"])
    if not ece:
        return Finding("samplers", claim, "not enough cells", "no sampler cell finished")
    means = {m: float(np.mean(v)) for m, v in sorted(ece.items())}
    good = [m for m, v in means.items() if v < 0.1]
    verdict = "agrees" if len(good) == len(means) else ("partly agrees" if good else "disagrees")
    return Finding("samplers", claim, verdict,
                   "mean ECE: " + ", ".join(f"{m} {v:.3f}" for m, v in means.items()) + ".")


def localisation_finding(rows) -> Finding:
    """The best DeepSDF method on the healthy hearts is calibrated and its std follows its error."""
    claim = (f"the best DeepSDF method on the healthy hearts is calibrated (ECE <= {GOAL_ECE}) and says where it "
             f"errs (Spearman(std, |error|) >= {GOAL_SPEARMAN}, AUSE <= {GOAL_AUSE_SHARE:g} x a constant std's)")
    means = label_means(rows, "samplers", lambda r: r["method"] in DEEPSDF)
    means = {k: v for k, v in means.items() if {"ece", "spearman_std_err", "ause", "ause_const"} <= set(v)}
    if not means:
        return Finding("localisation", claim, "not enough cells", "no DeepSDF sampler cell with localisation scores")

    def meets(v):
        return (v["ece"] <= GOAL_ECE, v["spearman_std_err"] >= GOAL_SPEARMAN,
                v["ause"] <= GOAL_AUSE_SHARE * v["ause_const"])

    best = min(means, key=lambda k: (-sum(meets(means[k])), means[k]["ece"]))
    v = means[best]
    hit = meets(v)
    verdict = "agrees" if all(hit) else ("partly agrees" if any(hit) else "disagrees")
    lead = max(means, key=lambda k: means[k]["spearman_std_err"])
    return Finding("localisation", claim, verdict,
                   f"best: {best}: ECE {v['ece']:.3f}, Spearman {v['spearman_std_err']:.2f}, AUSE {v['ause']:.3f} "
                   f"vs constant std {v['ause_const']:.3f} ({'met' if hit[0] else 'missed'}, "
                   f"{'met' if hit[1] else 'missed'}, {'met' if hit[2] else 'missed'}); highest Spearman: {lead} "
                   f"{means[lead]['spearman_std_err']:.2f}.")


SAMPLERS_EXPERIMENT = register(Experiment(
    name="samplers",
    description="Fig. 2: Laplace, HMC and NUTS on Pyro and NumPyro; AC over 20 levels, ECE, CRPS, sharpness",
    metrics=("calibration", "calibration_truth", "localisation", "geometry", "sampling", "cost", "volumes"),
    metric_options=SCORING,
    show=Presentation(
        "Samplers (the paper's Fig. 2)",
        ("ece_truth", "crps_truth_mm", "ece_band", "ece", "sharpness90_truth_mm", "mean_std_mm", "rhat_max",
         "ess_bulk_min", "ess_tail_min", "ess_bulk_at_cap", "cd_mm", "runtime_s"),
        "ece_truth", (CALIBRATION_NOTE, GEOMETRY_NOTE, REFERENCE_NOTE),
        "Laplace (multimodal), HMC and NUTS on Pyro and NumPyro, on the same observations.",
        figures=(ac_boxplots_by_condition,),
        findings=(samplers_finding, localisation_finding),
        surface_maps="",
        compare_to="nuts-numpyro", extras=(volume_extras("samplers"), reference_extras("samplers"))),
))
