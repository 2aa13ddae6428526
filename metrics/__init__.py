"""Metrics: pure functions of Shape, Observation and Reconstruction (never of a method).

`geometry` (Chamfer, Hausdorff, HD95, |SDF| at nodes), `calibration` (AC, ECE, CRPS, sharpness),
`localisation` (sparsification AUSE, Spearman of std and |error|) and `sampling` (bulk ESS, R-hat, ESS per cost; plus `cost`) each register their metric function
when imported (the harness's discovery imports them); the math is importable from the same
modules. `convergence` holds the MCMC gate's thresholds and verdict and `reference` the accuracy
of a posterior against reference draws and their cache. Definitions: docs/metrics.md.
"""
