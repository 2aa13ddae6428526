"""What an experiment is: its cells' metric functions with their options, and how it is shown.

An `Experiment` is a name, a description, the metric functions it runs (`metrics=()` means every
built-in metric function, those of `shapeuq.metrics`, resolved when a suite is planned, so that a
plugin's metrics join only the experiments that name them) and its `Presentation` (the table, its
figures and findings checks, all as direct references). The helpers below are what the built-in
experiments share: the mesh settings of their metrics and the row filters of their findings.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from shapeuq.core.registry import EXPERIMENTS, METRIC_FUNCTIONS
from shapeuq.core.status import Status


@dataclass(frozen=True)
class Presentation:
    """How the leaderboard shows an experiment; every part optional.

    title, columns (the headline table's), rank_by (default: the first column; None ranks nothing),
        notes, summary: the table.
    figures: fn(ok_rows, out_dir, experiment, load_array) -> Path | list[Path] | None, each drawn
        beside the reliability diagrams that every experiment gets.
    findings: fn(rows) -> publisher.findings.Finding, a claim checked on the published rows.
    extras: fn(rows, tables, fig_dir, store) -> list[Path], e.g. tables pooled across cells (`store`:
        the open results store, for arrays such as posterior draws).
    surface_maps: draw each method's refitted mean surfaces coloured by std and |error|
        (`shapeuq publish`) for the first condition whose scenario label contains this text
        ("" = the first condition); None draws none.
    compare_to: the method label every other row is compared with, paired on the same cells (the
        mean difference of the ranked column, its interval and a Holm-corrected paired test); "" none.
    """

    title: str = ""
    columns: tuple[str, ...] = ()
    rank_by: str | None = ""
    notes: tuple[str, ...] = ()
    summary: str = ""
    figures: tuple[Callable, ...] = ()
    findings: tuple[Callable, ...] = ()
    extras: tuple[Callable, ...] = ()
    surface_maps: str | None = None
    compare_to: str = ""

    def __post_init__(self) -> None:
        for part in ("figures", "findings", "extras"):
            bad = [ref for ref in getattr(self, part) if not callable(ref)]
            if bad:
                raise TypeError(f"Presentation.{part} holds {bad[0]!r}, which is not callable; "
                                "give the function itself (import it in the experiment's module)")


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


# Mesh-based metrics run at MESH_RESOLUTION (the paper: 128^3) and score at most CALIBRATION_POINTS
# mesh nodes per surface, so that a cell's scoring stays a few seconds on one core.
MESH_RESOLUTION = 64
CALIBRATION_POINTS = 500
MESH = {"resolution": MESH_RESOLUTION}
CAL = {"resolution": MESH_RESOLUTION, "max_points": CALIBRATION_POINTS}
# the headline calibration: points of the true surfaces and their band, the same for every method
TRUTH_POINTS = {"max_points": CALIBRATION_POINTS}
# how the experiments on the latent posterior score calibration, localisation and geometry
SCORING = {"calibration_truth": TRUTH_POINTS, "geometry": MESH, "calibration": CAL, "localisation": CAL}
REFERENCE_NOTE = ("Rows marked (reference) know the ground truth: `oracle` is calibrated by construction, "
                  "`overconfident` has the same mean and a std divided by 4, `error-oracle`'s std is its own "
                  "true error (AUSE 0, Spearman 1 by construction, yet not calibrated).")
# the paper's samplers, the DeepSDF methods and the baselines, as the findings group them
SAMPLERS = ("laplace", "hmc-pyro", "nuts-pyro", "hmc-numpyro", "nuts-numpyro")
DEEPSDF = (*SAMPLERS, "nuts-numpyro-warm", "deepsdf-map")


def ok_rows(rows: list[dict], experiment: str) -> list[dict]:
    """The experiment's ok rows of non-reference methods (what the findings judge)."""
    return [r for r in rows if r["experiment"] == experiment and r["status"] == Status.OK and not r["reference"]]


def trend(xs, ys) -> tuple[float, float]:
    """Spearman's rho and its p-value."""
    from scipy.stats import spearmanr

    rho, p = spearmanr(xs, ys)
    return float(rho), float(p)


def label_means(rows: list[dict], experiment: str, keep) -> dict[str, dict[str, float]]:
    """method label -> column -> mean over the experiment's ok rows that `keep(row)` accepts, for the
    localisation columns the findings compare."""
    acc = defaultdict(lambda: defaultdict(list))
    for r in ok_rows(rows, experiment):
        if keep(r):
            for col in ("ece", "spearman_std_err", "ause", "ause_const", "mean_std_mm", "crps_mm"):
                if r["metrics"].get(col) is not None:
                    acc[r["method_label"]][col].append(r["metrics"][col])
    return {label: {c: float(np.mean(v)) for c, v in cols.items()} for label, cols in acc.items()}


def healthy(shape_id: str) -> bool:
    """A healthy cohort heart (`datasets.cohort.kind_of`); ids of other datasets count as not healthy."""
    from shapeuq.datasets.cohort import kind_of

    try:
        return kind_of(shape_id) == "healthy"
    except ValueError:
        return False
