"""The screened-Poisson reference (pymeshlab): accurate on a dense sphere, deterministic, per surface."""

import numpy as np
import pytest

pytest.importorskip("pymeshlab")

from shapeuq.core.types import Observation  # noqa: E402
from shapeuq.methods.baselines.reference import reference_meshes, screened_poisson  # noqa: E402


def test_dense_sphere_is_recovered_and_deterministic(sphere_cloud):
    pts, nrm = sphere_cloud(3000, radius=30.0)
    v, f = screened_poisson(pts, nrm)
    assert len(f) > 1000
    assert np.abs(np.linalg.norm(v, axis=1) - 30.0).mean() < 0.1
    v2, f2 = screened_poisson(pts, nrm)
    np.testing.assert_array_equal(v, v2)
    np.testing.assert_array_equal(f, f2)


def test_reference_meshes_per_observed_surface(sphere_obs):
    meshes = reference_meshes(sphere_obs)
    assert sorted(meshes) == [0, 1]
    for s, radius in ((0, 20.0), (1, 30.0)):
        assert np.median(np.abs(np.linalg.norm(meshes[s][0], axis=1) - radius)) < 1.0
    bare = Observation(points=sphere_obs.points, surface=sphere_obs.surface, sdf=sphere_obs.sdf)
    with pytest.raises(ValueError, match="normals"):
        reference_meshes(bare)
