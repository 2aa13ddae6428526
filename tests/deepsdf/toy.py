"""A toy cohort for the atlas tests: four spheres per 'heart' with analytic signed distances."""

import numpy as np

CENTERS = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [25.0, 0.0, 0.0], [25.0, 0.0, 0.0]])


def radii(i: int) -> np.ndarray:
    r = 20.0 + 2.0 * i
    return np.array([r, r + 8.0, 0.6 * r, 0.6 * r + 4.0])


def toy_sdf(points: np.ndarray, i: int) -> np.ndarray:
    """(K, 4) exact signed distances to the four spheres of toy shape i (mm)."""
    return np.linalg.norm(points[:, None, :] - CENTERS[None], axis=2) - radii(i)[None]


def toy_samples(n_shapes: int = 6, n: int = 4096, seed: int = 0) -> list[dict]:
    """Training samples: uniform in a box around the spheres, with their four distances."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_shapes):
        pts = rng.uniform([-45, -45, -45], [55, 45, 45], size=(n, 3))
        out.append({"points": pts.astype(np.float32), "sdf": toy_sdf(pts, i).astype(np.float32)})
    return out
