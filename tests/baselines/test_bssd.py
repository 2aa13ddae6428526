"""BSSD: the sphere's level set, the gradient-norm range, variance growth and a dense direct solve."""

import numpy as np
import pytest
import trimesh

from shapeuq.core.types import Context, Observation, ObservationError
from shapeuq.methods.baselines.bssd import (
    BSSD, BSSDDistance, bssd, bssd_dense, prior_eigenvalues, prior_variance,
)
from shapeuq.methods.baselines.grid import Grid, fit_grid, interpolate
from shapeuq.methods.baselines.spsr import _gradient_matrix

HYPER = dict(point_sigma=0.5, normal_sigma=0.1, tangent_sigma=0.3)


def _obs(pts, nrm, surface=0):
    return Observation(points=pts, surface=np.full(len(pts), surface), sdf=np.zeros(len(pts)),
                       normals=nrm, normals_source="oracle")


def test_woodbury_path_matches_dense_direct_solve(sphere_cloud):
    pts, nrm = sphere_cloud(40, radius=10.0)
    grid = fit_grid(pts, 9, 0.2)
    kw = dict(HYPER, smoothness=0.05, prior_std=20.0)
    fast = bssd(pts, nrm, grid, **kw)
    dense = bssd_dense(pts, nrm, grid, **kw)
    np.testing.assert_allclose(fast.mean, dense.mean, atol=1e-9 * np.abs(dense.mean).max())
    np.testing.assert_allclose(fast.var, dense.var, rtol=1e-7)


def test_prior_variance_is_the_diagonal_of_the_inverse_prior():
    grid = Grid(corner=(0.0,) * 3, h=0.7, shape=(5, 6, 7))
    g, _ = _gradient_matrix(grid)
    lap = (g.T @ g).toarray()
    q = 0.3 * grid.h ** 3 * lap @ lap + np.eye(grid.size) / (4.0 * grid.size)
    eig = prior_eigenvalues(grid, 0.3, 2.0)
    np.testing.assert_allclose(prior_variance(grid, eig).reshape(-1), np.diag(np.linalg.inv(q)), rtol=1e-10)


@pytest.fixture(scope="module")
def sphere_fit():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=30.0)
    pts, face = trimesh.sample.sample_surface(mesh, 300, seed=1)
    rec = BSSD(BSSD.make_params({"grid": 24})).run(_obs(np.asarray(pts), mesh.face_normals[face]), Context())
    return mesh, rec


def test_sphere_level_set_within_a_fraction_of_a_cell(sphere_fit):
    mesh, rec = sphere_fit
    fld = rec.fields[0]
    truth = np.asarray(trimesh.sample.sample_surface(mesh, 2000, seed=3)[0])
    assert np.mean(np.abs(interpolate(fld.grid, fld.mean, truth))) < 0.05 * fld.grid.h
    v, _ = rec.mesh(0)
    assert np.mean(np.abs(np.linalg.norm(v, axis=1) - 30.0)) < 0.1 * fld.grid.h
    inside = rec.predictive(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 40.0]]), 0).mean
    assert inside[0] < 0 < inside[1]


def test_default_gradient_norm_in_recommended_range(sphere_fit):
    _, rec = sphere_fit
    assert 0.9 <= rec.diagnostics["grad_norm_lv_endo"] <= 0.98


def test_more_noise_gives_more_variance(sphere_cloud):
    pts, nrm = sphere_cloud(100, radius=20.0)
    grid = fit_grid(pts, 14, 0.2)
    lo = bssd(pts, nrm, grid, smoothness=1.0, prior_std=40.0, **HYPER)
    hi = bssd(pts, nrm, grid, smoothness=1.0, prior_std=40.0,
              **{k: 3 * v for k, v in HYPER.items()})
    assert np.all(hi.var >= lo.var - 1e-12)
    assert np.mean(interpolate(grid, hi.var, pts)) > 2 * np.mean(interpolate(grid, lo.var, pts))
    # the posterior is tightest at the data: node variance rises away from the sphere
    d = np.abs(np.linalg.norm(grid.nodes(), axis=1) - 20.0)
    assert np.corrcoef(d, lo.var.reshape(-1))[0, 1] > 0.3


def test_covers_observed_surfaces_refuses_missing_normals(sphere_obs):
    rec = BSSDDistance(BSSDDistance.make_params({"grid": 12})).run(sphere_obs, Context())
    assert rec.covers == (0, 1) and rec.units == "distance"
    with pytest.raises(ObservationError, match="does not cover"):
        rec.mesh("rv_epi")
    bare = Observation(points=sphere_obs.points, surface=sphere_obs.surface, sdf=sphere_obs.sdf)
    with pytest.raises(ObservationError, match="normals"):
        BSSD().run(bare, Context())
    with pytest.raises(ValueError, match="smoothness"):
        BSSD.make_params({"smoothness": 0.0})


def test_deterministic(sphere_obs):
    params = BSSD.make_params({"grid": 10})
    q = np.random.default_rng(0).uniform(-25, 25, (10, 3))
    a = BSSD(params).run(sphere_obs, Context()).predictive(q, 0)
    b = BSSD(params).run(sphere_obs, Context()).predictive(q, 0)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.std, b.std)


def test_sphere_grid64_one_component_and_positive_far_field(sphere_cloud):
    """200 points on a 30 mm sphere at grid 64: one closed component, f > 0 on the whole box."""
    from shapeuq.methods.baselines.grid import GridReconstruction, SurfaceField

    pts, nrm = sphere_cloud(200, radius=30.0)
    prm = BSSD.Params()
    extent = float(np.ptp(pts, axis=0).max())
    grid = fit_grid(pts, 64, prm.margin)
    fld = bssd(pts, nrm, grid, **HYPER, smoothness=prm.smoothness / extent,
               prior_std=prm.prior_scale * extent, variance=False)
    m = fld.mean
    for face in (m[0], m[-1], m[:, 0], m[:, -1], m[:, :, 0], m[:, :, -1]):
        assert face.min() > 5.0  # mm: the far field stays outside
    rec = GridReconstruction({0: SurfaceField(grid, m, np.ones(grid.shape), points=pts)})
    v, f = rec.mesh(0)
    assert len(trimesh.Trimesh(v, f, process=False).split(only_watertight=False)) == 1
    err = np.abs(np.linalg.norm(v, axis=1) - 30.0)
    # the largest errors sit in the widest gap of the sample (11 mm from any point)
    assert np.mean(err < 0.5) > 0.99 and err.max() < 1.0 and err.mean() < 0.1


def test_far_field_is_the_distance_to_the_points_box():
    from shapeuq.methods.baselines.bssd import far_field

    grid = Grid(corner=(-3.0,) * 3, h=1.0, shape=(7,) * 3)
    pts = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    m = far_field(grid, pts)
    assert m[3, 3, 3] == 0.0 and m[4, 4, 4] == 0.0
    assert m[6, 3, 3] == pytest.approx(2.0) and m[0, 0, 0] == pytest.approx(np.sqrt(12.0))
