"""Multimodal Laplace approximations of the latent posterior (11): the paper's and a converged one.

`laplace` (the paper): M MAPs (Adam, `deepsdf.map_method.fit_map`) from different initialisations;
at each the Hessian of the potential (torch.func.hessian) is the precision of one Gaussian. A
Hessian that is not positive definite (a saddle or a flat direction of the network) is repaired by
raising each eigenvalue to at least the smallest eigenvalue of the prior precision: the curvature
the prior alone guarantees. Samples come from the equal-weight mixture (the paper) or, with
weights="evidence", from the mixture weighted by each component's Laplace evidence
exp(-U(z_m)) (2 pi)^(P/2) det(H_m)^(-1/2).

`laplace-evidence` (beyond the paper) takes the Hessians at stationary points: after the Adam
steps every MAP is refined by L-BFGS until ||grad U||_2 <= grad_tol (the iterations and the MAPs
that did not get there are reported); MAPs of one mode are merged (two MAPs are one mode when
their distance in the metric of the better one's Hessian, sqrt(dm^T H dm), is below
merge_distance), and the mixture weights are the Laplace evidences. Both report how many
Hessians and how many eigenvalues were repaired.

With infer_noise (as for the samplers) the MAPs, Hessians and Gaussians live in theta = (z, u),
zeta^2 = zeta2_max sigmoid(u) ~ U(0, zeta2_max): the same joint potential the samplers draw from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from shapeuq.core import salts
from shapeuq.core.params import param
from shapeuq.core.registry import method
from shapeuq.core.types import Context, Observation
from shapeuq.methods.deepsdf.map_method import CODE_DRAWS
from shapeuq.methods.deepsdf.posterior import (JointNoisePosterior, TorchPosterior, prior_factor,
                                               zeta2_from_unconstrained, zeta2_to_unconstrained)
from shapeuq.methods.latent_method import LatentParams, LatentPosteriorMethod

WEIGHTS = ("equal", "evidence")


@dataclass
class LaplaceComponents:
    """One Gaussian per MAP: means (M, D), eigen-decomposed precisions, log evidences (M,)."""

    means: np.ndarray
    eigvals: np.ndarray  # (M, D) repaired precision eigenvalues (> 0)
    eigvecs: np.ndarray  # (M, D, D)
    values: np.ndarray  # (M,) potential at each MAP
    n_repaired: int  # Hessians that were not positive definite
    n_repaired_eigenvalues: int = 0  # eigenvalues raised to the floor, over all Hessians

    @property
    def covariances(self) -> np.ndarray:
        """(M, D, D) covariance of each component, V diag(1/lambda) V^T."""
        return np.einsum("mij,mj,mkj->mik", self.eigvecs, 1.0 / self.eigvals, self.eigvecs)

    @property
    def log_evidence(self) -> np.ndarray:
        """log of exp(-U(z_m)) (2 pi)^(D/2) det(H_m)^(-1/2), per component."""
        d = self.means.shape[1]
        return -self.values + 0.5 * d * np.log(2 * np.pi) - 0.5 * np.log(self.eigvals).sum(1)

    def weights(self, kind: str = "equal") -> np.ndarray:
        if kind not in WEIGHTS:
            raise ValueError(f"weights must be one of {WEIGHTS}, got {kind!r}")
        m = len(self.means)
        if kind == "equal":
            return np.full(m, 1.0 / m)
        le = self.log_evidence
        w = np.exp(le - le.max())
        return w / w.sum()

    def sample(self, n: int, rng: np.random.Generator, weights: str = "equal") -> np.ndarray:
        """n draws (n, D) float64 from the mixture."""
        comp = rng.choice(len(self.means), size=n, p=self.weights(weights))
        eps = rng.standard_normal((n, self.means.shape[1])) / np.sqrt(self.eigvals[comp])
        return self.means[comp] + np.einsum("nij,nj->ni", self.eigvecs[comp], eps)

    def distinct(self, distance: float) -> np.ndarray:
        """Indices of one MAP per mode, best (lowest potential) first: a MAP within `distance` of a
        kept one, measured in the kept one's Hessian metric sqrt(dm^T H dm), is the same mode."""
        kept: list[int] = []
        for i in np.argsort(self.values, kind="stable"):
            same = False
            for k in kept:
                proj = self.eigvecs[k].T @ (self.means[i] - self.means[k])
                if np.sqrt(np.sum(self.eigvals[k] * proj * proj)) < distance:
                    same = True
                    break
            if not same:
                kept.append(int(i))
        return np.asarray(kept, dtype=int)

    def subset(self, idx: np.ndarray) -> "LaplaceComponents":
        """The components `idx` (repair counts over the subset's Hessians are not recomputed)."""
        return LaplaceComponents(self.means[idx], self.eigvals[idx], self.eigvecs[idx], self.values[idx],
                                 self.n_repaired, self.n_repaired_eigenvalues)


def prior_floor(posterior: TorchPosterior) -> float:
    """The smallest eigenvalue of the prior precision: the curvature a repaired Hessian keeps."""
    _, w = prior_factor(posterior.atlas, posterior.prior, posterior.sigma)
    return float(np.linalg.eigvalsh(w.T @ w).min())


def laplace_components(posterior: TorchPosterior, z_maps: np.ndarray, infer_noise: bool = False) -> LaplaceComponents:
    """Hessians of the potential at the MAPs (M, P), repaired to be positive definite (see module doc).

    P = D, or D + 1 with infer_noise: then the rows are theta = (z, u) and the joint potential is used.
    """
    target = JointNoisePosterior(posterior) if infer_noise else posterior
    return components_at(target, z_maps, prior_floor(posterior))


def components_at(target, z_maps: np.ndarray, floor: float | np.ndarray) -> LaplaceComponents:
    """One Gaussian at each row of z_maps (M, P) for any `target.potential` (torch, (P,) -> scalar):
    the Hessian's eigenvalues below `floor` (a scalar or one per row) are raised to it, and counted."""
    import torch
    from torch.func import hessian

    z = torch.as_tensor(np.asarray(z_maps), dtype=torch.float32)
    hess = hessian(lambda zz: target.potential(zz))
    vals, vecs, pots, repaired, repaired_eig = [], [], [], 0, 0
    floors = np.broadcast_to(np.asarray(floor, dtype=np.float64), (len(z),))
    for zm, floor in zip(z, floors):
        floor = float(floor)
        h = hess(zm).detach().numpy().astype(np.float64)
        lam, v = np.linalg.eigh(0.5 * (h + h.T))
        repaired += int(lam.min() < floor)
        repaired_eig += int(np.sum(lam < floor))
        vals.append(np.maximum(lam, floor))
        vecs.append(v)
        with torch.no_grad():
            pots.append(float(target.potential(zm)))
    return LaplaceComponents(np.asarray(z_maps, dtype=np.float64), np.stack(vals), np.stack(vecs),
                             np.asarray(pots), repaired, repaired_eig)


@dataclass
class ConvergedMaps:
    """MAPs refined to a gradient-norm tolerance: codes (M, P), ||grad U||_2 (M,), L-BFGS iterations
    and Newton steps (M,) each."""

    z: np.ndarray
    grad_norms: np.ndarray
    iterations: np.ndarray
    newton_steps: np.ndarray
    grad_tol: float

    @property
    def converged(self) -> np.ndarray:
        return self.grad_norms <= self.grad_tol


def refine_maps(target, z0: np.ndarray, grad_tol: float, max_iter: int, floor: float,
                newton_steps: int = 10) -> ConvergedMaps:
    """From each row of z0 (M, P): L-BFGS (strong Wolfe line search) on `target.potential` until
    ||grad U||_2 <= grad_tol (torch's criterion, max |g_i| <= grad_tol / sqrt(P), implies it) or
    `max_iter` iterations; then, if still above the tolerance, at most `newton_steps` damped Newton
    steps with the Hessian's eigenvalues taken as max(|lambda|, floor) (saddle-free: a negative
    direction is descended, not climbed). In float32 L-BFGS's line search stalls once the potential's
    decrease falls below its rounding; Newton's step needs the gradient only."""
    import torch

    rows, norms, iters, newton = [], [], [], []
    dim = z0.shape[1]
    for z_start in np.asarray(z0, dtype=np.float32):
        z = torch.tensor(z_start, requires_grad=True)
        opt = torch.optim.LBFGS([z], lr=1.0, max_iter=int(max_iter), max_eval=int(2 * max_iter),
                                tolerance_grad=float(grad_tol) / np.sqrt(dim), tolerance_change=0.0,
                                history_size=20, line_search_fn="strong_wolfe")

        def closure(z=z, opt=opt):
            opt.zero_grad(set_to_none=True)
            u = target.potential(z)
            u.backward()
            return u

        opt.step(closure)
        iters.append(int(opt.state[z]["n_iter"]) if z in opt.state else 0)
        zn, g_norm, steps = _newton_polish(target, z.detach().clone(), grad_tol, floor, newton_steps)
        rows.append(zn)
        norms.append(g_norm)
        newton.append(steps)
    return ConvergedMaps(np.stack(rows), np.asarray(norms), np.asarray(iters, dtype=int),
                         np.asarray(newton, dtype=int), float(grad_tol))


def _newton_polish(target, z, grad_tol: float, floor: float, max_steps: int) -> tuple[np.ndarray, float, int]:
    """(code, ||grad U||_2 there, Newton steps taken): see `refine_maps`."""
    import torch
    from torch.func import hessian

    def value_grad(x):
        x = x.detach().clone().requires_grad_(True)
        u = target.potential(x)
        (g,) = torch.autograd.grad(u, x)
        return float(u.detach()), g.detach(), float(torch.linalg.norm(g))

    u, g, g_norm = value_grad(z)
    steps = 0
    while g_norm > grad_tol and steps < max_steps:
        h = hessian(lambda x: target.potential(x))(z).detach().numpy().astype(np.float64)
        lam, v = np.linalg.eigh(0.5 * (h + h.T))
        step = torch.as_tensor(-v @ ((v.T @ g.numpy().astype(np.float64)) / np.maximum(np.abs(lam), floor)),
                               dtype=torch.float32)
        rounding = 1e-4 * max(1.0, abs(u))  # a change of U this small is float32 noise
        for t in (1.0, 0.5, 0.25, 0.125, 0.0625):
            u_new, g_new, norm_new = value_grad(z + t * step)
            # a clear decrease of U, or U level within rounding and a smaller gradient
            if u_new < u - rounding or (u_new <= u + rounding and norm_new < g_norm):
                break
        else:
            break
        z, u, g, g_norm = z + t * step, u_new, g_new, norm_new
        steps += 1
    return z.numpy().copy(), g_norm, steps


def grad_norms(target, z: np.ndarray) -> np.ndarray:
    """||grad U||_2 at each row of z (M, P), one row at a time as `refine_maps` measures it (a batched
    float32 evaluation rounds differently)."""
    import torch

    out = []
    for row in np.asarray(z, dtype=np.float32):
        zz = torch.tensor(row, requires_grad=True)
        (g,) = torch.autograd.grad(target.potential(zz), zz)
        out.append(float(torch.linalg.norm(g)))
    return np.asarray(out)


@dataclass(frozen=True)
class LaplaceParams(LatentParams):
    """n_maps Adam MAPs (map_steps, map_lr) from `init` draws ("data" or "prior"); `samples` draws
    from the mixture; weights "equal" (paper) or "evidence"; the posterior and predictive settings
    of `latent_method.LatentParams`."""

    n_maps: int = param(20, minimum=1)
    map_steps: int = param(300, minimum=1)
    map_lr: float = param(0.05, above=0.0)
    init: str = param("data", choices=CODE_DRAWS)
    samples: int = param(500, minimum=1)
    weights: str = param("equal", choices=WEIGHTS)


@dataclass
class MapSearch:
    """MAPs (M, P) found by a method, what it reports, and the gradient evaluations of its Hessians
    (the potential evaluations count themselves in the posterior)."""

    z: np.ndarray
    diagnostics: dict
    hessian_evals: int = 0


@method("laplace")
class Laplace(LatentPosteriorMethod):
    """Multimodal Laplace approximation of the DeepSDF latent posterior (needs the atlas; no normals).

    Returns iid mixture draws as `latent_samples` (1, samples, D), the MAPs, their potentials,
    gradient norms and mixture weights; the predictive is the atlas SDF over the draws, the mesh
    that of the best MAP. Cost: n_maps x map_steps batched gradient evaluations, plus n_maps
    Hessians (counted as D gradient evaluations each) and D x D eigendecompositions.
    """

    Params = LaplaceParams
    requires = ("torch",)
    version = "2"  # reports map_grad_norm_max, n_repaired_eigenvalues, map_grad_norms and log_evidence

    def find_maps(self, target, z0: np.ndarray, floor: float) -> MapSearch:
        """The MAPs from the starts z0 (M, P): the paper's Adam steps."""
        import torch

        from shapeuq.methods.deepsdf.map_method import fit_map

        p = self.params
        _, all_z, _ = fit_map(target, torch.as_tensor(z0), p.map_steps, p.map_lr)
        return MapSearch(all_z.numpy(), {"map_adam_steps": p.map_steps})

    def hessian_floor(self, posterior: TorchPosterior, z_maps: np.ndarray) -> float | np.ndarray:
        """The curvature a repaired Hessian keeps: the smallest prior-precision eigenvalue of z."""
        return prior_floor(posterior)

    def modes(self, comps: LaplaceComponents) -> tuple[np.ndarray, dict]:
        """(indices of the MAPs the mixture keeps, what choosing them reports): the paper keeps all."""
        return np.arange(len(comps.means)), {}

    def fit(self, observation: Observation, context: Context):
        from shapeuq.methods.deepsdf.map_method import initial_codes
        from shapeuq.methods.latent_method import draws_reconstruction, misfit_for, split_noise

        p = self.params
        atlas = context.atlas
        rng = context.rng(salts.LAPLACE_DRAWS)
        post = TorchPosterior(atlas, observation, zeta2=p.zeta2, prior=p.prior, sigma=p.sigma, likelihood=p.likelihood,
                              zeta2_max=p.zeta2_max)
        t0 = time.perf_counter()
        z0 = initial_codes(atlas, p.n_maps, rng, kind=p.init, prior=p.prior, sigma=p.sigma)
        if p.infer_noise:
            z0 = np.concatenate([z0, np.full((p.n_maps, 1), zeta2_to_unconstrained(p.zeta2, p.zeta2_max), np.float32)], axis=1)
        target = JointNoisePosterior(post) if p.infer_noise else post
        search = self.find_maps(target, z0, prior_floor(post))
        z_maps, diagnostics, artifacts = search.z, search.diagnostics, {}
        t1 = time.perf_counter()
        map_evals = post.n_evals + search.hessian_evals
        norms = grad_norms(target, z_maps)  # a diagnostic, not part of the method's cost
        comps = components_at(target, z_maps, self.hessian_floor(post, z_maps))
        t2 = time.perf_counter()
        idx, mode_diagnostics = self.modes(comps)
        comps, norms = comps.subset(idx), norms[idx]
        draws, zeta2 = split_noise(comps.sample(p.samples, rng, p.weights)[None], p.infer_noise, p.zeta2_max)
        w = comps.weights(p.weights)
        best = int(np.argmin(comps.values))
        diagnostics.update(mode_diagnostics)
        diagnostics.update({
            "grad_evals": int(map_evals + p.n_maps * z_maps.shape[1]),
            "map_s": t1 - t0, "hessian_s": t2 - t1, "warmup_s": t2 - t0, "sampling_s": time.perf_counter() - t2,
            "n_repaired_hessians": comps.n_repaired,
            "n_repaired_eigenvalues": comps.n_repaired_eigenvalues,
            "map_grad_norm_max": float(norms.max()),
            "weights_ess": float(1.0 / np.sum(w * w)),
            "map_potential_min": float(comps.values.min()), "map_potential_max": float(comps.values.max()),
        })
        artifacts.update({"map_latents": comps.means[:, :atlas.latent_dim].astype(np.float32),
                          "map_potentials": comps.values, "mixture_weights": w, "map_grad_norms": norms,
                          "log_evidence": comps.log_evidence})
        if zeta2 is not None:
            artifacts["map_zeta2"] = zeta2_from_unconstrained(comps.means[:, -1], p.zeta2_max)
        return draws_reconstruction(atlas, draws, zeta2, p, diagnostics, artifacts,
                                    z_mesh=comps.means[best, :atlas.latent_dim],
                                    misfit=misfit_for(self, observation, context), observed_points=observation.points)


@dataclass(frozen=True)
class LaplaceEvidenceParams(LaplaceParams):
    """`LaplaceParams` with the MAPs refined by L-BFGS to ||grad U||_2 <= grad_tol (at most
    lbfgs_iters iterations each, after map_steps Adam steps), MAPs closer than merge_distance (in
    the better one's Hessian metric) merged, and evidence weights."""

    n_maps: int = param(8, minimum=1)
    map_steps: int = param(150, minimum=1)
    weights: str = param("evidence", choices=("evidence",), doc="the Laplace evidence of each mode")
    grad_tol: float = param(1e-2, above=0.0, doc="||grad U||_2 at which a MAP counts as stationary")
    lbfgs_iters: int = param(200, minimum=1)
    newton_steps: int = param(10, minimum=0, doc="damped Newton steps after L-BFGS, if still above grad_tol")
    merge_distance: float = param(1.0, above=0.0, doc="MAPs closer than this, in posterior sd units, are one mode")


@method("laplace-evidence")
class LaplaceEvidence(Laplace):
    """Laplace at converged, distinct modes with evidence weights (beyond the paper; needs the atlas).

    As `laplace`, plus: `map_lbfgs_iterations` and `n_maps_converged` (MAPs at ||grad U||_2 <=
    grad_tol), `n_modes` (after merging), `map_grad_norm_max` over the kept modes; artifacts
    `map_latents`, `map_potentials`, `mixture_weights`, `map_grad_norms` of the kept modes and
    `log_evidence`. Cost: the Adam steps, L-BFGS evaluations (each one gradient), n_maps Hessians.
    """

    Params = LaplaceEvidenceParams
    version = "1"

    def find_maps(self, target, z0, floor):
        adam = super().find_maps(target, z0, floor)
        p = self.params
        refined = refine_maps(target, adam.z, p.grad_tol, p.lbfgs_iters, floor, p.newton_steps)
        diagnostics = {**adam.diagnostics, "map_lbfgs_iterations": int(refined.iterations.sum()),
                       "map_newton_steps": int(refined.newton_steps.sum()),
                       "n_maps_converged": int(refined.converged.sum()), "grad_tol": p.grad_tol}
        # a Newton step's Hessian counts as P gradient evaluations (the potentials count themselves)
        return MapSearch(refined.z, diagnostics, int(refined.newton_steps.sum()) * adam.z.shape[1])

    def hessian_floor(self, posterior, z_maps):
        """With noise inference the prior of theta = (z, u) is N(mu, Sigma) x logistic(u), whose
        curvature in u is sigmoid(u) sigmoid(-u) at each MAP: the floor is the smaller of the two
        (the z floor alone would count the likelihood's own, smaller curvature in u as a repair)."""
        floor = prior_floor(posterior)
        if not self.params.infer_noise:
            return floor
        sig = 1.0 / (1.0 + np.exp(-np.asarray(z_maps, dtype=np.float64)[:, -1]))
        return np.minimum(floor, sig * (1.0 - sig))

    def modes(self, comps):
        idx = comps.distinct(self.params.merge_distance)
        return idx, {"n_modes": len(idx)}
