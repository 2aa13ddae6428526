"""GeoSPSR: stochastic Poisson surface reconstruction with one solve, by geometric Gaussian
processes (Holalkere, Bindel, Sellán & Terenin, ICML 2025), reimplemented in numpy.

Model. Each surface's points are mapped into the flat torus T^3 = [-pi, pi)^3 (their box centred,
the largest extent spanning `fill` x 2 pi, so periodic images stay apart). The three components
of the vector field v are independent GPs with the product kernel

    k_v(d) = prod_e k1(d_e),   k1(t) = sum_{|n| <= N} s(n) cos(n t),
    s(n) ∝ (3 / l^2 + 4 pi^2 n^2)^-2    (periodic Matern-3/2, `lengthscale` l in periods),

normalised so that k_v(0) = `variance`; its Karhunen-Loeve modes are the Fourier modes n in
[-N, N]^3 with spectral weights S(n) = prod_e s(n_e). The implicit f solves the Poisson equation
Laplace f = div v mode by mode, which makes f a GP too, jointly Gaussian with v:

    Cov(f(x), v_j(y)) = sum_n S(n) n_j sin(n.(x - y)) / |n|^2,   Var f = sum_{n != 0} S(n) / |n|^2.

Observing v(x_i) = n_i + N(0, sigma_n^2 I) gives, with K = k_v(X, X) + sigma_n^2 I (P x P, the
same for the three components), the posterior of f at any point by one P x P factorisation:

    mean(x) = sum_ij k_fv_j(x - x_i) [K^-1 N]_ij  - (its mean over the points)
    var(x)  = Var f - sum_j k_fv_j(x, X) K^-1 k_fv_j(X, x)

No grid is involved. Evaluation: 1/|n|^2 is written as an exponential sum sum_r w_r
exp(-t_r |n|^2) (about 100 terms, relative error below 1e-9 on [1, 3 N^2]), so every term of
k_fv is a product of three 1D trigonometric sums of 2N + 1 terms: O(R N) per (query, point)
pair instead of the O(N^3) lattice sum (the authors tabulate k_fv and interpolate it instead).
The implicit is negative inside for outward normals, in the units of the normalised torus.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from shapeuq.core.params import param
from shapeuq.core.registry import method
from shapeuq.core.types import SURFACES, Context, Observation, Predictive, Reconstruction

from .grid import Grid, MeshGridParams, SurfaceBaseline, claimed_surface, fit_each_surface, fit_grid, marching_cubes
from .spsr import exponential_sum


def spectral_weights(modes: int, lengthscale: float, variance: float) -> np.ndarray:
    """1D weights s(n), n = -N..N, of the periodic Matern-3/2 kernel; prod over 3 axes sums to `variance`."""
    n = np.arange(-modes, modes + 1, dtype=np.float64)
    s = (3.0 / lengthscale ** 2 + 4.0 * np.pi ** 2 * n ** 2) ** -2.0
    return s / s.sum() * variance ** (1.0 / 3.0)


@dataclass
class TorusGP:
    """The GeoSPSR prior on T^3: N modes per axis and the 1D spectral weights s (2N + 1,)."""

    modes: int
    s: np.ndarray

    @classmethod
    def make(cls, modes: int, lengthscale: float, variance: float) -> TorusGP:
        return cls(modes=modes, s=spectral_weights(modes, lengthscale, variance))

    @property
    def n(self) -> np.ndarray:
        return np.arange(-self.modes, self.modes + 1, dtype=np.float64)

    def kv(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """k_v(a_p - b_q) (P, Q): the kernel of each component of v."""
        out = np.ones((len(a), len(b)))
        for e in range(3):
            d = a[:, e, None] - b[None, :, e]
            out *= np.cos(d[..., None] * self.n) @ self.s
        return out

    def f_variance(self) -> float:
        """Var f = sum_{n != 0} S(n) / |n|^2 (the lattice sum, exactly)."""
        n2 = self.n ** 2
        sq = n2[:, None, None] + n2[None, :, None] + n2[None, None, :]
        w = self.s[:, None, None] * self.s[None, :, None] * self.s[None, None, :]
        mask = sq > 0
        return float(np.sum(w[mask] / sq[mask]))

    def exp_sum(self):
        """Nodes and weights of 1/x ~ sum_r w_r exp(-t_r x) on the lattice's |n|^2 in [1, 3 N^2]."""
        return exponential_sum(1.0, 3.0 * self.modes ** 2 + 1.0, step=0.4, tol=1e-12)

    def axis_sums(self, d: np.ndarray, t: np.ndarray):
        """C_r(d) = sum_n s_r(n) cos(n d) and S_r(d) = sum_n n s_r(n) sin(n d), s_r = s exp(-t_r n^2).

        d: any shape; returns two arrays of shape (R,) + d.shape.
        """
        n = self.n[self.modes:]  # n >= 0: fold the symmetric sums
        s = self.s[self.modes:] * np.where(n > 0, 2.0, 1.0)
        sr = s[None, :] * np.exp(-np.outer(t, n ** 2))  # (R, N + 1)
        arg = d.reshape(-1, 1) * n
        cos_sum = np.cos(arg) @ sr.T  # (K, R)
        sin_sum = np.sin(arg) @ (sr * n).T
        shape = (len(t),) + d.shape
        return cos_sum.T.reshape(shape), sin_sum.T.reshape(shape)

    def kfv(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Cov(f(x_q), v_j(y_p)) (Q, P, 3) by the separable exponential-sum form."""
        t, w = self.exp_sum()
        d = x[:, None, :] - y[None, :, :]  # (Q, P, 3)
        c, s = self.axis_sums(d, t)  # (R, Q, P, 3)
        out = np.empty(d.shape)
        for j in range(3):
            others = [e for e in range(3) if e != j]
            out[..., j] = np.einsum("r,rqp,rqp,rqp->qp", w, s[..., j], c[..., others[0]], c[..., others[1]],
                                    optimize=True)
        return out


@dataclass
class GeoSPSRSurface:
    """One surface's posterior: torus map (x_t = (x - centre) * scale), data, weights, factor."""

    centre: np.ndarray
    scale: float
    points: np.ndarray  # torus coordinates (P, 3)
    points_mm: np.ndarray
    alpha: np.ndarray  # K^-1 N (P, 3)
    chol: tuple
    shift: float
    f_var: float
    sigma_n: float


def fit_surface(gp: TorusGP, points: np.ndarray, normals: np.ndarray, *, sigma_n: float,
                fill: float) -> GeoSPSRSurface:
    """Condition the GP on one surface's oriented points (mm); the one P x P solve."""
    pts = np.asarray(points, dtype=np.float64)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    extent = float(np.ptp(pts, axis=0).max())
    if extent <= 0:
        raise ValueError("the points of a surface span no volume; GeoSPSR needs a 3D cloud")
    scale = 2.0 * np.pi * fill / extent
    x = (pts - centre) * scale
    k = gp.kv(x, x) + sigma_n ** 2 * np.eye(len(x))
    chol = scipy.linalg.cho_factor(k, lower=True)
    alpha = scipy.linalg.cho_solve(chol, np.asarray(normals, dtype=np.float64))
    surf = GeoSPSRSurface(centre=centre, scale=scale, points=x, points_mm=pts, alpha=alpha, chol=chol,
                          shift=0.0, f_var=gp.f_variance(), sigma_n=sigma_n)
    surf.shift = float(np.mean(posterior(gp, surf, pts, variance=False)[0]))
    return surf


def posterior(gp: TorusGP, surf: GeoSPSRSurface, query_mm: np.ndarray, *, variance: bool = True,
              batch: int = 256):
    """Posterior mean (shifted) and variance of f at points (Q, 3) mm; variance None if not asked."""
    q = (np.asarray(query_mm, dtype=np.float64).reshape(-1, 3) - surf.centre) * surf.scale
    mean = np.empty(len(q))
    var = np.empty(len(q)) if variance else None
    for lo in range(0, len(q), batch):
        sl = slice(lo, lo + batch)
        kq = gp.kfv(q[sl], surf.points)  # (B, P, 3)
        mean[sl] = np.einsum("qpj,pj->q", kq, surf.alpha) - surf.shift
        if variance:
            b = kq.shape[0]
            rows = kq.transpose(0, 2, 1).reshape(b * 3, -1)  # (3B, P)
            half = scipy.linalg.solve_triangular(surf.chol[0], rows.T, lower=True)  # L^-1 k
            red = np.sum(half ** 2, axis=0).reshape(b, 3).sum(axis=1)
            var[sl] = surf.f_var - red
    return mean, var


def mean_on_grid(gp: TorusGP, surf: GeoSPSRSurface, grid: Grid) -> np.ndarray:
    """The posterior mean on a regular grid's nodes (nx, ny, nz), separably (no per-node kernel rows)."""
    t, w = gp.exp_sum()
    axes = [(grid.axis(e) - surf.centre[e]) * surf.scale for e in range(3)]
    tables = [gp.axis_sums(axes[e][:, None] - surf.points[None, :, e], t) for e in range(3)]  # (R, n_e, P)
    out = np.zeros(grid.shape)
    for j in range(3):
        fac = [tables[e][1] if e == j else tables[e][0] for e in range(3)]
        third = fac[2] * (w[:, None, None] * surf.alpha[None, None, :, j])  # (R, nz, P)
        for lo in range(0, len(w), 8):  # (a, b, r, p) in chunks of r keeps memory O(grid^2 P)
            sl = slice(lo, lo + 8)
            ab = np.einsum("rap,rbp->abrp", fac[0][sl], fac[1][sl])
            out += np.tensordot(ab, third[sl].transpose(0, 2, 1), axes=([2, 3], [0, 1]))
    return out - surf.shift


class GeoSPSRReconstruction(Reconstruction):
    """Per-surface GeoSPSR posteriors: the predictive at any point; the mesh by marching cubes of the
    mean on a `grid`^3 box around the surface's points, reduced to `claimed_surface`."""

    def __init__(self, gp: TorusGP, surfaces: dict[int, GeoSPSRSurface], grid: int, margin: float,
                 diagnostics: dict | None = None):
        super().__init__(covers=tuple(surfaces), diagnostics=diagnostics)
        self.gp, self.surfaces, self.grid, self.margin = gp, surfaces, grid, margin

    def _predictive(self, points: np.ndarray, surface: int) -> Predictive:
        mean, var = posterior(self.gp, self.surfaces[surface], points)
        return Predictive(mean=mean, std=np.sqrt(np.maximum(var, 0.0)))

    def _mesh(self, surface: int, resolution: int | None) -> tuple[np.ndarray, np.ndarray]:
        surf = self.surfaces[surface]
        grid = fit_grid(surf.points_mm, resolution or self.grid, self.margin)
        v, f = marching_cubes(grid, mean_on_grid(self.gp, surf, grid))
        v, f, note = claimed_surface(v, f, grid, surf.points_mm)
        if note:
            self.diagnostics[f"mesh_dropped_{SURFACES[surface]}"] = note
        return v, f

    def __repr__(self) -> str:
        return f"GeoSPSRReconstruction(covers=[{', '.join(SURFACES[s] for s in self.covers)}])"


@method("geospsr")
class GeoSPSR(SurfaceBaseline):
    """GeoSPSR (Holalkere, Bindel, Sellán & Terenin, ICML 2025, "Stochastic Poisson Surface
    Reconstruction with One Solve using Geometric Gaussian Processes"): one P x P solve per surface.

    Needs oriented normals (no atlas). Each observed surface is reconstructed separately; the
    predictive (mean and std of the raw implicit, in torus units) is evaluated at any point
    without a grid; the mesh is marching cubes of the mean on `grid`^3 nodes with `margin`.
    Parameters: `modes` N (Fourier modes per axis, [-N, N]), `lengthscale` of the Matern-3/2
    kernel in torus periods, `variance` k_v(0), `sigma_n` the normals' noise std, `fill` the
    fraction of the torus the points span. Cost per surface: O(P^3 + Q P R N) for Q query points
    (R ~ 100 exponential terms); the mesh's grid evaluation is O(R P grid^3).
    """

    @dataclass(frozen=True)
    class Params(MeshGridParams):
        modes: int = param(24, minimum=1, doc="Fourier modes per axis")
        lengthscale: float = param(0.02, above=0.0)
        variance: float = param(1.0, above=0.0)
        sigma_n: float = param(0.1, above=0.0)
        fill: float = param(0.5, above=0.0, maximum=0.9, doc="the fraction of the torus the points span")

    version = "1"

    def fit(self, observation: Observation, context: Context) -> GeoSPSRReconstruction:
        prm = self.params
        gp = TorusGP.make(prm.modes, prm.lengthscale, prm.variance)
        surfaces, diag = fit_each_surface(
            observation, lambda pts, nrm: fit_surface(gp, pts, nrm, sigma_n=prm.sigma_n, fill=prm.fill))
        return GeoSPSRReconstruction(gp, surfaces, prm.grid, prm.margin, diagnostics=diag)
