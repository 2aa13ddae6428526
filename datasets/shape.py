"""Shape: one biventricular heart as four closed triangle meshes in mm, with exact signed distance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapeuq.core.types import SURFACES, surface_index
from shapeuq.datasets.triangles import barycentric, closest_point_on_triangles, sample_surface, triangle_areas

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
        return closest_point_on_triangles(pts, v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]), tri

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
        return float(triangle_areas(*self.mesh(surface)).sum())

    def volume(self, surface: int | str) -> float:
        """Enclosed volume in mL (divergence theorem on the closed, outward-wound mesh)."""
        v, f = self.mesh(surface)
        return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0 / 1000.0)

    def sample_surface(self, n: int, surface: int | str,
                       rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n points uniformly distributed by area on one surface, and their outward normals."""
        pts, _ = sample_surface(*self.mesh(surface), n, rng, scheme="sqrt")
        return pts, self.normals(pts, surface)

    def __getstate__(self) -> dict:  # raycasting scenes do not pickle; rebuild them lazily
        state = self.__dict__.copy()
        state["_scenes"] = {}
        return state


def nearest_distance(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Distance (mm) from each point (K, 3) to the nearest of the target points (M, 3) (k-d tree)."""
    from scipy.spatial import cKDTree

    return cKDTree(np.asarray(targets, dtype=np.float64)).query(np.asarray(points, dtype=np.float64))[0]
