"""`ood`: the same observation model on healthy and pathological test hearts; do the std and the
AUSE say where the reconstruction is less reliable?"""

from __future__ import annotations

from shapeuq.experiments.base import SCORING, Experiment, Presentation, healthy, label_means, ok_rows, register
from shapeuq.publisher.findings import Finding
from shapeuq.publisher.layout import CALIBRATION_NOTE, GEOMETRY_NOTE
from shapeuq.publisher.volumes import volume_extras

OOD_STD_RATIO = 1.5
HEALTHY_FALLBACK = "samplers"  # the experiment whose healthy rows stand in when ood has no healthy hearts


def ood_finding(rows) -> Finding:
    """On pathological hearts the std grows by at least OOD_STD_RATIO against the healthy hearts."""
    claim = (f"on pathological hearts the std and the AUSE say that the reconstruction is less reliable "
             f"(mean std >= {OOD_STD_RATIO:g} x that on healthy hearts)")
    well = label_means(rows, "ood", lambda r: healthy(r["shape"]))
    patho = label_means(rows, "ood", lambda r: not healthy(r["shape"]))
    same_observations = {r["scenario_label"] for r in ok_rows(rows, "ood")}
    for label, means in label_means(rows, HEALTHY_FALLBACK, lambda r: healthy(r["shape"])
                                    and r["scenario_label"] in same_observations).items():
        well.setdefault(label, means)  # a suite whose ood experiment has no healthy hearts: the samplers' rows
    labels = [k for k in well if k in patho and "mean_std_mm" in well[k] and "mean_std_mm" in patho[k]]
    if not labels:
        return Finding("ood", claim, "not enough cells", "the ood experiment needs healthy and pathological hearts")
    parts, ok = [], []
    for k in labels:
        h, p = well[k], patho[k]
        ratio = p["mean_std_mm"] / max(h["mean_std_mm"], 1e-12)
        ok.append(ratio >= OOD_STD_RATIO)
        crps = (f", CRPS x{p['crps_mm'] / max(h['crps_mm'], 1e-12):.2f}" if "crps_mm" in h and "crps_mm" in p else "")
        ause = (f", AUSE {h['ause']:.3f} -> {p['ause']:.3f}" if "ause" in h and "ause" in p else "")
        parts.append(f"{k}: std {h['mean_std_mm']:.2f} -> {p['mean_std_mm']:.2f} mm (x{ratio:.2f}){crps}{ause}")
    verdict = "agrees" if all(ok) else ("partly agrees" if any(ok) else "disagrees")
    return Finding("ood", claim, verdict, "healthy -> pathological: " + "; ".join(parts) + ".")


OOD = register(Experiment(
    name="ood",
    description=("out of distribution: the same observation model on healthy and pathological test hearts; "
                 "do the std and the AUSE say where the reconstruction is less reliable?"),
    metrics=("calibration", "calibration_truth", "localisation", "geometry", "cost", "volumes"),
    metric_options=SCORING,
    show=Presentation(
        "Out of distribution: pathological hearts",
        ("ece_truth", "ece", "mean_std_mm", "ause", "ause_const", "spearman_std_err", "crps_truth_mm", "cd_mm",
         "runtime_s"),
        "ece_truth",
        (CALIBRATION_NOTE, GEOMETRY_NOTE, "The findings compare each method's std, CRPS and AUSE here with "
                                          "its rows on the healthy hearts (the samplers experiment's, same "
                                          "observation model, when this suite's ood experiment has no healthy hearts)."),
        "Pathological test hearts (dilated, hypertrophic, RV-dilated), 100 points on all four surfaces.",
        findings=(ood_finding,),
        compare_to="nuts-numpyro", extras=(volume_extras("ood"),)),
))
