"""Experiments: which metric functions (with which options) score the cells of a suite table.

An experiment is a name, a description and the metric functions it runs. `metrics=()` means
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
class Experiment:
    """A named set of metric functions; `metric_options[fn]` are keyword options for `fn`."""

    name: str
    description: str
    metrics: tuple[str, ...] = ()
    metric_options: dict[str, dict[str, Any]] = field(default_factory=dict)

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
    from shapeuq.methods.baselines.spsr import SPSR

    if observation.normals is None:
        raise ObservationError("SPSR's nodes need oriented normals; this observation has none")
    ref = SPSR(SPSR.make_params({"grid": grid})).fit(observation, Context(seed=seed))
    surfaces = sorted(set(ref.covers) & set(reconstruction.covers))
    if not surfaces:
        raise ObservationError("the method and SPSR cover no common surface")
    rng = np.random.default_rng(seed)
    preds, truths = [], []
    for s in surfaces:
        nodes = ref.mesh(s)[0]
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
))
SAMPLERS = register(Experiment(
    name="samplers",
    description="Fig. 2: Laplace, HMC and NUTS on Pyro and NumPyro; AC over 20 levels, ECE, CRPS, sharpness",
    metrics=("calibration", "localisation", "geometry", "sampling", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL},
))
COST = register(Experiment(
    name="cost",
    description="Table I: one chain, 50 warm-up, 50/100/500 samples; mean ESS, runtime, function evaluations",
    metrics=("sampling", "cost"),
))
MULTICHAMBER = register(Experiment(
    name="multichamber",
    description="Fig. 3: 200 LV points only; CD/HD of the inferred RV, RV certainty map against the true RV",
    metrics=("geometry", "rv_certainty", "cost"),
    metric_options={"geometry": _MESH},
))
BASELINES = register(Experiment(
    name="baselines",
    description="Fig. 4: SPSR and BSSD (oracle/estimated normals) against the DeepSDF samplers",
    metrics=("calibration", "localisation", "calibration_distance", "geometry", "spsr_nodes", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL, "calibration_distance": _CAL},
))
NOISE = register(Experiment(
    name="noise",
    description="Fig. 5: 100 LV points with injected noise; zeta^2 fixed or sampled jointly (prior U(0, 10))",
    metrics=("calibration", "localisation", "geometry", "noise", "sampling", "cost"),
    metric_options={"geometry": _MESH, "calibration": _CAL, "localisation": _CAL},
))
WELLSPECIFIED = register(Experiment(
    name="wellspecified",
    description=("control: observations from the atlas itself (z* from the data prior, s_k = S(x_k, z*) + "
                 "N(0, zeta^2), truth S(., z*)); what remains miscalibrated is inference error, not misfit"),
    metrics=("calibration", "near_surface", "control", "localisation", "sampling", "cost"),
    metric_options={"calibration": _CAL, "localisation": _CAL, "control": _CAL},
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
))
