"""A deterministic reference for the baselines' mean geometry: Kazhdan & Hoppe's screened Poisson
surface reconstruction (2013), through MeshLab's bindings (pymeshlab, an optional dependency).

Each observed surface is reconstructed from its own oriented points, like the baselines, with
one thread (same input, same mesh). It is a point estimate without uncertainty, used only to
say how far each baseline's mean surface lies from the classic PSR answer on the same data.
"""

from __future__ import annotations

import numpy as np

DEPTH = 6


def screened_poisson(points: np.ndarray, normals: np.ndarray, *, depth: int = DEPTH,
                     point_weight: float = 4.0, samples_per_node: float = 1.0,
                     scale: float = 1.1) -> tuple[np.ndarray, np.ndarray]:
    """Screened PSR mesh (vertices (V, 3) mm, faces (F, 3)) of one surface's oriented points.

    `depth`: octree depth (grid 2^depth over `scale` x the points' box); `point_weight`: the
    screening weight (0 gives unscreened PSR); `samples_per_node`: 1, the low end of the range
    Kazhdan recommends for noise-free points (1-5; the default 1.5 is coarser on sparse clouds).
    Raises ImportError naming the package if pymeshlab is missing, ValueError if the
    reconstruction is empty.
    """
    try:
        import pymeshlab
    except ImportError as exc:
        raise ImportError("the screened-Poisson reference needs pymeshlab: pip install pymeshlab "
                          "(it is in shapeuq's 'test' extra)") from exc
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    nrm = np.ascontiguousarray(nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=pts, v_normals_matrix=nrm))
    ms.generate_surface_reconstruction_screened_poisson(
        depth=int(depth), pointweight=float(point_weight), samplespernode=float(samples_per_node),
        scale=float(scale), threads=1, preclean=False)
    mesh = ms.current_mesh()
    v, f = np.asarray(mesh.vertex_matrix(), dtype=np.float64), np.asarray(mesh.face_matrix(), dtype=np.int64)
    if len(f) == 0:
        raise ValueError("screened Poisson returned an empty mesh; give more points or a lower depth")
    return v, f


def reference_meshes(observation, **options) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Screened PSR mesh of every surface with at least 4 oriented points in `observation`."""
    if observation.normals is None:
        raise ValueError("the screened-Poisson reference needs oriented normals; "
                         "use normals='oracle' or 'estimated'")
    out = {}
    for s in observation.surfaces_present:
        mask = observation.on(s)
        if mask.sum() >= 4:
            out[s] = screened_poisson(observation.points[mask], observation.normals[mask], **options)
    return out
