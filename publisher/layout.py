"""How each experiment's table is laid out: what its registered `Presentation` declares, or a
generic layout over the columns it has, and the notes on the standard metrics.

Presentation only: the CSV files keep every column. An experiment that declares no title shows all
its columns except the 20 per-level coverages and is ranked by its first column.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from shapeuq.core.registry import EXPERIMENTS
from shapeuq.runners.discovery import discover_experiments

CI_NOTE = ("Cells: mean of the heart means [95% hierarchical bootstrap interval: hearts, then their repetitions]; "
           "n = cells with status ok.")
GEOMETRY_NOTE = ("CD: Chamfer distance, unsquared and symmetric (mean of the two directed mean "
                 "point-to-surface distances, 30,000 area-uniform points per mesh); HD: Hausdorff distance "
                 "(max of the two directed maxima); HD95: the same with 95th percentiles; all in mm, "
                 "averaged over the surfaces a method covers.")
CALIBRATION_NOTE = ("AC/ECE: the paper's eq. (12)-(13) over 20 levels q = 0.05..1.00, on the nodes of each "
                    "method's own mean/MAP mesh; CRPS in mm (fair sample estimator, Gaussian closed form); "
                    "sharpness90: mean width of the central 90% interval. A point estimate (MAP) has zero "
                    "spread, so its ECE is large by construction: it scores geometry, not calibration. "
                    "ece_truth, crps_truth, sharpness90_truth and ece_band score the same on points that do not "
                    "depend on the method (area-uniform points of the true surfaces; the 2 mm band around "
                    "them), so every row of a cell is judged on the same points; where shown, the rank uses them.")


@dataclass(frozen=True)
class Layout:
    title: str
    columns: tuple[str, ...]
    rank_by: str  # "" ranks nothing
    notes: tuple[str, ...] = field(default_factory=tuple)
    summary: str = ""


def presentation(experiment: str):
    """The registered experiment's `Presentation` (the built-in experiments are discovered here; a
    plugin's are registered by its module, which the CLI imports with --plugin), or None if it is unknown."""
    discover_experiments()
    return EXPERIMENTS.get(experiment).show if experiment in EXPERIMENTS.names() else None


def layout_for(experiment: str, columns: list[str]) -> Layout:
    """The layout the experiment declares (its `Presentation`), or a generic one over the columns it has."""
    show = presentation(experiment)
    if show is not None and show.title:
        rank_by = "" if show.rank_by is None else show.rank_by or (show.columns[0] if show.columns else "runtime_s")
        return Layout(show.title, show.columns, rank_by, show.notes, show.summary)
    shown = tuple(c for c in columns if not c.startswith("ac_q"))
    return Layout(experiment, shown, shown[0] if shown else "runtime_s", (CALIBRATION_NOTE, GEOMETRY_NOTE))
