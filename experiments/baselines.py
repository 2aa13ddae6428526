"""`baselines` (the paper's Fig. 4): SPSR and BSSD (oracle/estimated normals) against the DeepSDF samplers.

Its own metric `spsr_nodes` scores every method on the nodes of SPSR's mean mesh of the same
observation (it refits SPSR, so it needs the methods layer and lives here, not in `metrics/`).
"""

from __future__ import annotations

import numpy as np

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.status import Status
from shapeuq.core.types import ObservationError
from shapeuq.experiments.base import (CAL, CALIBRATION_POINTS, REFERENCE_NOTE, SCORING, Experiment, Presentation,
                                      register)
from shapeuq.publisher.figures import ac_boxplots_by_condition
from shapeuq.publisher.findings import Finding
from shapeuq.publisher.layout import CALIBRATION_NOTE, GEOMETRY_NOTE
from shapeuq.publisher.volumes import volume_extras

BASELINE_METHODS = ("spsr", "bssd", "spsr-dist", "bssd-dist", "geospsr")  # the methods that need normals


@metric("spsr_nodes", columns=[
    MetricSpec("ece_on_spsr_nodes", "", "lower",
               "ECE of the method's predictive on the nodes of SPSR's mean mesh of the same observation"),
    MetricSpec("crps_on_spsr_nodes_mm", "mm", "lower", "CRPS on the nodes of SPSR's mean mesh"),
])
def spsr_nodes(shape, observation, reconstruction, *, grid: int = 32, max_points: int = CALIBRATION_POINTS,
               seed: int = 0) -> dict[str, float]:
    """Score any method on the nodes of the SPSR mean mesh (the paper's Fig. 4 comparison).

    SPSR is refitted here on the same observation (deterministic), so every method of a
    `baselines` cell is evaluated on the same nodes; surfaces both cover are pooled.
    """
    from shapeuq.core.types import Context
    from shapeuq.metrics.calibration import achieved_coverage, concat_predictives, crps, ece
    from shapeuq.metrics.geometry import reconstruction_mesh
    from shapeuq.methods.baselines.spsr import SPSR

    if observation.normals is None:
        raise ObservationError("SPSR's nodes need oriented normals; this observation has none")
    ref = SPSR(SPSR.make_params({"grid": grid})).run(observation, Context(seed=seed))
    surfaces = sorted(set(ref.covers) & set(reconstruction.covers))
    if not surfaces:
        raise ObservationError("the method and SPSR cover no common surface")
    rng = np.random.default_rng(seed)
    preds, truths = [], []
    for s in surfaces:
        nodes = reconstruction_mesh(ref, s, None)[0]  # an open SPSR level set: EmptyMeshError, the metric not scored
        if len(nodes) > max_points:
            nodes = nodes[np.sort(rng.choice(len(nodes), size=max_points, replace=False))]
        preds.append(reconstruction.predictive(nodes, s))
        truths.append(shape.sdf(nodes, s))
    pred, truth = concat_predictives(preds), np.concatenate(truths)
    return {"ece_on_spsr_nodes": ece(achieved_coverage(pred, truth)),
            "crps_on_spsr_nodes_mm": float(np.mean(crps(pred, truth)))}


def baselines_finding(rows) -> Finding:
    """The baselines cover only the chambers they observe, and refuse an observation without normals
    wherever the suite gives them one (in any experiment). A suite that gives them none (the default
    suite schedules them only with oracle or estimated normals) tests the coverage part alone, and
    the evidence says so."""
    claim = "the baselines need normals and cannot cover an unobserved chamber"
    base = [r for r in rows if r["method"] in BASELINE_METHODS]
    if not base:
        return Finding("baselines", claim, "not enough cells", "no baseline cell in the store")
    offered = [r for r in base if (r.get("scenario_params") or {}).get("normals", "none") == "none"]
    refused = [r for r in offered if r["status"] == Status.SKIPPED and "normals" in (r["error"] or "")]
    lv_only = [r for r in base if r["status"] == Status.OK and r["scenario"] in ("lv_only", "sparsity")]
    uncovered = [r for r in lv_only if not any(f"cd_{s}_mm" in r["metrics"] for s in ("rv_endo", "rv_epi"))]
    if not offered and not lv_only:
        return Finding("baselines", claim, "not enough cells",
                       "no baseline cell without normals and none on an LV-only observation")
    if not offered:  # the claim is what these rows can test
        claim = "the baselines cannot cover an unobserved chamber"
    parts = ([f"{len(refused)}/{len(offered)} cells without normals were refused before any work"] if offered else
             ["no cell of this suite gives a baseline an observation without normals (every baseline cell has "
              "oracle or estimated normals), so the refusal is not tested here"])
    if lv_only:
        parts.append(f"{len(uncovered)}/{len(lv_only)} LV-only cells leave the RV uncovered (no RV metrics)")
    verdict = "agrees" if len(refused) == len(offered) and len(uncovered) == len(lv_only) else "disagrees"
    return Finding("baselines", claim, verdict, "; ".join(parts) + ".")


BASELINES = register(Experiment(
    name="baselines",
    description="Fig. 4: SPSR and BSSD (oracle/estimated normals) against the DeepSDF samplers",
    metrics=("calibration", "calibration_truth", "localisation", "calibration_distance", "geometry", "spsr_nodes", "cost", "volumes"),
    metric_options={**SCORING, "calibration_distance": CAL},
    show=Presentation(
        "Baselines (the paper's Fig. 4)",
        ("ece_truth", "crps_truth_mm", "ece", "ece_dist", "crps_mm", "crps_dist_mm", "sharpness90_mm", "cd_mm", "hd_mm",
         "ece_on_spsr_nodes", "runtime_s"),
        "ece_truth",
        (CALIBRATION_NOTE, GEOMETRY_NOTE, REFERENCE_NOTE,
         "SPSR and BSSD need oriented normals (oracle or estimated with open3d); neither implicit is a "
         "distance: ece/crps score the raw implicit and its std (as the paper does), ece_dist/crps_dist divide "
         "mean and std by |grad mean| to express them in mm (the methods `spsr-dist`/`bssd-dist` do the same). "
         "ece_on_spsr_nodes: each method's predictive on the nodes of SPSR's mean mesh (a 32^3 SPSR fit of the "
         "same observation), as the paper compares."),
        "Uncertainty-aware surface reconstruction without a shape prior, on the same observations.",
        figures=(ac_boxplots_by_condition,),
        findings=(baselines_finding,),
        surface_maps="normals=oracle",
        compare_to="laplace", extras=(volume_extras("baselines"),)),
))
