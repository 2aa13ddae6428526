"""`reconstruction`: every built-in metric on every method (accuracy, calibration, cost)."""

from __future__ import annotations

from shapeuq.experiments.base import Experiment, register

RECONSTRUCTION = register(Experiment(
    name="reconstruction",
    description="every registered metric on every method: accuracy, calibration, cost",
))
