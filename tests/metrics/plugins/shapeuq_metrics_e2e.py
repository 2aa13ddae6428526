"""Test-only plugin for the metrics end-to-end test: a surface-point scenario and an experiment.

The experiment scores the reference rows with geometry, calibration (on mesh nodes) and cost,
at sizes that keep the test to seconds.
"""

from __future__ import annotations

import numpy as np

from shapeuq.core.registry import scenario
from shapeuq.core.types import Observation
from shapeuq.metrics.geometry import sample_surface
from shapeuq.experiments.base import Experiment, register


@scenario("metrics-e2e-surface")
def surface_points(shape, rng, n: int = 20):
    """n exact points on each of the four surfaces (the references ignore the observation)."""
    pts = [sample_surface(*shape.mesh(s), n, rng) for s in range(4)]
    return Observation(points=np.concatenate(pts), surface=np.repeat(np.arange(4), n),
                       sdf=np.zeros(4 * n), shape_id=shape.id, scenario="metrics-e2e-surface", params={"n": n})


register(Experiment(
    name="metrics-e2e",
    description="reference rows through the harness: geometry, calibration on mesh nodes, cost",
    metrics=("geometry", "calibration", "cost"),
    metric_options={"geometry": {"n_points": 2000}, "calibration": {"points": "mesh_nodes", "max_points": 1500}},
))
