"""The shared grid machinery against closed forms and peer code (scipy, scikit-image-free checks)."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.interpolate import RegularGridInterpolator
from scipy.sparse.linalg import spsolve

from shapeuq.methods.baselines.grid import (
    Grid, GridReconstruction, SurfaceField, dct_solve, difference_matrix, fit_grid,
    forward_difference_adjoint, interpolate, interpolate_gradient,
    marching_cubes, neumann_eigenvalues,
)

GRID = Grid(corner=(-1.0, -2.0, 0.5), h=0.3, shape=(7, 8, 9))


def test_trilinear_matches_scipy_and_is_exact_on_affine():
    rng = np.random.default_rng(0)
    field = rng.normal(size=GRID.shape)
    pts = np.asarray(GRID.corner) + rng.uniform(0, 1, (200, 3)) * (GRID.upper - GRID.corner)
    ref = RegularGridInterpolator([GRID.axis(e) for e in range(3)], field)(pts)
    np.testing.assert_allclose(interpolate(GRID, field, pts), ref, atol=1e-12)
    a, b = np.array([0.3, -1.2, 2.0]), 0.7
    affine = (GRID.nodes() @ a + b).reshape(GRID.shape)
    np.testing.assert_allclose(interpolate(GRID, affine, pts), pts @ a + b, atol=1e-12)
    np.testing.assert_allclose(interpolate_gradient(GRID, affine, pts), np.tile(a, (200, 1)), atol=1e-10)


def test_gradient_matches_finite_differences_of_interpolant():
    rng = np.random.default_rng(1)
    field = rng.normal(size=GRID.shape)
    pts = np.asarray(GRID.corner) + rng.uniform(0.1, 0.9, (50, 3)) * (GRID.upper - GRID.corner)
    g = interpolate_gradient(GRID, field, pts)
    for e in range(3):
        d = np.zeros(3)
        d[e] = 1e-6
        fd = (interpolate(GRID, field, pts + d) - interpolate(GRID, field, pts - d)) / 2e-6
        np.testing.assert_allclose(g[:, e], fd, atol=1e-5)


def test_difference_adjoint():
    rng = np.random.default_rng(2)
    f = rng.normal(size=GRID.shape)
    for axis in range(3):
        gf = np.diff(f, axis=axis) / GRID.h
        v = rng.normal(size=gf.shape)
        lhs = np.sum(gf * v)
        rhs = np.sum(f * forward_difference_adjoint(v, axis, GRID.h))
        assert lhs == pytest.approx(rhs, rel=1e-12)


def test_dct_solve_matches_sparse_neumann_laplacian():
    mats = [sp.csr_matrix(difference_matrix(n, GRID.h)) for n in GRID.shape]
    eye = [sp.identity(n) for n in GRID.shape]
    lap = sum(sp.kron(sp.kron(*(mats[e].T @ mats[e] if e == d else eye[e] for e in range(2))),
                      mats[2].T @ mats[2] if d == 2 else eye[2]) for d in range(3))
    rng = np.random.default_rng(3)
    b = rng.normal(size=GRID.shape)
    x = dct_solve(b, neumann_eigenvalues(GRID) + 0.5)
    ref = spsolve((lap + 0.5 * sp.identity(GRID.size)).tocsc(), b.reshape(-1))
    np.testing.assert_allclose(x.reshape(-1), ref, rtol=1e-9, atol=1e-10)


def test_fit_grid_contains_points_with_margin():
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(100, 3)) * [10, 5, 2] + 40
    g = fit_grid(pts, 16, 0.25)
    ext = np.ptp(pts, axis=0).max()
    assert g.h == pytest.approx(ext * 1.5 / 15)
    assert np.all(pts.min(axis=0) - np.asarray(g.corner) >= 0.25 * ext - 1e-9)
    assert np.all(g.upper - pts.max(axis=0) >= 0.25 * ext - 1e-9)
    with pytest.raises(ValueError, match="zero points"):
        fit_grid(np.zeros((0, 3)), 16, 0.2)


def test_marching_cubes_of_sphere_sdf():
    g = Grid(corner=(-1.5,) * 3, h=3.0 / 31, shape=(32,) * 3)
    sdf = (np.linalg.norm(g.nodes(), axis=1) - 1.0).reshape(g.shape)
    for res in (None, 20):
        v, f = marching_cubes(g, sdf, res)
        assert len(f) > 100
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=0.02)
    v, f = marching_cubes(g, sdf + 10.0)
    assert v.shape == (0, 3) and f.shape == (0, 3)


def test_distance_units_divide_by_gradient_norm():
    g = Grid(corner=(-2.0,) * 3, h=4.0 / 23, shape=(24,) * 3)
    affine = 3.0 * (g.nodes() @ np.array([0.6, 0.8, 0.0]) - 0.5)
    fld = SurfaceField(grid=g, mean=affine.reshape(g.shape), std=np.full(g.shape, 0.6))
    rec = GridReconstruction({1: fld}, units="implicit")
    pts = np.random.default_rng(5).uniform(-1, 1, (30, 3))
    raw = rec.predictive(pts, 1)
    dist = rec.in_units("distance").predictive(pts, "lv_epi")
    np.testing.assert_allclose(dist.mean, raw.mean / 3.0, atol=1e-10)
    np.testing.assert_allclose(dist.std, 0.2, atol=1e-10)
    assert rec.covers == (1,)
    with pytest.raises(ValueError, match="does not cover"):
        rec.predictive(pts, 0)
    with pytest.raises(ValueError, match="units"):
        GridReconstruction({1: fld}, units="mm")


def _sphere_field(g: Grid, radius: float = 1.0) -> np.ndarray:
    return (np.linalg.norm(g.nodes(), axis=1) - radius).reshape(g.shape)


def test_claimed_surface_drops_far_blobs_and_open_sheets():
    from shapeuq.methods.baselines.grid import claimed_surface, mesh_components

    g = Grid(corner=(-2.0,) * 3, h=4.0 / 39, shape=(40,) * 3)
    x = g.nodes()
    f = _sphere_field(g).reshape(-1)
    blob = np.linalg.norm(x - [1.4, 1.4, -1.4], axis=1) - 0.2  # a closed blob far from the data
    slab = 1.85 - x[:, 2]  # negative for z > 1.85: a sheet that reaches the box
    field = np.minimum(np.minimum(f, blob), slab).reshape(g.shape)
    v, faces = marching_cubes(g, field)
    assert mesh_components(len(v), faces).max() + 1 == 3
    data = np.random.default_rng(0).normal(size=(200, 3))
    data /= np.linalg.norm(data, axis=1, keepdims=True)  # observed points on the unit sphere
    kv, kf, note = claimed_surface(v, faces, g, data)
    assert "1 of 3 components reach the grid box" in note and "1 of 3 lie farther" in note
    assert mesh_components(len(kv), kf).max() + 1 == 1
    np.testing.assert_allclose(np.linalg.norm(kv, axis=1), 1.0, atol=0.02)
    assert kf.max() < len(kv) and len(kf) == np.sum(np.all(np.linalg.norm(v[faces], axis=2) < 1.1, axis=1))
    for only, why in ((slab, "reach the grid box"), (blob, "farther than")):
        ov, of, note = claimed_surface(*marching_cubes(g, only.reshape(g.shape)), g, data)
        assert ov.shape == (0, 3) and of.shape == (0, 3) and why in note and "no surface left" in note


def test_grid_reconstruction_mesh_applies_the_rule():
    g = Grid(corner=(-2.0,) * 3, h=4.0 / 29, shape=(30,) * 3)
    x = g.nodes()
    field = np.minimum(_sphere_field(g).reshape(-1), np.linalg.norm(x - [1.5, 1.5, -1.5], axis=1) - 0.2)
    data = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    rec = GridReconstruction({0: SurfaceField(g, field.reshape(g.shape), np.ones(g.shape), points=data)})
    v, _ = rec.mesh(0)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=0.03)
    assert "farther than" in rec.diagnostics["mesh_dropped_lv_endo"]


def test_surface_baselines_refuse_an_observation_without_enough_points_on_any_surface():
    from shapeuq.core.types import Context, Observation, ObservationError
    from shapeuq.methods.baselines.bssd import BSSD
    from shapeuq.methods.baselines.geospsr import GeoSPSR
    from shapeuq.methods.baselines.spsr import SPSR

    rng = np.random.default_rng(0)
    nrm = rng.normal(size=(6, 3))
    obs = Observation(points=rng.normal(size=(6, 3)), surface=[0, 0, 0, 1, 1, 1], sdf=np.zeros(6),
                      normals=nrm / np.linalg.norm(nrm, axis=1, keepdims=True), normals_source="oracle")
    for cls in (SPSR, BSSD, GeoSPSR):
        with pytest.raises(ObservationError, match="at least 4 of its points; no surface has that many"):
            cls().run(obs, Context())
