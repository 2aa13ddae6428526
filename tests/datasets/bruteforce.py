"""Brute-force references for the dataset tests: point-to-triangle distance and winding numbers."""

from __future__ import annotations

import numpy as np


def _segment_distance2(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distance (K, F) from points (K, 1, 3) to segments a-b (F, 3)."""
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    return ((p - (a + t[..., None] * ab)) ** 2).sum(-1)


def _triangle_distance2(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared distance (K, F): the plane distance where the projection falls inside the
    triangle (same-side tests), otherwise the nearest of the three edges."""
    p = p[:, None, :]
    n = np.cross(b - a, c - a)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    h = ((p - a) * n).sum(-1)
    proj = p - h[..., None] * n
    inside = np.ones(h.shape, dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= (np.cross(v - u, proj - u) * n).sum(-1) >= 0
    edges = np.minimum(np.minimum(_segment_distance2(p, a, b), _segment_distance2(p, b, c)),
                       _segment_distance2(p, c, a))
    return np.where(inside, h * h, edges)


def point_triangle_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                            chunk: int = 16) -> np.ndarray:
    """Unsigned distance (K,) from each point to the nearest triangle, by checking every triangle."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        q = points[i:i + chunk]
        out[i:i + chunk] = np.sqrt(_triangle_distance2(q, a, b, c).min(axis=1))
    return out


def winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, chunk: int = 64) -> np.ndarray:
    """Generalised winding number (K,) of a closed mesh (Van Oosterom-Strackee solid angles)."""
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        q = points[i:i + chunk][:, None, :]
        a, b, c = (vertices[faces[:, k]][None] - q for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("kfi,kfi->kf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("kfi,kfi->kf", a, b) * lc + np.einsum("kfi,kfi->kf", b, c) * la
               + np.einsum("kfi,kfi->kf", c, a) * lb)
        out[i:i + chunk] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out
