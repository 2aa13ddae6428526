"""Triangle-mesh primitives shared by the datasets and the metrics (one copy of each).

Plain numpy on arrays, float64: triangle areas and normals, the closest point on a triangle,
barycentric coordinates, and area-uniform surface sampling. `datasets/` (exact signed distance,
observations, mesh checks) and `metrics/` (surface distances, calibration points) both import
them, so a fix lands in both at once.
"""

from __future__ import annotations

import numpy as np


def _corners(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of each triangle (F,), in the square of the vertices' unit (mm^2)."""
    a, b, c = _corners(vertices, faces)
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normal of each triangle (right-hand rule on the face's vertex order)."""
    a, b, c = _corners(vertices, faces)
    n = np.cross(b - a, c - a)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point (K, 3) of triangle (a[k], b[k], c[k]) to p[k], in float64 (Ericson 2005, 5.1.5).

    Voronoi regions are tested in Ericson's order (vertex A, B, edge AB, vertex C, edges AC, BC,
    interior); later assignments below have higher priority, so they run in reverse order.
    """
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c

    def dot(x, y):
        return np.einsum("ij,ij->i", x, y)

    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        out = a + ab * (vb / denom)[:, None] + ac * (vc / denom)[:, None]
        regions = [
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
             lambda: b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), lambda: a + ac * (d2 / (d2 - d6))[:, None]),
            ((d6 >= 0) & (d5 <= d6), lambda: c),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), lambda: a + ab * (d1 / (d1 - d3))[:, None]),
            ((d3 >= 0) & (d4 <= d3), lambda: b),
            ((d1 <= 0) & (d2 <= 0), lambda: a),
        ]
        for mask, candidate in regions:
            out = np.where(mask[:, None], candidate(), out)
    return out


def barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Row-wise barycentric coordinates (K, 3) of points p in the plane of triangle (a, b, c)."""
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = np.maximum(d00 * d11 - d01 * d01, 1e-300)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - v - w, v, w], axis=1)


#: How a uniform point inside the drawn triangle is made from two uniforms (both area-uniform).
#: "fold" reflects (u, v) with u + v > 1 into the triangle (the metrics' surface samples);
#: "sqrt" uses weights (1 - sqrt(r1), sqrt(r1)(1 - r2), sqrt(r1) r2) (Osada et al. 2002), which the
#: cohort's training samples and the scenarios' observations were drawn with. They are kept apart
#: because switching either one would change every stored sample drawn with it.
SAMPLING_SCHEMES = ("fold", "sqrt")


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator, *,
                   scheme: str = "fold") -> tuple[np.ndarray, np.ndarray]:
    """n points (n, 3) uniformly distributed by area on a triangle mesh, and their face indices (n,).

    A triangle is drawn with probability proportional to its area (one `rng.choice`), then a point
    uniformly inside it from two `rng.random(n)` draws by `scheme` (see SAMPLING_SCHEMES).
    Raises ValueError if the mesh has zero area.
    """
    if scheme not in SAMPLING_SCHEMES:
        raise ValueError(f"unknown sampling scheme {scheme!r}; choose one of {', '.join(SAMPLING_SCHEMES)}")
    n = int(n)
    areas = triangle_areas(vertices, faces)
    total = areas.sum()
    if not total > 0:
        raise ValueError("mesh to sample has zero area (all triangles degenerate)")
    tri = rng.choice(len(faces), size=n, p=areas / total)
    u, w = rng.random(n), rng.random(n)
    if scheme == "sqrt":
        s1 = np.sqrt(u)
        weights = np.stack([1 - s1, s1 * (1 - w), s1 * w], axis=1)
        return np.einsum("ki,kij->kj", weights, vertices[faces[tri]]), tri
    fold = u + w > 1
    u[fold], w[fold] = 1 - u[fold], 1 - w[fold]
    a, b, c = (vertices[faces[tri, i]] for i in range(3))
    return a + u[:, None] * (b - a) + w[:, None] * (c - a), tri
