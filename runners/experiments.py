"""Experiments: which metric functions (with which options) score the cells of a suite table.

An experiment is a name, a description and the metric functions it runs. `metrics=()` means
every built-in metric function (those of `shapeuq.*` modules; resolved when a suite is planned),
so that a plugin's metrics join only the experiments that name them. The experiments issue registers the paper's experiments here.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from shapeuq.core.registry import EXPERIMENTS, METRIC_FUNCTIONS


@dataclass(frozen=True)
class Experiment:
    """A named set of metric functions; `metric_options[fn]` are keyword options for `fn`."""

    name: str
    description: str
    metrics: tuple[str, ...] = ()
    metric_options: dict[str, dict[str, Any]] = field(default_factory=dict)

    def metric_names(self) -> tuple[str, ...]:
        """The metric functions to run: the listed ones, or all built-in ones if none are listed."""
        names = self.metrics or tuple(n for n in METRIC_FUNCTIONS.names()
                                      if getattr(METRIC_FUNCTIONS.get(n), "__module__", "").startswith("shapeuq."))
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
