"""Surface distances between a reconstruction and the ground truth (Chamfer, Hausdorff, HD95).

The math is plain functions on arrays (`sample_surface`, `point_mesh_distance`, `chamfer`,
`hausdorff`, `hd95`, `surface_distances`); `geometry` is the registered metric built on them.
Definitions (docs/metrics.md): with d_AB the distances of points sampled uniformly by area on A
to the surface B (exact point-to-triangle distances) and d_BA the reverse,
CD = (mean d_AB + mean d_BA) / 2 (unsquared), HD = max(max d_AB, max d_BA),
HD95 = max(P95 d_AB, P95 d_BA), all in mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapeuq.core import salts
from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import SURFACES, ObservationError
from shapeuq.datasets import triangles
from shapeuq.datasets.triangles import closest_point_on_triangles, face_normals, triangle_areas  # noqa: F401

DEFAULT_N_POINTS = 30_000


class EmptyMeshError(ValueError):
    """A reconstruction produced no surface (e.g. an empty level set)."""


def check_mesh(vertices: np.ndarray, faces: np.ndarray, what: str,
               hint: str = "check how the mesh was built") -> tuple[np.ndarray, np.ndarray]:
    """Validate a triangle mesh as float64 (V, 3) / int64 (F, 3); raise EmptyMeshError if empty
    (the message ends with `hint`: what to check)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.size == 0 or f.size == 0:
        raise EmptyMeshError(f"{what} is empty ({len(v)} vertices, {len(f)} faces); {hint}")
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"{what}: expected vertices (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"{what}: face indices must lie in 0..{len(v) - 1}")
    return v, f


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator,
                   *, return_faces: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """n points (n, 3) uniformly distributed by area on a triangle mesh (and their face indices).

    `datasets.triangles.sample_surface` with the folded barycentric trick (u + v <= 1), after
    checking the mesh; an empty or zero-area mesh raises EmptyMeshError.
    """
    v, f = check_mesh(vertices, faces, "mesh to sample")
    if n < 1:
        raise ValueError(f"n (number of surface samples) must be >= 1, got {n}")
    try:
        points, tri = triangles.sample_surface(v, f, n, rng, scheme="fold")
    except ValueError as exc:
        raise EmptyMeshError(str(exc)) from None
    return (points, tri) if return_faces else points


class MeshDistance:
    """Exact unsigned point-to-mesh distance, reusable for many queries.

    open3d's RaycastingScene (float32) finds the closest triangle; the distance to that triangle is
    then recomputed in float64, so the result is exact to double precision instead of float32's
    ~1e-3 mm on large triangles. Coordinates are shifted to the bounding-box centre first.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        import open3d as o3d

        v, f = check_mesh(vertices, faces, "mesh")
        self._o3d = o3d
        self._centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        self._v, self._f = v - self._centre, f
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(self._v.astype(np.float32)),
                                  o3d.core.Tensor(f.astype(np.uint32)))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3) - self._centre
        found = self._scene.compute_closest_points(self._o3d.core.Tensor(pts.astype(np.float32)))
        tri = self._f[found["primitive_ids"].numpy().astype(np.int64)]
        closest = closest_point_on_triangles(pts, self._v[tri[:, 0]], self._v[tri[:, 1]], self._v[tri[:, 2]])
        dist = np.linalg.norm(pts - closest, axis=1)
        bad = ~np.isfinite(dist)  # degenerate (zero-area) closest triangle: keep open3d's answer
        if np.any(bad):
            dist[bad] = np.linalg.norm(pts[bad] - found["points"].numpy()[bad], axis=1)
        return dist


def point_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact unsigned distance (mm) of each point (K, 3) to the triangle mesh."""
    return MeshDistance(vertices, faces)(points)


def chamfer(d_ab: np.ndarray, d_ba: np.ndarray) -> float:
    """Symmetric unsquared Chamfer distance: mean of the two directed mean distances."""
    return 0.5 * (float(np.mean(d_ab)) + float(np.mean(d_ba)))


def hausdorff(d_ab: np.ndarray, d_ba: np.ndarray) -> float:
    """Hausdorff distance: max of the two directed maxima."""
    return max(float(np.max(d_ab)), float(np.max(d_ba)))


def hd95(d_ab: np.ndarray, d_ba: np.ndarray) -> float:
    """95th-percentile Hausdorff distance: max of the two directed 95th percentiles (linear interp.)."""
    return max(float(np.percentile(d_ab, 95)), float(np.percentile(d_ba, 95)))


@dataclass(frozen=True)
class SurfaceDistances:
    """Chamfer, Hausdorff and HD95 (mm) between two meshes, with the directed distance samples."""

    cd: float
    hd: float
    hd95: float
    d_ab: np.ndarray
    d_ba: np.ndarray


def surface_distances(mesh_a: tuple[np.ndarray, np.ndarray], mesh_b: tuple[np.ndarray, np.ndarray],
                      n_points: int = DEFAULT_N_POINTS, seed: int = 0) -> SurfaceDistances:
    """CD, HD, HD95 between meshes A and B from n_points area-uniform samples on each."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, salts.SURFACE_SAMPLES]))
    pa = sample_surface(*mesh_a, n_points, rng)
    pb = sample_surface(*mesh_b, n_points, rng)
    d_ab = point_mesh_distance(pa, *mesh_b)
    d_ba = point_mesh_distance(pb, *mesh_a)
    return SurfaceDistances(chamfer(d_ab, d_ba), hausdorff(d_ab, d_ba), hd95(d_ab, d_ba), d_ab, d_ba)


def reconstruction_mesh(reconstruction, surface: int, resolution: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The reconstruction's mean/MAP mesh of one surface, with a clear error when it is empty: the
    reconstruction's own reason when its mesher raised one, else which reconstruction gave no faces."""
    what = type(reconstruction).__name__
    try:
        v, f = reconstruction.mesh(surface, resolution)
    except (ValueError, RuntimeError) as exc:
        if isinstance(exc, ObservationError):
            raise
        raise EmptyMeshError(f"could not extract the reconstruction's {SURFACES[surface]} mesh ({what}): {exc}") from exc
    return check_mesh(v, f, f"the reconstruction's {SURFACES[surface]} mesh ({what})",
                      hint="its mesher found no surface there (a level set outside the mesh grid or none at "
                           "all, or too few points for a surface fit); a finer mesh resolution may find it")


# the surface distances: column prefix, name, and how it is computed
_DISTANCES = (("cd", "Chamfer distance", "unsquared, symmetric"), ("hd", "Hausdorff distance", "max of directed maxima"),
              ("hd95", "HD95", "max of directed 95th percentiles"))


def _geometry_columns() -> list[MetricSpec]:
    """Each distance as a mean over the covered surfaces, the two mesh-node columns, then each
    distance per surface."""
    cols = [MetricSpec(f"{key}_mm", "mm", "lower", f"{name} ({how}), mean over covered surfaces")
            for key, name, how in _DISTANCES]
    cols += [
        MetricSpec("abs_sdf_nodes_mm", "mm", "lower",
                   "mean |true SDF| at the reconstruction mesh's nodes, pooled over covered surfaces"),
        MetricSpec("surfaces_unmeshed", "", "lower",
                   "covered surfaces whose reconstruction gave no mesh (left out of the means above)"),
    ]
    return cols + [MetricSpec(f"{key}_{s}_mm", "mm", "lower", f"{name} of {s}") for s in SURFACES
                   for key, name, _ in _DISTANCES]


@metric("geometry", columns=_geometry_columns())
def geometry(shape, observation, reconstruction, *, n_points: int = DEFAULT_N_POINTS,
             resolution: int | None = None, seed: int = 0) -> dict[str, float]:
    """CD/HD/HD95 per covered surface and their mean over the meshed ones, |SDF| at the nodes, and
    the number of covered surfaces whose mesh came out empty (`surfaces_unmeshed`).

    Uncovered surfaces get no columns; a covered surface without a mesh gets none either but is
    counted, so a row can tell a cell scored on three surfaces from one scored on four. With no
    surface meshed at all it raises EmptyMeshError naming each surface's reason. `resolution` is
    passed to `reconstruction.mesh`.
    """
    del observation  # geometry compares against the ground truth only
    if not reconstruction.covers:
        raise ObservationError("the reconstruction covers no surface: geometry is not applicable")
    out: dict[str, float] = {}
    cds, hds, hd95s, node_err, unmeshed = [], [], [], [], {}
    for s in reconstruction.covers:
        name = SURFACES[s]
        try:
            rec = reconstruction_mesh(reconstruction, s, resolution)
        except EmptyMeshError as exc:
            unmeshed[name] = str(exc)
            continue
        gt = shape.mesh(s)
        dist = surface_distances(rec, gt, n_points=n_points, seed=seed + s)
        out[f"cd_{name}_mm"], out[f"hd_{name}_mm"], out[f"hd95_{name}_mm"] = dist.cd, dist.hd, dist.hd95
        cds.append(dist.cd)
        hds.append(dist.hd)
        hd95s.append(dist.hd95)
        nodes = rec[0]
        truth = (reconstruction.memo(("truth_at_mesh_nodes", id(shape), s, resolution), lambda: shape.sdf(nodes, s))
                 if hasattr(reconstruction, "memo") else shape.sdf(nodes, s))
        node_err.append(np.abs(truth))
    if not cds:
        raise EmptyMeshError("; ".join(unmeshed.values()))
    out["cd_mm"] = float(np.mean(cds))
    out["hd_mm"] = float(np.mean(hds))
    out["hd95_mm"] = float(np.mean(hd95s))
    out["abs_sdf_nodes_mm"] = float(np.mean(np.concatenate(node_err)))
    out["surfaces_unmeshed"] = float(len(unmeshed))
    return out
