"""Test-only methods whose meshes come out empty, for the `unscored` status and per-surface geometry.

A toy experiment scored by the built-in `geometry` metric alone, on the toy dataset of
`shapeuq_testplugin`; methods whose lv_endo mesh, or every mesh, is empty, and one that refuses
every observation in its check. Imported by name (`--plugin shapeuq_meshplugin`).
"""

from __future__ import annotations

import numpy as np
import shapeuq_testplugin  # noqa: F401 - registers the toy dataset and scenario
from shapeuq_testplugin import OCTA_F, OCTA_V, ToyMean

from shapeuq.core.registry import method
from shapeuq.core.types import ObservationError, Predictive, Reconstruction
from shapeuq.experiments.base import Experiment, Presentation, register

register(Experiment("toy-geometry", "harness tests: geometry of toy meshes", metrics=("geometry",),
                    metric_options={"geometry": {"n_points": 300}},
                    show=Presentation("Toy geometry", ("cd_mm", "surfaces_unmeshed"), "cd_mm")))


class OctaRecon(Reconstruction):
    """Octahedra of the shape's radius on lv_endo and lv_epi; the surfaces in `empty` mesh to nothing."""

    def __init__(self, radius: float, empty: tuple[int, ...]):
        super().__init__(covers=(0, 1))
        self.radius, self.empty = radius, empty

    def _predictive(self, points, surface):
        return Predictive(mean=np.zeros(len(points)), std=np.ones(len(points)))

    def _mesh(self, surface, resolution):
        if surface in self.empty:
            return np.zeros((0, 3)), np.zeros((0, 3), int)
        return OCTA_V * self.radius * (1.0, 1.2)[surface], OCTA_F


@method("toy-lv-endo-unmeshed")
class ToyLvEndoUnmeshed(ToyMean):
    """The true octahedra, except that the lv_endo mesh is empty."""

    needs = frozenset({"truth"})

    def fit(self, observation, context):
        return OctaRecon(float(context.truth.params["radius"]), empty=(0,))


@method("toy-unmeshed")
class ToyUnmeshed(ToyLvEndoUnmeshed):
    """Every mesh is empty: the cell is fitted but cannot be scored."""

    def fit(self, observation, context):
        return OctaRecon(float(context.truth.params["radius"]), empty=(0, 1))


@method("toy-refuses")
class ToyRefuses(ToyMean):
    """Refuses every observation in its check (a deterministic skip)."""

    def check(self, observation, context):
        raise ObservationError("toy-refuses takes no observation")
