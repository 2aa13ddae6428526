"""Shared fixtures of the baseline tests: oriented point clouds on spheres."""

import numpy as np
import pytest
import trimesh

from shapeuq.core.types import Observation


def sphere_cloud(n: int, radius: float = 30.0, seed: int = 1, centre=(0.0, 0.0, 0.0)):
    """n area-uniform points on an icosphere with their exact outward face normals (mm)."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts) + np.asarray(centre), np.asarray(mesh.face_normals[face])


@pytest.fixture(name="sphere_cloud")
def sphere_cloud_fixture():
    """The `sphere_cloud(n, radius, seed, centre)` helper."""
    return sphere_cloud


@pytest.fixture
def sphere_obs():
    """Two spheres as surfaces 0 and 1 (lv_endo, lv_epi), oracle normals; surfaces 2, 3 unobserved."""
    p0, n0 = sphere_cloud(150, radius=20.0)
    p1, n1 = sphere_cloud(150, radius=30.0, seed=2)
    pts = np.concatenate([p0, p1])
    return Observation(points=pts, surface=np.repeat([0, 1], 150), sdf=np.zeros(len(pts)),
                       normals=np.concatenate([n0, n1]), normals_source="oracle")
