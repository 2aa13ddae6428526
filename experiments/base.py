"""Experiments: which metric functions (with which options) score the cells of a suite table.

An experiment is a name, a description, the metric functions it runs and its `Presentation` (table
layout, figures, findings checks: the leaderboard needs no experiment names). `metrics=()` means
every built-in metric function (those of `shapeuq.*` modules; resolved when a suite is planned),
so that a plugin's metrics join only the experiments that name them. The paper's experiments
(Figures 1-5, Table I) and the controls beyond it are registered here, each with the metrics it needs.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapeuq.core.registry import EXPERIMENTS, METRIC_FUNCTIONS, MetricSpec, metric
from shapeuq.core.types import ObservationError


@dataclass(frozen=True)
class Presentation:
    """How the leaderboard shows an experiment; every part optional.

    title, columns (the headline table's), rank_by, notes, summary: the table.
    figures: fn(ok_rows, out_dir, experiment, load_array) -> Path | list[Path] | None, each drawn
        beside the reliability diagrams that every experiment gets.
    findings: fn(rows) -> leaderboard.findings.Finding, a claim checked on the published rows.
    extras: fn(rows, tables, fig_dir) -> list[Path], e.g. tables pooled across cells.
    A reference may be a "module:function" string (imported only when publishing, so that the
    built-in experiments name leaderboard functions without importing the leaderboard).
    """

    title: str = ""
    columns: tuple[str, ...] = ()
    rank_by: str = ""
    notes: tuple[str, ...] = ()
    summary: str = ""
    figures: tuple[Any, ...] = ()
    findings: tuple[Any, ...] = ()
    extras: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Experiment:
    """A named set of metric functions (`metric_options[fn]`: keyword options for `fn`) and how the
    leaderboard shows its results (`show`)."""

    name: str
    description: str
    metrics: tuple[str, ...] = ()
    metric_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    show: Presentation = field(default_factory=Presentation)

    def metric_names(self) -> tuple[str, ...]:
        """The metric functions to run: the listed ones, or every one of `shapeuq.metrics` if none are listed."""
        names = self.metrics or tuple(n for n in METRIC_FUNCTIONS.names()
                                      if getattr(METRIC_FUNCTIONS.get(n), "__module__", "").startswith("shapeuq.metrics."))
        for name in names:
            METRIC_FUNCTIONS.get(name)  # unknown names raise a RegistryError listing the known ones
        unknown = sorted(set(self.metric_options) - set(names))
        if unknown:
            raise ValueError(
                f"experiment {self.name!r} has options for metric function(s) {', '.join(unknown)} "
                f"that it does not run; it runs {', '.join(names) or '(none)'}"
            )
        return names


def register(exp: Experiment) -> Experiment:
    """Register an experiment under its name (duplicate names are an error naming both places)."""
    caller = sys._getframe(1)
    return EXPERIMENTS.add(exp.name, exp, where=f"{caller.f_code.co_filename}:{caller.f_lineno}")


RECONSTRUCTION = register(Experiment(
    name="reconstruction",
    description="every registered metric on every method: accuracy, calibration, cost",
))


# --- the paper's experiments (Figures 1-5, Table I) -------------------------------------------
# Mesh-based metrics run at MESH_RESOLUTION (the paper: 128^3) and score at most CALIBRATION_POINTS
# mesh nodes per surface, so that a cell's scoring stays a few seconds on one core.
MESH_RESOLUTION = 64
CALIBRATION_POINTS = 500
GEOMETRY_NOTE = ("CD: Chamfer distance, unsquared and symmetric (mean of the two directed mean "
                 "point-to-surface distances, 30,000 area-uniform points per mesh); HD: Hausdorff distance "
                 "(max of the two directed maxima); HD95: the same with 95th percentiles; all in mm, "
                 "averaged over the surfaces a method covers.")
CALIBRATION_NOTE = ("AC/ECE: the paper's eq. (12)-(13) over 20 levels q = 0.05..1.00, on the nodes of each "
                    "method's own mean/MAP mesh; CRPS in mm (fair sample estimator, Gaussian closed form); "
                    "sharpness90: mean width of the central 90% interval. A point estimate (MAP) has zero "
                    "spread, so its ECE is large by construction: it scores geometry, not calibration.")
REFERENCE_NOTE = ("Rows marked (reference) know the ground truth: `oracle` is calibrated by construction, "
                  "`overconfident` has the same mean and a std divided by 4, `error-oracle`'s std is its own "
                  "true error (AUSE 0, Spearman 1 by construction, yet not calibrated).")
_MESH = {"resolution": MESH_RESOLUTION}
_CAL = {"resolution": MESH_RESOLUTION, "max_points": CALIBRATION_POINTS}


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


SPARSITY = register(Experiment(
    name="sparsity",
    description="Fig. 1: NUTS from 20 l LV points in the lower l/5 of the y-range; error and std at MMSE nodes",
    metrics=("geometry", "calibration", "localisation", "node_errors", "sampling", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL, "node_errors": _MESH},
    show=Presentation(
        "Sparsity (the paper's Fig. 1)",
        ("abs_sdf_nodes_mm", "node_abs_sdf_median_mm", "node_std_median_mm", "mean_std_mm", "cd_mm", "ece",
         "crps_mm", "runtime_s"),
        "abs_sdf_nodes_mm", (GEOMETRY_NOTE, CALIBRATION_NOTE),
        "NUTS from 20 l LV points in the lower l/5 of the y-range (l = 1..5); MMSE mesh nodes.",
        figures=("shapeuq.leaderboard.figures:error_std_boxplots",),
        findings=("shapeuq.leaderboard.findings:sparsity",)),
))
SAMPLERS = register(Experiment(
    name="samplers",
    description="Fig. 2: Laplace, HMC and NUTS on Pyro and NumPyro; AC over 20 levels, ECE, CRPS, sharpness",
    metrics=("calibration", "localisation", "geometry", "sampling", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL},
    show=Presentation(
        "Samplers (the paper's Fig. 2)",
        ("ece", "crps_mm", "sharpness90_mm", "mean_std_mm", "rhat_max", "ess_bulk_mean", "cd_mm", "runtime_s"),
        "ece", (CALIBRATION_NOTE, GEOMETRY_NOTE, REFERENCE_NOTE),
        "Laplace (multimodal), HMC and NUTS on Pyro and NumPyro, on the same observations.",
        figures=("shapeuq.leaderboard.figures:ac_boxplots_by_condition",),
        findings=("shapeuq.leaderboard.findings:samplers", "shapeuq.leaderboard.findings:localisation")),
))
COST = register(Experiment(
    name="cost",
    description="Table I: one chain, 50 warm-up, 50/100/500 samples; mean ESS, runtime, function evaluations",
    metrics=("sampling", "cost"),
    show=Presentation(
        "Cost (the paper's Table I)",
        ("ess_bulk_mean", "runtime_s", "grad_evals", "ess_per_s", "ess_per_grad", "warmup_s", "sampling_s",
         "peak_rss_mb"),
        "ess_per_s",
        ("One chain, 50 warm-up steps, 50/100/500 samples; one CPU thread per cell (the paper used a GPU). "
         "ESS: ArviZ bulk ESS (rank-normalised), mean over the latent dimensions.",),
        "Effective sample size, wall time and gradient evaluations per sampler and engine.",
        figures=("shapeuq.leaderboard.figures:ess_and_cost",)),
))
MULTICHAMBER = register(Experiment(
    name="multichamber",
    description="Fig. 3: 200 LV points only; CD/HD of the inferred RV, RV certainty map against the true RV",
    metrics=("geometry", "rv_certainty", "cost"),
    metric_options={"geometry": _MESH},
    show=Presentation(
        "Multichamber (the paper's Fig. 3)",
        ("cd_rv_endo_mm", "hd_rv_endo_mm", "cd_rv_epi_mm", "hd_rv_epi_mm", "rv_cert_precision",
         "rv_cert_recall", "rv_cert_f1", "cd_lv_endo_mm", "runtime_s"),
        "cd_rv_endo_mm",
        (GEOMETRY_NOTE, "RV certainty: on a grid of spacing h around the true RV, voxels where |SDF_RV| < h in "
                        "at least half of the posterior samples; precision = their fraction within 2h of the "
                        "true RV endocardium, recall = the fraction of true-surface voxels placed within 2h."),
        "200 LV points only: how well is the unobserved RV inferred?",
        figures=("shapeuq.leaderboard.figures:rv_certainty",)),
))
BASELINES = register(Experiment(
    name="baselines",
    description="Fig. 4: SPSR and BSSD (oracle/estimated normals) against the DeepSDF samplers",
    metrics=("calibration", "localisation", "calibration_distance", "geometry", "spsr_nodes", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL, "calibration_distance": _CAL},
    show=Presentation(
        "Baselines (the paper's Fig. 4)",
        ("ece", "ece_dist", "crps_mm", "crps_dist_mm", "sharpness90_mm", "cd_mm", "hd_mm", "ece_on_spsr_nodes", "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, GEOMETRY_NOTE, REFERENCE_NOTE,
         "SPSR and BSSD need oriented normals (oracle or estimated with open3d); neither implicit is a "
         "distance: ece/crps score the raw implicit and its std (as the paper does), ece_dist/crps_dist divide "
         "mean and std by |grad mean| to express them in mm (the methods `spsr-dist`/`bssd-dist` do the same). "
         "ece_on_spsr_nodes: each method's predictive on the nodes of SPSR's mean mesh (a 32^3 SPSR fit of the "
         "same observation), as the paper compares."),
        "Uncertainty-aware surface reconstruction without a shape prior, on the same observations.",
        figures=("shapeuq.leaderboard.figures:ac_boxplots_by_condition",),
        findings=("shapeuq.leaderboard.findings:baselines",)),
))
NOISE = register(Experiment(
    name="noise",
    description="Fig. 5: 100 LV points with injected noise; zeta^2 fixed or sampled jointly (prior U(0, 10))",
    metrics=("calibration", "localisation", "geometry", "noise", "sampling", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL},
    show=Presentation(
        "Noise (the paper's Fig. 5)",
        ("zeta2_mean", "ece", "crps_mm", "mean_std_mm", "cd_mm", "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, "zeta2_mean: posterior mean of the noise variance zeta^2 (prior U(0, 10) mm^2) when it "
                           "is sampled jointly with the latent code."),
        "100 LV points with injected noise sigma_in along the normal; zeta^2 fixed or inferred.",
        figures=("shapeuq.leaderboard.figures:ac_boxplots_by_condition", "shapeuq.leaderboard.figures:zeta2_scatter"),
        findings=("shapeuq.leaderboard.findings:noise",)),
))
WELLSPECIFIED = register(Experiment(
    name="wellspecified",
    description=("control: observations from the atlas itself (z* from the data prior, s_k = S(x_k, z*) + "
                 "N(0, zeta^2), truth S(., z*)); what remains miscalibrated is inference error, not misfit"),
    metrics=("calibration", "near_surface", "control", "localisation", "sampling", "cost"),
    metric_options={"calibration": _CAL, "localisation": _CAL, "control": _CAL},
    show=Presentation(
        "Well-specified control: data from the atlas itself",
        ("ece", "ece_floor", "ece_near", "crps_mm", "mean_std_mm", "spearman_std_err", "rhat_max", "ess_bulk_mean",
         "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, "Truth S(., z*) with z* drawn from the atlas's data prior; observations "
                           "s_k = S(x_k, z*) + N(0, 4 mm^2) at 100 points on its four surfaces; ordinary likelihood "
                           "with the true zeta^2. ece_floor: the ECE the predictive gets against one of its own "
                           "held-out draws (what one replicate's ECE cannot go below); ece_near: at points within "
                           "2 mm of the true surfaces."),
        "Observations generated by the model the samplers assume: what stays miscalibrated is inference error.",
        findings=("shapeuq.leaderboard.findings:wellspecified",),
        extras=("shapeuq.leaderboard.control:add_to_tables",)),
))
MISFIT = register(Experiment(
    name="misfit",
    description=("fits on the cohort's val split that the misfit model is fitted from (`shapeuq fit-misfit`): "
                 "per-point residuals, std, data distance and surface"),
    metrics=("misfit_data", "calibration"),
    metric_options={"misfit_data": _CAL, "calibration": _CAL},
))
OOD = register(Experiment(
    name="ood",
    description=("out of distribution: the same observation model on healthy and pathological test hearts; "
                 "do the std and the AUSE say where the reconstruction is less reliable?"),
    metrics=("calibration", "localisation", "geometry", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL},
    show=Presentation(
        "Out of distribution: pathological hearts",
        ("ece", "mean_std_mm", "ause", "ause_const", "spearman_std_err", "crps_mm", "cd_mm", "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, GEOMETRY_NOTE, "The findings compare each method's std, CRPS and AUSE here with "
                                          "its rows on the healthy hearts (the samplers experiment's, same "
                                          "observation model, when this suite's ood experiment has no healthy hearts)."),
        "Pathological test hearts (dilated, hypertrophic, RV-dilated), 100 points on all four surfaces.",
        findings=("shapeuq.leaderboard.findings:ood",)),
))
