"""Stochastic Poisson surface reconstruction (Sellán & Jacobson 2022), on a regular grid.

A Gaussian process over the normal field with the compactly supported kernel of Kazhdan et al.
(product of cubic B-splines, sigma = 1.5 cells), evaluated on the three staggered grids of the
gradient components, with the lumped (diagonal) point covariance "sampling density + sigma_n^2";
the mean implicit solves (L + eps I) f = G^T v for the GP mean field v and is shifted so that
its mean over the input points is zero; the variance is

    diag((L + eps I)^-1 G^T Sigma_v G (L + eps I)^-1),  Sigma_v = sigma^2 (K1 - K2^T D^-1 K2),

shifted like the reference (gpytoolbox) so that its minimum is sigma_n^2 + eps (the lumped
covariance is not guaranteed positive semi-definite). The implicit is negative inside (for
outward normals), like the suite's SDF, so no sign flip is needed.

Scalable variance (`variance="scalable"`, the default): L = G^T G is the Neumann Laplacian,
diagonalised exactly by the orthonormal DCT-II. The K2 part is a sum over the 3P point columns
of (L + eps I)^-1 G^T K2^T e_p / sqrt(D_p), each a separable stencil, so each column costs one
inverse DCT. The prior part K1 is separable per axis; with 1/x written as an exponential sum
(sinc quadrature of 1/x = int exp(s - e^s x) ds, relative error < 1e-8 on the spectrum) every
term of (L+eps I)^-1 becomes a Kronecker product and the diagonal is a sum of rank-one tensors
built from 1D matrices. No O(N^2) object is formed; memory is O(N) and the cost
O(P N log N + R^2 N) for R ~ 60 exponential terms. `variance="exact"` forms the dense
covariance (tiny grids only) and is what the tests compare against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
from scipy.ndimage import gaussian_filter

from shapeuq.core.params import param
from shapeuq.core.registry import method

from .grid import (
    Grid, GridBaseline, GridParams, dct_matrix, dct_solve, difference_matrix, fit_grid, forward_difference_adjoint,
    in_distance_units, neumann_eigenvalues, neumann_eigenvalues_1d, trilinear_matrix,
)

EPS = 1e-6  # the reference's regulariser of the Laplacian's constant null space
EXACT_MAX_NODES = 16 ** 3


def bspline3(x: np.ndarray) -> np.ndarray:
    """Cubic B-spline in units of its scale (support |x| < 2), gpytoolbox's n=3 factor."""
    a = np.abs(x)
    inner = (3 * a ** 3 - 6 * a ** 2 + 4) / 6.0
    outer = (2 - a) ** 3 / 6.0
    return np.where(a < 1, inner, np.where(a <= 2, outer, 0.0))


def kernel_1d(a: np.ndarray, b: np.ndarray, scale: float) -> np.ndarray:
    """1D kernel factor matrix b3((a_i - b_j)/scale)/scale; the 3D kernel is the product over axes."""
    return bspline3((np.asarray(a)[:, None] - np.asarray(b)[None, :]) / scale) / scale


@dataclass
class SPSRField:
    """Mean and variance node fields (nx, ny, nz) of the implicit."""

    mean: np.ndarray
    var: np.ndarray | None


def sampling_density(grid: Grid, points: np.ndarray) -> np.ndarray:
    """The reference's density estimate: splat to the dual grid / h^3, blur 3 cells, interpolate back."""
    dual = Grid(corner=tuple(np.asarray(grid.corner) - 0.5 * grid.h), h=grid.h,
                shape=tuple(s + 1 for s in grid.shape))
    w = trilinear_matrix(dual, points)
    image = (w.T @ np.ones(len(points))) / grid.h ** 3
    blurred = gaussian_filter(image.reshape(dual.shape), sigma=3)
    return w @ blurred.reshape(-1)


def _axis_coords(grid: Grid, d: int, e: int) -> np.ndarray:
    """Coordinates along axis e of the staggered grid of gradient component d."""
    return grid.axis(e, staggered=(e == d))


def spsr(points: np.ndarray, normals: np.ndarray, grid: Grid, *, sigma: float = 0.05,
         sigma_n: float = 0.0, variance: str | None = "scalable", workers: int = 1,
         batch: int = 32) -> SPSRField:
    """SPSR mean (and variance) of the implicit on the nodes of `grid` (same units as points).

    `variance`: None (mean only), "scalable" (DCT + exponential sums, O(N) memory) or
    "exact" (dense, grids of at most 16^3 nodes).
    """
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    if variance not in (None, "scalable", "exact"):
        raise ValueError(f"variance must be None, 'scalable' or 'exact', got {variance!r}")
    if variance == "exact" and grid.size > EXACT_MAX_NODES:
        raise ValueError(
            f"exact SPSR variance needs a dense {grid.size}x{grid.size} covariance; use a grid of at "
            f"most {EXACT_MAX_NODES} nodes or variance='scalable'")
    h, scale = grid.h, 1.5 * grid.h
    dens = sampling_density(grid, pts)
    dinv = 1.0 / (dens + sigma_n ** 2)
    lam = neumann_eigenvalues(grid) + EPS
    # 1D kernel factors of K2 per component d and axis e: (P, n_e(d))
    k2 = [[kernel_1d(pts[:, e], _axis_coords(grid, d, e), scale) for e in range(3)] for d in range(3)]
    rhs = np.zeros(grid.shape)
    for d in range(3):
        kx, ky, kz = k2[d]
        w = nrm[:, d] * dinv
        v = np.einsum("p,pa,pb,pc->abc", w, kx, ky, kz, optimize=True)
        rhs += forward_difference_adjoint(v, d, h)
    mean = dct_solve(rhs, lam, workers=workers)
    mean -= np.mean(trilinear_matrix(grid, pts) @ mean.reshape(-1))
    var = None
    if variance == "exact":
        var = _variance_exact(grid, k2, dinv, sigma)
    elif variance == "scalable":
        var = _variance_scalable(grid, k2, dinv, sigma, lam, workers, batch)
    if var is not None:
        var = var - var.min() + sigma_n ** 2 + EPS
    return SPSRField(mean=mean, var=var)


def _gradient_matrix(grid: Grid):
    """Sparse G (stacked staggered components, C order) for the dense reference path."""
    import scipy.sparse as sp

    blocks = []
    for d in range(3):
        mats = [sp.identity(n) if e != d else sp.csr_matrix(difference_matrix(n, grid.h))
                for e, n in enumerate(grid.shape)]
        blocks.append(sp.kron(sp.kron(mats[0], mats[1]), mats[2]))
    return sp.vstack(blocks).tocsr(), [b.shape[0] for b in blocks]


def _variance_exact(grid: Grid, k2, dinv: np.ndarray, sigma: float) -> np.ndarray:
    """Dense diag(A^-1 G^T Sigma_v G A^-1) with A = L + eps I (a direct, small-grid reference)."""
    g, sizes = _gradient_matrix(grid)
    scale = 1.5 * grid.h
    blocks = []
    for d in range(3):
        f = [kernel_1d(_axis_coords(grid, d, e), _axis_coords(grid, d, e), scale) for e in range(3)]
        k1 = np.kron(np.kron(f[0], f[1]), f[2])
        kx, ky, kz = k2[d]
        k2d = np.einsum("pa,pb,pc->pabc", kx, ky, kz).reshape(len(dinv), -1)
        blocks.append(k1 - k2d.T @ (dinv[:, None] * k2d))
    cov_v = sigma ** 2 * _block_diag(blocks)
    a = (g.T @ g).toarray() + EPS * np.eye(grid.size)
    c = g.T @ (g.T @ cov_v).T  # G^T Sigma G (Sigma symmetric)
    x = np.linalg.solve(a, c)
    cov = np.linalg.solve(a, x.T)
    return np.diag(cov).reshape(grid.shape)


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        out[i:i + b.shape[0], i:i + b.shape[0]] = b
        i += b.shape[0]
    return out


def exponential_sum(x_min: float, x_max: float, step: float = 0.5, tol: float = 1e-10):
    """Nodes t_j and weights w_j with sum_j w_j exp(-t_j x) ~= 1/x on [x_min, x_max].

    Trapezoidal (sinc) quadrature of 1/x = int exp(s - e^s x) ds; the truncation bounds make
    each tail below `tol` relatively and the step makes the discretisation error ~exp(-pi^2/step).
    """
    s_lo = np.log(tol / x_max)
    s_hi = np.log(np.log(1.0 / tol) / x_min)
    s = np.arange(s_lo, s_hi + step, step)
    t = np.exp(s)
    return t, step * t


def _variance_scalable(grid: Grid, k2, dinv: np.ndarray, sigma: float, lam: np.ndarray,
                       workers: int, batch: int) -> np.ndarray:
    """diag(A^-1 G^T Sigma_v G A^-1) without forming any N x N matrix (see the module docstring)."""
    h, scale = grid.h, 1.5 * grid.h
    n = grid.shape
    vb = [dct_matrix(m) for m in n]
    mu = [neumann_eigenvalues_1d(m, h) for m in n]
    x_min = min(m[1] for m in mu) + EPS
    x_max = sum(m.max() for m in mu) + EPS
    t, w = exponential_sum(x_min, x_max)
    w = w * np.exp(-t * EPS)
    iu, ju = np.triu_indices(len(t))
    pair_w = w[iu] * w[ju] * np.where(iu == ju, 1.0, 2.0)
    # prior part: sum_d sum_{j<=l} w_j w_l (x) diag(F_je M_e F_le), F_je = V_e exp(-t_j mu_e) V_e^T
    t1 = np.zeros(grid.shape)
    for d in range(3):
        diags = []
        for e in range(3):
            c = _axis_coords(grid, d, e)
            m_e = kernel_1d(c, c, scale)
            if e == d:
                dm = difference_matrix(n[e], h)
                m_e = dm.T @ m_e @ dm
            x = vb[e][None, :, :] * np.exp(-t[:, None] * mu[e][None, :])[:, None, :]  # X_j = V E_j
            b = vb[e].T @ m_e @ vb[e]
            y = x @ b  # Y_j = X_j B
            cjl = np.einsum("jib,lib->jli", y, x)  # diag(X_j B X_l^T)
            diags.append(cjl[iu, ju])  # (pairs, n_e)
        cx, cy, cz = diags
        for lo in range(0, len(pair_w), 512):
            sl = slice(lo, lo + 512)
            xy = (pair_w[sl, None, None] * cx[sl, :, None] * cy[sl, None, :]).reshape(len(cx[sl]), -1)
            t1 += (xy.T @ cz[sl]).reshape(grid.shape)
    # data part: sum over the 3P separable point columns, one inverse DCT each
    t2 = np.zeros(grid.shape)
    for d in range(3):
        alphas = []
        for e in range(3):
            a = k2[d][e]
            if e == d:
                a = a @ difference_matrix(n[e], h)  # (D^T k)^T per point
            alphas.append((a @ vb[e]) * np.sqrt(dinv)[:, None] if e == 0 else a @ vb[e])
        for lo in range(0, len(dinv), batch):
            sl = slice(lo, lo + batch)
            coef = np.einsum("pa,pb,pc->pabc", alphas[0][sl], alphas[1][sl], alphas[2][sl]) / lam
            cols = scipy.fft.idctn(coef, type=2, norm="ortho", axes=(1, 2, 3), workers=workers)
            t2 += np.einsum("pabc,pabc->abc", cols, cols)
    return sigma ** 2 * (t1 - t2)


@method("spsr")
class SPSR(GridBaseline):
    """Stochastic Poisson surface reconstruction (Sellán & Jacobson 2022), each surface separately.

    Needs oriented normals (no atlas). Returns Gaussian mean/std fields of the SPSR implicit on a
    grid fitted to each observed surface's points (`grid`^3 nodes, `margin` x the extent of
    padding per side); the predictive interpolates them trilinearly and the mesh is marching cubes
    of the mean. Points are normalised to unit extent first (the reference's scale), so `sigma`
    and `sigma_n` are the reference's parameters: `sigma` the GP's global std, `sigma_n` the
    normal noise added to the lumped covariance. `units="implicit"` scores the raw implicit (as the
    paper does); `units="distance"` (method `spsr-dist`) divides mean and std by |grad mean|.
    Cost per surface: O(N log N (3P + 1) + 3600 N) time and O(N) memory for N = grid^3 nodes and
    P points (about 10 s and 0.5 GB at 64^3 with 400 points, one core).
    """

    @dataclass(frozen=True)
    class Params(GridParams):
        sigma: float = param(0.05, above=0.0, doc="the GP's global std")
        sigma_n: float = param(0.0, minimum=0.0, doc="the normals' noise std")
        variance: str = param("scalable", choices=("scalable", "exact"))

    version = "2"

    def solve(self, pts: np.ndarray, nrm: np.ndarray, workers: int):
        prm = self.params
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        extent = float(np.ptp(pts, axis=0).max())
        unit = fit_grid((pts - centre) / extent, prm.grid, prm.margin)
        fld = spsr((pts - centre) / extent, nrm, unit, sigma=prm.sigma, sigma_n=prm.sigma_n,
                   variance=prm.variance, workers=workers)
        grid_mm = Grid(corner=tuple(np.asarray(unit.corner) * extent + centre), h=unit.h * extent, shape=unit.shape)
        return grid_mm, fld.mean, np.sqrt(fld.var)


@method("spsr-dist")
class SPSRDistance(SPSR):
    """SPSR scored in distance units: mean and std divided by |grad mean| (mm)."""

    Params = in_distance_units(SPSR.Params)
