"""Normals of observed points: perturbed true normals, PCA estimates of a point cloud, angular errors.

"estimated" normals are open3d PCA normals of each surface's observed points (k nearest neighbours),
made consistent by tangent-plane propagation and turned outward by the divergence-theorem sign
(sum of (p - c) . n > 0). Shared by the point scenarios, the slice scenario and the real contours.
"""

from __future__ import annotations

import numpy as np

NORMAL_NEIGHBOURS = 12


def perturb_normals(normals: np.ndarray, noise_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Rotate each unit normal by |N(0, noise_deg^2)| degrees about a random tangent axis."""
    if noise_deg <= 0:
        return normals.copy()
    r = rng.normal(size=normals.shape)
    t = r - np.einsum("ij,ij->i", r, normals)[:, None] * normals
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
    theta = np.radians(np.abs(rng.normal(scale=noise_deg, size=len(normals))))[:, None]
    return np.cos(theta) * normals + np.sin(theta) * t


def estimate_normals(points: np.ndarray, k: int = NORMAL_NEIGHBOURS) -> np.ndarray:
    """Outward unit normals of one surface's point cloud (open3d PCA + consistent orientation).

    The global sign makes sum_i (p_i - c) . n_i positive: for a closed (or convex, partial)
    surface sampled uniformly this is 3 x the enclosed volume, so positive means outward.
    """
    import open3d as o3d

    m = len(points)
    if m < 5:
        raise ValueError(f"normal estimation needs at least 5 points on a surface, got {m}; "
                         "use more points or normals='oracle'")
    k = min(k, m - 1)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
    pcd.orient_normals_consistent_tangent_plane(k)
    n = np.asarray(pcd.normals).copy()
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    if np.einsum("ij,ij->i", points - points.mean(axis=0), n).sum() < 0:
        n = -n
    return n


def angular_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) between corresponding unit vectors (orientation counts: a flip is 180)."""
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))
