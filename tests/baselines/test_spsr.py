"""SPSR against the peer implementation (gpytoolbox) and its own dense exact path."""

import numpy as np
import pytest
import trimesh

from shapeuq.core.types import Context, Observation, ObservationError
from shapeuq.methods.baselines.grid import Grid
from shapeuq.methods.baselines.spsr import SPSR, SPSRDistance, exponential_sum, spsr

gpy = pytest.importorskip("gpytoolbox")


def _sphere(n, radius, seed=1):
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts), np.asarray(mesh.face_normals[face])


def _unit_cloud(n_points=250, seed=1):
    pts, nrm = _sphere(n_points, radius=0.5, seed=seed)
    return pts + np.array([0.05, -0.03, 0.02]), nrm


def _corr(a, b):
    return np.corrcoef(np.ravel(a), np.ravel(b))[0, 1]


@pytest.fixture(scope="module")
def small_case():
    pts, nrm = _unit_cloud()
    n = 11
    grid = Grid(corner=(-0.85,) * 3, h=1.7 / (n - 1), shape=(n,) * 3)
    mean_ref, var_ref, _ = gpy.stochastic_poisson_surface_reconstruction(
        pts, nrm, gs=np.array([n] * 3), h=np.full(3, grid.h), corner=np.asarray(grid.corner),
        output_variance=True, sigma_n=0.1)
    # the reference flattens with x fastest (Fortran order)
    ref = mean_ref.reshape(grid.shape, order="F"), var_ref.reshape(grid.shape, order="F")
    exact = spsr(pts, nrm, grid, sigma_n=0.1, variance="exact")
    scal = spsr(pts, nrm, grid, sigma_n=0.1, variance="scalable")
    return ref, exact, scal


def test_mean_and_variance_match_gpytoolbox(small_case):
    (mean_ref, var_ref), exact, scal = small_case
    assert _corr(exact.mean, mean_ref) > 0.999
    assert _corr(exact.var, var_ref) > 0.999
    assert _corr(scal.var, var_ref) > 0.98
    np.testing.assert_allclose(scal.mean, mean_ref, atol=1e-3 * np.abs(mean_ref).max())


def test_scalable_variance_equals_exact(small_case):
    _, exact, scal = small_case
    np.testing.assert_allclose(scal.var, exact.var, rtol=0, atol=1e-6 * exact.var.max())


def test_exact_refuses_large_grids():
    pts, nrm = _unit_cloud(50)
    with pytest.raises(ValueError, match="scalable"):
        spsr(pts, nrm, Grid((-1.0,) * 3, 0.1, (21,) * 3), variance="exact")


def test_exponential_sum_approximates_reciprocal():
    t, w = exponential_sum(0.37, 4.2e4)
    x = np.geomspace(0.37, 4.2e4, 500)
    approx = np.exp(-np.outer(x, t)) @ w
    assert np.max(np.abs(approx * x - 1)) < 1e-7


def test_implicit_negative_inside_and_mean_zero_at_points():
    pts, nrm = _sphere(200, radius=25.0)
    obs = Observation(points=pts, surface=np.full(len(pts), 2), sdf=np.zeros(len(pts)),
                      normals=nrm, normals_source="oracle")
    rec = SPSR(SPSR.make_params({"grid": 16})).run(obs, Context())
    assert rec.covers == (2,)
    pred = rec.predictive(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 38.0]]), 2)
    assert pred.mean[0] < 0 < pred.mean[1]
    assert abs(np.mean(rec.predictive(pts, 2).mean)) < 1e-9 * np.abs(pred.mean).max() + 1e-12
    v, _ = rec.mesh(2)
    assert np.abs(np.linalg.norm(v, axis=1) - 25.0).mean() < 0.5


def test_method_covers_observed_surfaces_only_and_is_deterministic(sphere_obs):
    params = SPSR.make_params({"grid": 12})
    a = SPSR(params).run(sphere_obs, Context(seed=3))
    b = SPSR(params).run(sphere_obs, Context(seed=3))
    assert a.covers == (0, 1)
    q = np.random.default_rng(0).uniform(-30, 30, (20, 3))
    np.testing.assert_array_equal(a.predictive(q, 1).std, b.predictive(q, 1).std)
    with pytest.raises(ObservationError, match="does not cover"):
        a.predictive(q, "rv_endo")
    dist = SPSRDistance(SPSRDistance.make_params({"grid": 12})).run(sphere_obs, Context())
    assert dist.units == "distance"
    assert "grad_norm_lv_endo" in a.diagnostics


def test_refuses_observation_without_normals(sphere_obs):
    obs = Observation(points=sphere_obs.points, surface=sphere_obs.surface, sdf=sphere_obs.sdf)
    with pytest.raises(ObservationError, match="normals"):
        SPSR().run(obs, Context())


def test_params_are_validated():
    with pytest.raises(ValueError, match="variance"):
        SPSR.make_params({"variance": "dense"})
    with pytest.raises(ValueError, match="units"):
        SPSR.make_params({"units": "mm"})


def test_surface_with_too_few_points_is_not_covered(sphere_obs):
    pts = np.concatenate([sphere_obs.points, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    nrm = np.concatenate([sphere_obs.normals, [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    obs = Observation(points=pts, surface=np.concatenate([sphere_obs.surface, [3, 3]]),
                      sdf=np.zeros(len(pts)), normals=nrm, normals_source="oracle")
    rec = SPSR(SPSR.make_params({"grid": 10})).run(obs, Context())
    assert rec.covers == (0, 1)
    assert rec.diagnostics["not_covered_few_points"] == "rv_epi"
