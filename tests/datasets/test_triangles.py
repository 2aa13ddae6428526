"""datasets.triangles: both sampling schemes are area-uniform, the closest point is the brute-force one."""

import numpy as np
import pytest

from shapeuq.datasets.triangles import (
    barycentric, closest_point_on_triangles, face_normals, sample_surface, triangle_areas,
)

# two triangles of areas 2 and 0.5 in the plane z = 0
V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [3, 0, 0], [4, 0, 0], [3, 1, 0]])
F = np.array([[0, 1, 2], [3, 4, 5]])


def test_areas_and_normals():
    np.testing.assert_allclose(triangle_areas(V, F), [2.0, 0.5])
    np.testing.assert_allclose(face_normals(V, F), [[0, 0, 1], [0, 0, 1]])


@pytest.mark.parametrize("scheme", ["fold", "sqrt"])
def test_sampling_is_area_uniform(scheme):
    n = 40_000
    pts, tri = sample_surface(V, F, n, np.random.default_rng(0), scheme=scheme)
    assert pts.shape == (n, 3) and tri.shape == (n,)
    share = np.mean(tri == 0)  # 2 / 2.5 of the area; binomial std 0.002
    assert abs(share - 0.8) < 0.01
    w = barycentric(pts, V[F[tri, 0]], V[F[tri, 1]], V[F[tri, 2]])
    assert np.all(w >= -1e-12) and np.all(w <= 1 + 1e-12)  # inside the drawn triangle
    # uniform in a triangle: each barycentric coordinate has mean 1/3 and variance 1/18
    np.testing.assert_allclose(w.mean(axis=0), 1 / 3, atol=0.005)
    np.testing.assert_allclose(w.var(axis=0), 1 / 18, atol=0.003)


def test_sampling_refuses_unknown_scheme_and_zero_area():
    with pytest.raises(ValueError, match="choose one of fold, sqrt"):
        sample_surface(V, F, 3, np.random.default_rng(0), scheme="polar")
    flat = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(ValueError, match="zero area"):
        sample_surface(flat, np.array([[0, 1, 2]]), 3, np.random.default_rng(0))


def test_closest_point_matches_brute_force():
    rng = np.random.default_rng(1)
    tris = rng.normal(size=(300, 3, 3))
    p = rng.normal(size=(300, 3)) * 2
    q = closest_point_on_triangles(p, tris[:, 0], tris[:, 1], tris[:, 2])
    # brute force: the nearest of a dense barycentric grid on each triangle
    g = np.linspace(0, 1, 201)
    u, v = np.meshgrid(g, g)
    keep = u + v <= 1
    u, v = u[keep], v[keep]
    cand = tris[:, None, 0] + u[None, :, None] * (tris[:, None, 1] - tris[:, None, 0]) \
        + v[None, :, None] * (tris[:, None, 2] - tris[:, None, 0])
    best = np.linalg.norm(cand - p[:, None], axis=2).min(axis=1)
    exact = np.linalg.norm(q - p, axis=1)
    w = barycentric(q, tris[:, 0], tris[:, 1], tris[:, 2])  # q lies on its triangle ...
    np.testing.assert_allclose(w @ np.ones(3), 1.0)
    assert np.all(w >= -1e-9) and np.all(w <= 1 + 1e-9)
    recon = w[:, :1] * tris[:, 0] + w[:, 1:2] * tris[:, 1] + w[:, 2:] * tris[:, 2]
    np.testing.assert_allclose(recon, q, atol=1e-9)  # ... in its plane
    assert np.all(exact <= best + 1e-12)  # never farther than any grid point
    assert np.all(best - exact < 0.05)  # and the grid (spacing 1/200 of the edges) gets close
