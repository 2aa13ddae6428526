"""Mesh sanity checks shared by the generator and the user-mesh loader (all lengths in mm)."""

from __future__ import annotations

import numpy as np

from shapeuq.datasets.triangles import face_normals, triangle_areas


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """Undirected edges (E, 2) of a triangle mesh, each once."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def is_watertight(faces: np.ndarray) -> bool:
    """Every edge is shared by exactly two faces with opposite orientations (closed, oriented)."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    und, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if len(und) == 0 or not np.all(counts == 2):
        return False
    # consistent winding: each directed edge appears once
    return len(np.unique(directed, axis=0)) == len(directed)


def boundary_loops(faces: np.ndarray) -> list[list[int]]:
    """Vertex loops along the open boundary (edges used by one face only), in face orientation."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    und, inv, counts = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True, return_counts=True)
    border = directed[counts[inv.reshape(-1)] == 1]
    nxt = {int(a): int(b) for a, b in border}
    loops, seen = [], set()
    for start in list(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen and v in nxt:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        if len(loop) >= 3:
            loops.append(loop)
    return loops


def degenerate_faces(vertices: np.ndarray, faces: np.ndarray, min_area: float = 1e-10) -> np.ndarray:
    """Mask of faces with a repeated vertex index or (near-)zero area."""
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    return repeated | (triangle_areas(vertices, faces) <= min_area)


def self_intersections(vertices: np.ndarray, faces: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """Edges (M, 2) that pierce a triangle they do not touch: a self-intersection witness.

    Every non-coplanar intersection of two triangles makes an edge of one cross the other, so
    casting each edge as a ray segment (open3d/Embree) finds them all. Hits within a fraction
    `eps` of the edge's ends and hits on triangles sharing a vertex with the edge are ignored.
    Coplanar overlaps (fold-overs) are caught separately by `flipped_faces`.
    """
    import open3d as o3d

    edges = unique_edges(faces)
    a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
    d = b - a
    rays = np.concatenate([a + eps * d, (1 - 2 * eps) * d], axis=1).astype(np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    lx = scene.list_intersections(o3d.core.Tensor(rays))
    ray_ids = lx["ray_ids"].numpy().astype(np.int64)
    t = lx["t_hit"].numpy()
    prim = lx["primitive_ids"].numpy().astype(np.int64)
    keep = (t > 0) & (t < 1)
    ray_ids, prim = ray_ids[keep], prim[keep]
    tri = faces[prim]
    e = edges[ray_ids]
    touches = (tri == e[:, :1]).any(axis=1) | (tri == e[:, 1:]).any(axis=1)
    return np.unique(e[~touches], axis=0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3)."""
    fn = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    vn = np.zeros_like(vertices, dtype=np.float64)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def flipped_faces(vertices: np.ndarray, faces: np.ndarray, ref_vertices: np.ndarray, ref_faces: np.ndarray,
                  max_angle_deg: float = 60.0, min_area: float = 0.02) -> np.ndarray:
    """Mask of faces whose normal deviates more than `max_angle_deg` from the reference surface's
    (interpolated vertex) normal at the point closest to the face centre: the fold-overs that a
    simplification can leave. Needles below `min_area` mm² (whose normal is ill-defined and
    whose geometric effect is nil) are not counted."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(ref_vertices.astype(np.float32)), o3d.core.Tensor(ref_faces.astype(np.uint32)))
    v = vertices[faces]
    n = face_normals(vertices, faces)
    res = scene.compute_closest_points(o3d.core.Tensor(v.mean(axis=1).astype(np.float32)))
    tri = ref_faces[res["primitive_ids"].numpy().astype(np.int64)]
    uv = res["primitive_uvs"].numpy().astype(np.float64)
    vn = vertex_normals(ref_vertices, ref_faces)
    ref_n = (1 - uv.sum(axis=1, keepdims=True)) * vn[tri[:, 0]] + uv[:, :1] * vn[tri[:, 1]] + uv[:, 1:] * vn[tri[:, 2]]
    ref_n /= np.maximum(np.linalg.norm(ref_n, axis=1, keepdims=True), 1e-300)
    bad = np.einsum("ij,ij->i", n, ref_n) < np.cos(np.radians(max_angle_deg))
    return bad & (triangle_areas(vertices, faces) >= min_area)
