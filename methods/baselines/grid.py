"""The regular grid shared by the grid baselines (SPSR, BSSD).

Fields live on the nodes of a uniform grid, stored as (nx, ny, nz) arrays with axis 0 along x
(numpy C order: z fastest when flattened; gpytoolbox flattens with x fastest, i.e. order="F").
This module holds what both baselines need: fitting a grid to points with a margin, trilinear
interpolation (values and gradients, as sparse matrices), the Neumann grid Laplacian
`L = G^T G` of forward differences and its exact solver by the orthonormal DCT-II, marching
cubes of the mean with the rule of which components the data supports (`claimed_surface`),
`GridReconstruction`, the Reconstruction of per-surface mean/std fields, and what the baselines
share as methods (their parameters, the per-surface fit loop and its diagnostics).
"""

from __future__ import annotations

import abc
import dataclasses
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.fft
import scipy.sparse as sp

from shapeuq.core.params import param
from shapeuq.core.types import SURFACES, Context, Method, Observation, ObservationError, Predictive, Reconstruction

UNITS = ("implicit", "distance")


@dataclass(frozen=True)
class Grid:
    """A uniform grid: `shape` nodes per axis, spacing `h` (mm), first node at `corner` (mm)."""

    corner: tuple[float, float, float]
    h: float
    shape: tuple[int, int, int]

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.corner) + self.h * (np.asarray(self.shape) - 1)

    def axis(self, e: int, staggered: bool = False) -> np.ndarray:
        """Node coordinates along axis e (mm); cell midpoints when `staggered`."""
        n = self.shape[e] - (1 if staggered else 0)
        return self.corner[e] + self.h * (np.arange(n) + (0.5 if staggered else 0.0))

    def nodes(self) -> np.ndarray:
        """All node coordinates (N, 3) in C order (matching `field.reshape(-1)`)."""
        axes = np.meshgrid(*(self.axis(e) for e in range(3)), indexing="ij")
        return np.stack([a.reshape(-1) for a in axes], axis=1)


def fit_grid(points: np.ndarray, n: int, margin: float) -> Grid:
    """A cubic grid of n^3 nodes around `points`, padded by `margin` x the largest extent per side.

    The same spacing on all axes keeps the Laplacian isotropic; the box is centred on the points.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        raise ValueError("cannot fit a grid to zero points")
    if n < 4:
        raise ValueError(f"grid size must be at least 4 nodes per axis, got {n}")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    extent = float(np.max(hi - lo))
    if extent <= 0:
        raise ValueError("the points of a surface span no volume; cannot fit a grid to them")
    side = extent * (1.0 + 2.0 * margin)
    h = side / (n - 1)
    corner = 0.5 * (lo + hi) - 0.5 * side
    return Grid(corner=tuple(float(c) for c in corner), h=float(h), shape=(n, n, n))


def _cells(grid: Grid, points: np.ndarray, staggered_axis: int | None = None):
    """Cell index (K, 3) and local coordinates in [0, 1] (K, 3); points are clamped into the box."""
    shape = np.asarray(grid.shape)
    corner = np.asarray(grid.corner, dtype=np.float64).copy()
    if staggered_axis is not None:
        shape = shape.copy()
        shape[staggered_axis] -= 1
        corner[staggered_axis] += 0.5 * grid.h
    u = (points - corner) / grid.h
    u = np.clip(u, 0.0, shape - 1.0)
    idx = np.minimum(np.floor(u).astype(np.int64), shape - 2)
    return idx, u - idx, tuple(int(s) for s in shape)


def trilinear_matrix(grid: Grid, points: np.ndarray, derivative: int | None = None) -> sp.csr_matrix:
    """Sparse (K, N) matrix of trilinear weights at `points` (clamped into the grid).

    With `derivative=e` the rows give d/dx_e of the trilinear interpolant instead (per mm).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    idx, t, shape = _cells(grid, pts)
    rows, cols, vals = [], [], []
    k = np.arange(len(pts))
    for corner in np.ndindex(2, 2, 2):
        w = np.ones(len(pts))
        for e, c in enumerate(corner):
            if derivative == e:
                w = w * ((1.0 if c else -1.0) / grid.h)
            else:
                w = w * (t[:, e] if c else 1.0 - t[:, e])
        flat = np.ravel_multi_index(tuple(idx[:, e] + corner[e] for e in range(3)), shape)
        rows.append(k)
        cols.append(flat)
        vals.append(w)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(len(pts), grid.size))


def interpolate(grid: Grid, field: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of a node field (nx, ny, nz) at points (K, 3) mm."""
    return trilinear_matrix(grid, points) @ np.asarray(field, dtype=np.float64).reshape(-1)


def interpolate_gradient(grid: Grid, field: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Gradient (K, 3) of the trilinear interpolant of a node field at points (per mm)."""
    f = np.asarray(field, dtype=np.float64).reshape(-1)
    return np.stack([trilinear_matrix(grid, points, derivative=e) @ f for e in range(3)], axis=1)


def difference_matrix(n: int, h: float) -> np.ndarray:
    """Dense (n-1, n) forward-difference matrix along one axis (per mm)."""
    d = np.zeros((n - 1, n))
    i = np.arange(n - 1)
    d[i, i] = -1.0 / h
    d[i, i + 1] = 1.0 / h
    return d


def neumann_eigenvalues_1d(n: int, h: float) -> np.ndarray:
    """Eigenvalues (n,) of the 1D Neumann Laplacian D^T D (forward differences, spacing h) in the DCT-II basis."""
    return 4.0 / h ** 2 * np.sin(np.pi * np.arange(n) / (2 * n)) ** 2


def neumann_eigenvalues(grid: Grid) -> np.ndarray:
    """Eigenvalues (nx, ny, nz) of L = G^T G (forward differences) in the DCT-II basis."""
    lam = [neumann_eigenvalues_1d(n, grid.h) for n in grid.shape]
    return lam[0][:, None, None] + lam[1][None, :, None] + lam[2][None, None, :]


def dct_matrix(n: int) -> np.ndarray:
    """Orthonormal DCT-II basis V (n, n): columns are the 1D Neumann Laplacian's eigenvectors."""
    return scipy.fft.idct(np.eye(n), type=2, norm="ortho", axis=0)


def dct3(x: np.ndarray, inverse: bool = False, workers: int = 1) -> np.ndarray:
    """Orthonormal DCT-II (V^T x) or its inverse (V x) over the last three axes."""
    fn = scipy.fft.idctn if inverse else scipy.fft.dctn
    return fn(x, type=2, norm="ortho", axes=(-3, -2, -1), workers=workers)


def dct_solve(rhs: np.ndarray, eigenvalues: np.ndarray, workers: int = 1) -> np.ndarray:
    """Solve M x = rhs for the DCT-diagonal operator M = V diag(eigenvalues) V^T (batched on axis 0)."""
    return dct3(dct3(rhs, workers=workers) / eigenvalues, inverse=True, workers=workers)


def forward_difference_adjoint(v: np.ndarray, axis: int, h: float) -> np.ndarray:
    """G_axis^T v for v on the staggered grid of axis (G_axis f = np.diff(f, axis) / h): minus a divergence."""
    pad = [(0, 0)] * v.ndim
    pad[axis] = (1, 1)
    return -np.diff(np.pad(v, pad), axis=axis) / h


def marching_cubes(grid: Grid, field: np.ndarray, resolution: int | None = None,
                   level: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Zero level set of a node field as (vertices (V, 3) mm, faces (F, 3)).

    With `resolution` the field is first resampled trilinearly (the predictive's interpolant) to
    that many nodes per axis. A field with no sign change gives an empty mesh.
    """
    from skimage import measure

    f = np.asarray(field, dtype=np.float64).reshape(grid.shape)
    h = np.full(3, grid.h)
    if resolution is not None and resolution != grid.shape[0]:
        if resolution < 2:
            raise ValueError(f"mesh resolution must be at least 2, got {resolution}")
        axes = [np.linspace(grid.corner[e], grid.upper[e], resolution) for e in range(3)]
        mesh = np.stack([a.reshape(-1) for a in np.meshgrid(*axes, indexing="ij")], axis=1)
        f = interpolate(grid, f, mesh).reshape((resolution,) * 3)
        h = (grid.upper - np.asarray(grid.corner)) / (resolution - 1)
    if not (f.min() < level < f.max()):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    verts, faces, _, _ = measure.marching_cubes(f, level=level, spacing=tuple(h))
    return verts + np.asarray(grid.corner), faces.astype(np.int64)


def mesh_components(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """Connected-component label (V,) of each vertex of a triangle mesh (shared vertices connect)."""
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    adj = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices))
    return connected_components(adj, directed=False)[1]


NEAR_DATA_CELLS = 2.0
NEAR_DATA_EXTENT = 0.1


def near_data_tolerance(grid: Grid, points: np.ndarray) -> float:
    """Largest distance (mm) from the data at which a mesh component still counts as observed:
    max(2 grid cells, 10 % of the points' largest extent)."""
    extent = float(np.ptp(np.asarray(points).reshape(-1, 3), axis=0).max())
    return max(NEAR_DATA_CELLS * grid.h, NEAR_DATA_EXTENT * extent)


def claimed_surface(vertices: np.ndarray, faces: np.ndarray, grid: Grid, points: np.ndarray,
                    tolerance: float | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """The part of a level-set mesh that the data supports: the components that neither touch
    the grid box (an open level set, cut by the box) nor stay farther than `tolerance` mm
    (default `near_data_tolerance`) from every observed point (a blob the data never saw).

    Returns (vertices, faces, note): note says what was dropped ("" if nothing). When nothing is
    left the mesh is empty, as for a level set that was not found (the metrics report it).
    """
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return v, f, ""
    tol = near_data_tolerance(grid, points) if tolerance is None else float(tolerance)
    label = mesh_components(len(v), f)
    n = int(label.max()) + 1
    eps = 1e-6 * grid.h
    on_box = np.any((v <= np.asarray(grid.corner) + eps) | (v >= grid.upper - eps), axis=1)
    touches = np.bincount(label, weights=on_box, minlength=n) > 0
    dist = cKDTree(np.asarray(points, dtype=np.float64).reshape(-1, 3)).query(v)[0]
    closest = np.full(n, np.inf)
    np.minimum.at(closest, label, dist)
    far = ~touches & (closest > tol)
    keep = ~touches & ~far
    why = []
    if touches.any():
        why.append(f"{int(touches.sum())} of {n} components reach the grid box (open level set)")
    if far.any():
        why.append(f"{int(far.sum())} of {n} lie farther than {tol:.1f} mm from every observed point")
    note = "; ".join(why)
    if not keep.any():
        note += "; no surface left (more points on this surface or a larger grid margin may close it)"
    vmask = keep[label]
    fmask = vmask[f[:, 0]]
    new_index = np.cumsum(vmask) - 1
    return v[vmask], new_index[f[fmask]], note


@dataclass
class SurfaceField:
    """One reconstructed surface: its grid, mean and std node fields (raw implicit units) and the
    observed points it was fitted to (the mesh keeps only what they support)."""

    grid: Grid
    mean: np.ndarray
    std: np.ndarray
    points: np.ndarray | None = None


class GridReconstruction(Reconstruction):
    """Per-surface Gaussian fields on grids; the predictive interpolates mean and std trilinearly.

    `units="implicit"` returns the raw implicit and its std (what the baselines' papers score);
    `units="distance"` divides both by |grad mean| at the query point, so that they read as mm
    (neither implicit is a distance). `in_units(u)` gives the same fields in the other units.
    Surfaces without a field are not covered. The mesh is marching cubes of the mean reduced to
    `claimed_surface` (no component touching the grid box or far from every observed point), so
    that the geometry and the mesh-node calibration see only surfaces the method claims.
    """

    def __init__(self, fields: dict[int, SurfaceField], units: str = "implicit",
                 diagnostics: dict | None = None, artifacts: dict | None = None):
        if units not in UNITS:
            raise ValueError(f"units must be one of {UNITS}, got {units!r}")
        super().__init__(covers=tuple(fields), diagnostics=diagnostics, artifacts=artifacts)
        self.fields = fields
        self.units = units

    def in_units(self, units: str) -> GridReconstruction:
        """The same reconstruction with its predictive in other units (fields are shared)."""
        return GridReconstruction(self.fields, units, self.diagnostics, self.artifacts)

    def _predictive(self, points: np.ndarray, surface: int) -> Predictive:
        fld = self.fields[surface]
        mean = interpolate(fld.grid, fld.mean, points)
        std = np.maximum(interpolate(fld.grid, fld.std, points), 0.0)
        if self.units == "distance":
            g = np.linalg.norm(interpolate_gradient(fld.grid, fld.mean, points), axis=1)
            g = np.maximum(g, 1e-12)
            mean, std = mean / g, std / g
        return Predictive(mean=mean, std=std)

    def _mesh(self, surface: int, resolution: int | None) -> tuple[np.ndarray, np.ndarray]:
        fld = self.fields[surface]
        v, f = marching_cubes(fld.grid, fld.mean, resolution)
        if fld.points is None:
            return v, f
        v, f, note = claimed_surface(v, f, fld.grid, fld.points)
        if note:
            self.diagnostics[f"mesh_dropped_{SURFACES[surface]}"] = note
        return v, f

    def __repr__(self) -> str:
        names = ", ".join(SURFACES[s] for s in self.covers)
        return f"GridReconstruction(covers=[{names}], units={self.units!r})"


MIN_POINTS = 4


def oriented_surfaces(observation) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], list[str]]:
    """([(surface, points, unit normals)] of every observed surface with at least MIN_POINTS points,
    names of the surfaces skipped for too few); a zero or non-finite normal is an error naming its surface."""
    out, skipped = [], []
    for s in observation.surfaces_present:
        mask = observation.on(s)
        if mask.sum() < MIN_POINTS:
            skipped.append(SURFACES[s])
            continue
        nrm = observation.normals[mask]
        norm = np.linalg.norm(nrm, axis=1, keepdims=True)
        if np.any(norm <= 0) or not np.all(np.isfinite(nrm)):
            raise ValueError(f"surface {SURFACES[s]}: some normals are zero or not finite; "
                             "every point needs an oriented normal")
        out.append((s, observation.points[mask], nrm / norm))
    return out, skipped


def fit_each_surface(observation, fit: Callable[[np.ndarray, np.ndarray], Any]) -> tuple[dict[int, Any], dict]:
    """Run `fit(points, unit_normals)` on each observed surface with at least MIN_POINTS points.

    Returns (result per surface, diagnostics): the fit time per surface (`fit_s_<surface>`) and the
    surfaces not covered for too few points (`not_covered_few_points`).
    """
    results: dict[int, Any] = {}
    diag: dict[str, float | str] = {}
    surfaces, skipped = oriented_surfaces(observation)
    for s, pts, unit_normals in surfaces:
        t0 = time.perf_counter()
        results[s] = fit(pts, unit_normals)
        diag[f"fit_s_{SURFACES[s]}"] = time.perf_counter() - t0
    if skipped:
        diag["not_covered_few_points"] = ",".join(skipped)
    return results, diag


def reconstruct_surfaces(observation, solve, *, units: str) -> GridReconstruction:
    """Run `solve(points, unit_normals) -> (grid, mean, std)` on each observed surface separately.

    Surfaces with fewer than MIN_POINTS points are not covered (listed in `diagnostics`).
    Diagnostics: per-surface fit time, grid spacing and mean |grad mean| at the input points, and their mean.
    """
    solved, diag = fit_each_surface(observation, lambda pts, nrm: (pts, *solve(pts, nrm)))
    fields = {s: SurfaceField(grid=grid, mean=mean, std=std, points=pts)
              for s, (pts, grid, mean, std) in solved.items()}
    for s, fld in fields.items():
        name = SURFACES[s]
        grad = np.linalg.norm(interpolate_gradient(fld.grid, fld.mean, fld.points), axis=1)
        diag[f"grad_norm_{name}"] = float(np.mean(grad))
        diag[f"grid_h_mm_{name}"] = fld.grid.h
    if fields:
        diag["grad_norm_mean"] = float(np.mean([diag[f"grad_norm_{SURFACES[s]}"] for s in fields]))
    return GridReconstruction(fields, units=units, diagnostics=diag)


@dataclass(frozen=True)
class MeshGridParams:
    """The grid a surface is meshed on: `grid`^3 nodes around its points, `margin` x their extent per side."""

    grid: int = param(64, minimum=8, doc="nodes per axis")
    margin: float = param(0.2, above=0.0, doc="a fraction of the point cloud's extent")


@dataclass(frozen=True)
class GridParams(MeshGridParams):
    """The grid baselines' shared parameters: the grid and the units their predictive reads in."""

    units: str = param("implicit", choices=UNITS)


def in_distance_units(params: type) -> type:
    """`params` with `units` defaulting to "distance": the Params of the `-dist` variants."""
    variant = dataclasses.make_dataclass("Params", [("units", str, "distance")], bases=(params,), frozen=True)
    variant.__module__ = params.__module__
    return variant


class SurfaceBaseline(Method):
    """Base of the baselines that reconstruct each observed surface from its own oriented points
    (SPSR, BSSD, GeoSPSR): they need normals and at least MIN_POINTS points on some surface."""

    needs = frozenset({"normals"})

    def check(self, observation: Observation, context: Context) -> None:
        super().check(observation, context)
        if not any(observation.on(s).sum() >= MIN_POINTS for s in observation.surfaces_present):
            raise ObservationError(f"method {self.name!r} reconstructs a surface from at least {MIN_POINTS} "
                                   "of its points; no surface has that many: give more points")


class GridBaseline(SurfaceBaseline):
    """SPSR and BSSD: `solve` fits one surface's fields on a grid; `fit` runs it on every surface."""

    @abc.abstractmethod
    def solve(self, points: np.ndarray, unit_normals: np.ndarray, workers: int) -> tuple[Grid, np.ndarray, np.ndarray]:
        """(grid, mean, std) node fields of one surface's implicit from its points (mm) and unit normals."""

    def fit(self, observation: Observation, context: Context) -> GridReconstruction:
        workers = max(1, context.threads)
        return reconstruct_surfaces(observation, lambda pts, nrm: self.solve(pts, nrm, workers),
                                    units=self.params.units)
