"""Metrics: pure functions of Shape, Observation and Reconstruction (never of a method).

Importing this package registers the metric functions `geometry`, `calibration`, `sampling`
and `cost`; the math behind them is importable from the submodules. Definitions: docs/metrics.md.
"""

from shapeuq.metrics import calibration, geometry, sampling  # noqa: F401  (registers the metrics)
