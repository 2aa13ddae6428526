"""Shape: one biventricular heart as four closed triangle meshes in mm, with exact signed distance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapeuq.core.types import SURFACES, surface_index

# Rays per query that vote on inside/outside; an odd number > 1 guards against a ray that
# grazes an edge or vertex flipping a sign.
SIGN_RAYS = 3
# open3d threads per query (0 = all cores); the benchmark sets 1 to measure single-thread speed
SDF_THREADS = 0


@dataclass
class Shape:
    """Four closed meshes (lv_endo, lv_epi, rv_endo, rv_epi) in mm and their generating parameters.

    `sdf(points, surface)` is the exact signed distance (negative inside) to one surface,
    computed by open3d's raycasting scene (closest point on the triangles; sign by ray parity).
    """

    id: str
    vertices: list[np.ndarray]
    faces: list[np.ndarray]
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.vertices) != len(SURFACES) or len(self.faces) != len(SURFACES):
            raise ValueError(f"a Shape needs {len(SURFACES)} surfaces ({', '.join(SURFACES)})")
        self.vertices = [np.asarray(v, dtype=np.float64) for v in self.vertices]
        self.faces = [np.asarray(f, dtype=np.int64) for f in self.faces]
        self._scenes: dict[int, Any] = {}
        self._vnormals: dict[int, np.ndarray] = {}

    def mesh(self, surface: int | str) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3) mm, faces (F, 3)) of one surface."""
        s = surface_index(surface)
        return self.vertices[s], self.faces[s]

    def _scene(self, s: int):
        if s not in self._scenes:
            import open3d as o3d

            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(
                o3d.core.Tensor(self.vertices[s].astype(np.float32)),
                o3d.core.Tensor(self.faces[s].astype(np.uint32)),
            )
            self._scenes[s] = scene
        return self._scenes[s]

    def closest_points(self, points: np.ndarray, surface: int | str) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points (K, 3) and their triangle ids (K,).

        open3d (float32) picks the triangle; the point on it is recomputed in float64, which
        keeps distances exact to ~1e-5 mm even on long, thin triangles.
        """
        import open3d as o3d

        s = surface_index(surface)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        res = self._scene(s).compute_closest_points(o3d.core.Tensor(pts.astype(np.float32)),
                                                      nthreads=SDF_THREADS)
        tri = res["primitive_ids"].numpy().astype(np.int64)
        v, f = self.vertices[s], self.faces[s][tri]
        return closest_point_on_triangle(pts, v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]), tri

    def sdf(self, points: np.ndarray, surface: int | str) -> np.ndarray:
        """Exact signed distance (mm, negative inside) of points (K, 3) to one surface."""
        import open3d as o3d

        s = surface_index(surface)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return np.zeros(0)
        cp, _ = self.closest_points(pts, s)
        dist = np.linalg.norm(pts - cp, axis=1)
        inside = self._scene(s).compute_occupancy(o3d.core.Tensor(pts.astype(np.float32)), nthreads=SDF_THREADS,
                                                 nsamples=SIGN_RAYS)
        return np.where(inside.numpy() > 0, -dist, dist)

    def sdf_all(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (K, 4) to all four surfaces."""
        return np.stack([self.sdf(points, s) for s in range(len(SURFACES))], axis=1)

    def vertex_normals(self, surface: int | str) -> np.ndarray:
        """Outward unit vertex normals (V, 3): area-weighted means of the adjacent face normals."""
        s = surface_index(surface)
        if s not in self._vnormals:
            from shapeuq.datasets.meshcheck import vertex_normals

            self._vnormals[s] = vertex_normals(self.vertices[s], self.faces[s])
        return self._vnormals[s]

    def normals(self, points: np.ndarray, surface: int | str) -> np.ndarray:
        """Outward unit normal (K, 3) at the closest surface point of each point.

        The vertex normals of the closest triangle are interpolated with the barycentric
        coordinates of the closest point (smooth, unlike the piecewise constant face normals).
        """
        s = surface_index(surface)
        cp, tid = self.closest_points(points, s)
        v, tri = self.vertices[s], self.faces[s][tid]
        w = barycentric(cp, v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]])
        vn = self.vertex_normals(s)
        n = w[:, :1] * vn[tri[:, 0]] + w[:, 1:2] * vn[tri[:, 1]] + w[:, 2:] * vn[tri[:, 2]]
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    def area(self, surface: int | str) -> float:
        """Surface area in mm²."""
        v, f = self.mesh(surface)
        return float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())

    def volume(self, surface: int | str) -> float:
        """Enclosed volume in mL (divergence theorem on the closed, outward-wound mesh)."""
        v, f = self.mesh(surface)
        return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0 / 1000.0)

    def sample_surface(self, n: int, surface: int | str,
                       rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n points uniformly distributed by area on one surface, and their outward normals."""
        v, f = self.mesh(surface)
        a = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
        tri = rng.choice(len(f), size=int(n), p=a / a.sum())
        r1, r2 = rng.random(int(n)), rng.random(int(n))
        s1 = np.sqrt(r1)
        w = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], axis=1)
        pts = np.einsum("ki,kij->kj", w, v[f[tri]])
        return pts, self.normals(pts, surface)

    def __getstate__(self) -> dict:  # raycasting scenes do not pickle; rebuild them lazily
        state = self.__dict__.copy()
        state["_scenes"] = {}
        return state


def closest_point_on_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Row-wise closest point (K, 3) on triangle (a, b, c) to p, in float64 (Ericson's Voronoi regions)."""
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        out = a + ab * (vb / den)[:, None] + ac * (vc / den)[:, None]
        regions = [
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * (d2 / (d2 - d6))[:, None]),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * (d1 / (d1 - d3))[:, None]),
            ((d6 >= 0) & (d5 <= d6), c),
            ((d3 >= 0) & (d4 <= d3), b),
            ((d1 <= 0) & (d2 <= 0), a),
        ]
        for mask, q in regions:  # later regions take precedence, vertices last
            out = np.where(mask[:, None], q, out)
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
