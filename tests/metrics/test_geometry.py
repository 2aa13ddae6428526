"""Chamfer/Hausdorff/HD95 against a peer library (gpytoolbox) and against spheres in closed form."""

from __future__ import annotations

import gpytoolbox
import numpy as np
import pytest

from shapeuq.core.types import ObservationError
from shapeuq.metrics.geometry import (
    EmptyMeshError,
    chamfer,
    closest_point_on_triangles,
    geometry,
    hausdorff,
    hd95,
    point_mesh_distance,
    sample_surface,
    surface_distances,
)


def test_sampling_is_uniform_by_area_and_on_the_surface():
    # two triangles with areas 1/2 and 3/2 -> 1/4 and 3/4 of the samples
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [10, 0, 0], [13, 0, 0], [10, 1, 0]], dtype=float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    pts, tri = sample_surface(v, f, 40_000, np.random.default_rng(0), return_faces=True)
    assert abs(np.mean(tri == 0) - 0.25) < 0.01
    # inside the chosen triangle: barycentric coordinates in [0, 1]
    first = pts[tri == 0]
    assert np.all(first[:, 0] >= -1e-12) and np.all(first[:, 1] >= -1e-12)
    assert np.all(first.sum(axis=1) <= 1 + 1e-12) and np.allclose(pts[:, 2], 0)
    # uniform inside a triangle: mean is the centroid
    assert np.allclose(first.mean(axis=0), [1 / 3, 1 / 3, 0], atol=0.01)


def test_sampling_is_deterministic_for_a_seed(make_sphere):
    v, f = make_sphere(5.0, 2)
    a = sample_surface(v, f, 100, np.random.default_rng(3))
    b = sample_surface(v, f, 100, np.random.default_rng(3))
    assert np.array_equal(a, b)


def test_point_mesh_distance_matches_gpytoolbox_brute_force(make_sphere):
    rng = np.random.default_rng(1)
    v, f = make_sphere(7.0, 1, centre=(40.0, -15.0, 60.0))  # a small mesh, offset like a heart in mm
    v = v + rng.normal(scale=0.5, size=v.shape)  # irregular triangles
    pts = v.mean(axis=0) + rng.normal(scale=8.0, size=(500, 3))
    ours = point_mesh_distance(pts, v, f)
    ref = np.sqrt(gpytoolbox.squared_distance(pts, v, F=f, use_cpp=True)[0])
    assert np.allclose(ours, ref, atol=1e-9)  # float64-exact, not float32


def test_closest_point_on_a_triangle_in_every_voronoi_region():
    rng = np.random.default_rng(4)
    tri = np.array([[0.0, 0.0, 0.0], [4.0, 0.5, 0.0], [1.0, 3.0, 1.0]])
    p = rng.uniform(-4, 8, size=(4000, 3))  # points in all 7 regions (vertices, edges, interior)
    a, b, c = (np.repeat(tri[i][None], len(p), axis=0) for i in range(3))
    q = closest_point_on_triangles(p, a, b, c)
    ref = np.sqrt(gpytoolbox.squared_distance(p, tri, F=np.array([[0, 1, 2]]), use_cpp=True)[0])
    assert np.allclose(np.linalg.norm(p - q, axis=1), ref, atol=1e-9)


def test_self_distance_of_a_mesh_with_large_triangles_is_zero(make_sphere):
    v, f = make_sphere(60.0, 1, centre=(30.0, -50.0, 10.0))  # ~150 mm^2 triangles far from the origin
    pts = sample_surface(v, f, 2000, np.random.default_rng(0))
    assert point_mesh_distance(pts, v, f).max() < 1e-9


def test_chamfer_and_hausdorff_match_brute_force_on_small_meshes(make_sphere):
    va, fa = make_sphere(6.0, 1)
    vb, fb = make_sphere(5.0, 1, centre=(1.5, 0.0, 0.0))
    va = va * np.array([1.0, 1.3, 0.8])
    d = surface_distances((va, fa), (vb, fb), n_points=3000, seed=5)
    # the same samples, distances by the peer library
    srng = np.random.default_rng(np.random.SeedSequence([5, 0x6E0]))
    pa = sample_surface(va, fa, 3000, srng)
    pb = sample_surface(vb, fb, 3000, srng)
    dab = np.sqrt(gpytoolbox.squared_distance(pa, vb, F=fb, use_cpp=True)[0])
    dba = np.sqrt(gpytoolbox.squared_distance(pb, va, F=fa, use_cpp=True)[0])
    assert d.cd == pytest.approx(0.5 * (dab.mean() + dba.mean()), abs=1e-9)
    assert d.hd == pytest.approx(max(dab.max(), dba.max()), abs=1e-9)
    assert d.hd95 == pytest.approx(max(np.percentile(dab, 95), np.percentile(dba, 95)), abs=1e-9)


def test_concentric_spheres_give_the_radius_gap(make_sphere):
    # every point of one sphere is |r2 - r1| from the other; icosphere facets sag by < 0.01 mm here
    d = surface_distances(make_sphere(10.0, 5), make_sphere(13.0, 5), n_points=20_000, seed=0)
    assert d.cd == pytest.approx(3.0, abs=0.01)
    assert d.hd == pytest.approx(3.0, abs=0.02)
    assert d.hd95 == pytest.approx(3.0, abs=0.02)


def test_directed_reductions_on_arrays():
    a, b = np.array([1.0, 2.0, 3.0]), np.array([0.0, 10.0])
    assert chamfer(a, b) == pytest.approx(0.5 * (2.0 + 5.0))
    assert hausdorff(a, b) == 10.0
    assert hd95(a, b) == pytest.approx(np.percentile(b, 95))


def test_geometry_metric_columns_and_uncovered_surfaces(shape20, sphere_rec):
    rec = sphere_rec(21.0, covers=(0, 2))
    out = geometry(shape20, None, rec, n_points=5000)
    assert out["cd_lv_endo_mm"] == pytest.approx(1.0, abs=0.05)
    assert out["cd_mm"] == pytest.approx(np.mean([out["cd_lv_endo_mm"], out["cd_rv_endo_mm"]]))
    assert "cd_lv_epi_mm" not in out and "hd_rv_epi_mm" not in out
    # nodes of the r=21 icosphere lie exactly on radius 21 -> |true SDF| ~ 1 (minus facet sag of the truth)
    assert out["abs_sdf_nodes_mm"] == pytest.approx(1.0, abs=0.05)
    assert out == geometry(shape20, None, rec, n_points=5000)  # deterministic


def test_geometry_empty_mesh_is_a_clear_error(shape20, sphere_rec):
    with pytest.raises(EmptyMeshError, match="empty"):
        geometry(shape20, None, sphere_rec(21.0, empty=True), n_points=100)


def test_geometry_without_covered_surfaces_is_not_applicable(shape20, sphere_rec):
    with pytest.raises(ObservationError):
        geometry(shape20, None, sphere_rec(21.0, covers=()), n_points=100)
