"""Exact signed distance and normals against brute force and winding numbers."""

from __future__ import annotations

import numpy as np

from shapeuq.datasets.shape import Shape


def test_sdf_matches_brute_force_point_triangle(heart, bf):
    rng = np.random.default_rng(2)
    for s in range(4):
        p, _ = heart.sample_surface(25, s, rng)
        q = np.concatenate([p, p + rng.normal(scale=2.0, size=p.shape)])
        ref = bf.point_triangle_distance(q, *heart.mesh(s))
        np.testing.assert_allclose(np.abs(heart.sdf(q, s)), ref, rtol=0, atol=1e-4)


def test_sdf_sign_matches_winding_number(heart, bf):
    rng = np.random.default_rng(3)
    allv = np.concatenate(heart.vertices)
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    q = lo + (hi - lo) * rng.random((80, 3))
    for s in (0, 2):
        w = bf.winding_number(q, *heart.mesh(s))
        np.testing.assert_allclose(w, np.round(w), atol=1e-6)  # closed surfaces: integer winding
        inside = w > 0.5
        assert inside.any() and (~inside).any()
        np.testing.assert_array_equal(heart.sdf(q, s) < 0, inside)


def test_sdf_of_a_sphere_is_closed_form():
    import trimesh

    sph = trimesh.creation.icosphere(subdivisions=5, radius=30.0)
    v, f = np.asarray(sph.vertices), np.asarray(sph.faces)
    shape = Shape("sphere", [v] * 4, [f] * 4)
    rng = np.random.default_rng(4)
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(5, 60, size=500)
    got = shape.sdf(d * r[:, None], 1)
    np.testing.assert_allclose(got, r - 30.0, atol=0.05)  # icosphere chord error at level 5
    np.testing.assert_array_equal(got < 0, r < 30.0)
    assert shape.sdf_all(d[:3] * 10).shape == (3, 4)
    n = shape.normals(d * 30.0, 0)
    assert np.degrees(np.arccos(np.clip((n * d).sum(1), -1, 1))).max() < 1.0


def test_normals_are_outward_unit_vectors(heart):
    rng = np.random.default_rng(5)
    for s in range(4):
        p, n = heart.sample_surface(300, s, rng)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
        assert (heart.sdf(p + 0.2 * n, s) > 0).mean() > 0.99
        assert (heart.sdf(p - 0.2 * n, s) < 0).mean() > 0.99
        np.testing.assert_allclose(heart.normals(p, s), n)


def test_sample_surface_is_area_uniform(heart):
    """Points per triangle follow the triangle areas (chi-square on coarse area bins)."""
    v, f = heart.mesh(1)
    rng = np.random.default_rng(6)
    p, _ = heart.sample_surface(40000, 1, rng)
    y = p[:, 1]
    area_y = v[f].mean(axis=1)[:, 1]
    a = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) / 2
    edges = np.quantile(area_y, np.linspace(0, 1, 9))
    expected = np.histogram(area_y, edges, weights=a)[0] / a.sum() * len(p)
    observed = np.histogram(y, edges)[0]
    np.testing.assert_allclose(observed, expected, rtol=0.1)
