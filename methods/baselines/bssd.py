"""Bayesian smooth signed distance (Pujol & Chica 2025), on a regular grid instead of an octree.

Unknowns f at the grid nodes with trilinear interpolation. Likelihood per input point p_i with
outward normal n_i: f(p_i) ~ N(0, point_sigma^2) and grad f(p_i) ~ N(n_i, Sigma_i) with
Sigma_i = normal_sigma^2 n n^T + tangent_sigma^2 (I - n n^T). Prior: Gaussian with mean m (the
far field: the distance to the points' bounding box, 0 inside it) and the energy of Smooth Signed
Distance (Calakli & Taubin 2011) on f - m, exp(-alpha/2 int ||Hess (f - m)||_F^2 dV), plus a weak
ridge (mean square of f - m over the box) / prior_std^2 that makes it proper.

Why the far field: the DCT prior below reflects f - m evenly at the grid faces, so f - m is
flat there; with m = 0 the reconstruction bent back below zero near the faces and corners and
grew spurious surfaces reaching the box. SSD's own formulation (natural boundary conditions)
extends f affinely outward, which m restores: f keeps growing like a distance away from the data.

Discretisation: int ||Hess g||^2 dV ~ h^3 g^T L^2 g with L = G^T G the Neumann Laplacian of
forward differences; the mixed terms are the exact cell differences, the pure second
differences use reflecting rows at the grid faces. This prior precision Q = alpha h^3 L^2 +
I / (N prior_std^2) is diagonalised by the orthonormal DCT-II, which makes the posterior exact
and cheap by Woodbury: with J the (4P, N) rows of values and gradients at the points (each a
separable stencil),

    mean   = m + Q^-1 J^T C^-1 (y - J m),      C = S^-1 + J Q^-1 J^T   (4P x 4P, dense)
    var    = diag(Q^-1) - diag(Q^-1 J^T C^-1 J Q^-1)

diag(Q^-1) is a Kronecker-squared DCT of 1/eig(Q); the second term is a sum of squares of
4P columns, one DCT solve each. Memory O(N + P^2), cost O(P N log N + P^3). The implicit is
negative inside (outward normals) and reads approximately as a distance in mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.sparse as sp

from shapeuq.core.params import param
from shapeuq.core.registry import method

from .grid import (
    Grid, GridBaseline, GridParams, _cells, dct_matrix, dct_solve, fit_grid, in_distance_units, neumann_eigenvalues,
    trilinear_matrix,
)


@dataclass
class BSSDField:
    """Posterior mean and variance node fields (nx, ny, nz), mm and mm^2."""

    mean: np.ndarray
    var: np.ndarray | None


def point_rows(grid: Grid, points: np.ndarray):
    """The 4P rows [values; d/dx; d/dy; d/dz] of J at the points.

    Returns the separable factors (three (4P, n_e) arrays: row r of J is the outer product of
    factor[0][r], factor[1][r], factor[2][r]) and J as a sparse (4P, N) matrix in C order.
    """
    idx, t, shape = _cells(grid, points)
    p, r = len(points), np.arange(len(points))
    val, der = [], []
    for e in range(3):
        w = np.zeros((p, shape[e]))
        dw = np.zeros((p, shape[e]))
        w[r, idx[:, e]] = 1.0 - t[:, e]
        w[r, idx[:, e] + 1] = t[:, e]
        dw[r, idx[:, e]] = -1.0 / grid.h
        dw[r, idx[:, e] + 1] = 1.0 / grid.h
        val.append(w)
        der.append(dw)
    factors = [np.concatenate([der[e] if k == e + 1 else val[e] for k in range(4)]) for e in range(3)]
    j = sp.vstack([trilinear_matrix(grid, points)]
                  + [trilinear_matrix(grid, points, derivative=e) for e in range(3)]).tocsr()
    return factors, j


def likelihood_covariance(normals: np.ndarray, point_sigma: float, normal_sigma: float,
                          tangent_sigma: float) -> np.ndarray:
    """Dense S (4P, 4P) in the row order of `point_rows`: sigma_p^2 I for values, Sigma_i for gradients."""
    p = len(normals)
    nrm = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    s = np.zeros((4 * p, 4 * p))
    r = np.arange(p)
    s[r, r] = point_sigma ** 2
    outer = nrm[:, :, None] * nrm[:, None, :]
    block = normal_sigma ** 2 * outer + tangent_sigma ** 2 * (np.eye(3)[None] - outer)
    for a in range(3):
        for b in range(3):
            s[(a + 1) * p + r, (b + 1) * p + r] = block[:, a, b]
    return s


def ridge_precision(grid: Grid, prior_std: float) -> float:
    """Per-node precision of the ridge: 1 / (N prior_std^2), so that the ridge is the mean square
    of f - m over the box divided by prior_std^2 (a constant offset has std prior_std whatever
    the grid size; a per-node 1/prior_std^2 grew N-fold with the grid and flattened f)."""
    return 1.0 / (grid.size * prior_std ** 2)


def prior_eigenvalues(grid: Grid, smoothness: float, prior_std: float) -> np.ndarray:
    """Eigenvalues (nx, ny, nz) of Q = alpha h^3 L^2 + ridge I in the DCT-II basis."""
    lam = neumann_eigenvalues(grid)
    return smoothness * grid.h ** 3 * lam ** 2 + ridge_precision(grid, prior_std)


def far_field(grid: Grid, points: np.ndarray) -> np.ndarray:
    """The prior mean m (nx, ny, nz): the distance (mm) to the points' bounding box, 0 inside it.

    Positive where no observed surface is, with slope 1 outward like a distance, and neutral over
    the data, so inside the box the prior is SSD's while outside f grows instead of bending back.
    """
    pts = np.asarray(points, dtype=np.float64)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    x = grid.nodes()
    out = np.maximum(lo - x, 0.0) + np.maximum(x - hi, 0.0)
    return np.linalg.norm(out, axis=1).reshape(grid.shape)


def prior_variance(grid: Grid, q_eig: np.ndarray) -> np.ndarray:
    """diag(Q^-1) = (V o V) (x) (V o V) (x) (V o V) applied to 1/eig(Q), exactly."""
    v2 = [dct_matrix(n) ** 2 for n in grid.shape]
    return np.einsum("ia,jb,kc,abc->ijk", v2[0], v2[1], v2[2], 1.0 / q_eig, optimize=True)


def bssd(points: np.ndarray, normals: np.ndarray, grid: Grid, *, point_sigma: float,
         normal_sigma: float, tangent_sigma: float, smoothness: float, prior_std: float,
         variance: bool = True, workers: int = 1, batch: int = 32) -> BSSDField:
    """BSSD posterior mean (and per-node variance) on the nodes of `grid` (points in mm)."""
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    p = len(pts)
    factors, j = point_rows(grid, pts)
    vb = [dct_matrix(n) for n in grid.shape]
    alphas = [factors[e] @ vb[e] for e in range(3)]  # DCT coefficients of each row, per axis
    q_eig = prior_eigenvalues(grid, smoothness, prior_std)
    k = np.zeros((4 * p, 4 * p))
    for lo in range(0, 4 * p, batch):
        sl = slice(lo, lo + batch)
        coef = np.einsum("ra,rb,rc->rabc", alphas[0][sl], alphas[1][sl], alphas[2][sl]) / q_eig
        z = scipy.fft.idctn(coef, type=2, norm="ortho", axes=(1, 2, 3), workers=workers)
        k[:, sl] = j @ z.reshape(len(z), -1).T
    k = 0.5 * (k + k.T)
    c = likelihood_covariance(nrm, point_sigma, normal_sigma, tangent_sigma) + k
    chol = scipy.linalg.cho_factor(c, lower=True)
    # prior mean m (the far field); the posterior mean is m + Q^-1 J^T C^-1 (y - J m)
    mu0 = far_field(grid, pts)
    y = np.concatenate([np.zeros(p), nrm[:, 0], nrm[:, 1], nrm[:, 2]]) - j @ mu0.reshape(-1)
    beta = scipy.linalg.cho_solve(chol, y)
    mean = mu0 + dct_solve((j.T @ beta).reshape(grid.shape), q_eig, workers=workers)
    var = None
    if variance:
        # diag(Q^-1 J^T C^-1 J Q^-1) = sum_k (Q^-1 J^T Lc^-T e_k)^2, on the nodes J touches
        lc = np.tril(chol[0])
        touched = np.unique(j.indices)
        m = scipy.linalg.solve_triangular(lc, j[:, touched].toarray(), lower=True).T  # (T, 4P)
        red = np.zeros(grid.shape)
        for lo in range(0, 4 * p, batch):
            blk = m[:, lo:lo + batch]
            rhs = np.zeros((blk.shape[1], grid.size))
            rhs[:, touched] = blk.T
            z = dct_solve(rhs.reshape((-1,) + grid.shape), q_eig, workers=workers)
            red += np.einsum("rabc,rabc->abc", z, z)
        var = np.maximum(prior_variance(grid, q_eig) - red, 0.0)
    return BSSDField(mean=mean, var=var)


def bssd_dense(points: np.ndarray, normals: np.ndarray, grid: Grid, *, point_sigma: float,
               normal_sigma: float, tangent_sigma: float, smoothness: float,
               prior_std: float) -> BSSDField:
    """The same posterior by one dense inverse of A = Q + J^T S^-1 J (tiny grids; a test reference).

    Q is assembled here from the difference matrices, not from the DCT; mean = m + A^-1 J^T S^-1 (y - J m).
    """
    from .spsr import _gradient_matrix

    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    p = len(pts)
    g, _ = _gradient_matrix(grid)
    lap = (g.T @ g).toarray()
    ridge = 1.0 / (grid.size * prior_std ** 2)
    q = smoothness * grid.h ** 3 * lap @ lap + ridge * np.eye(grid.size)
    _, j = point_rows(grid, pts)
    jd = j.toarray()
    s_inv = np.linalg.inv(likelihood_covariance(nrm, point_sigma, normal_sigma, tangent_sigma))
    y = np.concatenate([np.zeros(p), nrm[:, 0], nrm[:, 1], nrm[:, 2]])
    a = q + jd.T @ s_inv @ jd
    cov = np.linalg.inv(a)
    m = far_field(grid, pts).reshape(-1)
    mean = (m + cov @ (jd.T @ (s_inv @ (y - jd @ m)))).reshape(grid.shape)
    return BSSDField(mean=mean, var=np.diag(cov).reshape(grid.shape))


@method("bssd")
class BSSD(GridBaseline):
    """Bayesian smooth signed distance (Pujol & Chica 2025) on a regular grid, each surface separately.

    Needs oriented normals (no atlas). Returns the Gaussian posterior of an SDF-like implicit (mm)
    on a grid fitted to each observed surface's points (`grid`^3 nodes, `margin` x extent padding).
    Hyper-parameters: `point_sigma` (mm) std of f at the points; `normal_sigma` and
    `tangent_sigma` the stds of grad f along and across the given normal; `smoothness` the
    Hessian-energy precision alpha in units of 1/extent (alpha = smoothness / extent, which keeps
    the balance of prior and data independent of the shape's size); `prior_scale` the weak ridge
    std of f - m (root mean square over the box) in units of the extent; m is `far_field`.
    Defaults keep the mean |grad f| at the points in the authors' recommended [0.9, 0.98] on
    typical clouds (reported as `grad_norm_*` in the diagnostics).
    `units="distance"` (method `bssd-dist`) divides mean and std by |grad mean|.
    Cost per surface: O(P N log N + P^3) time and O(N + P^2) memory (about 30 s and 0.6 GB at
    64^3 with 200 points, one core).
    """

    @dataclass(frozen=True)
    class Params(GridParams):
        point_sigma: float = param(0.5, above=0.0)
        normal_sigma: float = param(0.1, above=0.0)
        tangent_sigma: float = param(0.3, above=0.0)
        smoothness: float = param(60.0, above=0.0)
        prior_scale: float = param(1.0, above=0.0)

    version = "2"

    def solve(self, pts: np.ndarray, nrm: np.ndarray, workers: int):
        prm = self.params
        extent = float(np.ptp(pts, axis=0).max())
        grid = fit_grid(pts, prm.grid, prm.margin)
        fld = bssd(pts, nrm, grid, point_sigma=prm.point_sigma, normal_sigma=prm.normal_sigma,
                   tangent_sigma=prm.tangent_sigma, smoothness=prm.smoothness / extent,
                   prior_std=prm.prior_scale * extent, workers=workers)
        return grid, fld.mean, np.sqrt(fld.var)


@method("bssd-dist")
class BSSDDistance(BSSD):
    """BSSD scored in distance units: mean and std divided by |grad mean| (mm)."""

    Params = in_distance_units(BSSD.Params)
