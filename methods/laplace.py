"""Multimodal Laplace approximation of the latent posterior (11), as in the paper.

M MAPs (Adam, `deepsdf.map_method.fit_map`) from different initialisations; at each the Hessian
of the potential (torch.func.hessian) is the precision of one Gaussian. A Hessian that is not
positive definite (a saddle or a flat direction of the network) is repaired by raising each
eigenvalue to at least the smallest eigenvalue of the prior precision: the curvature the prior
alone guarantees. Samples come from the equal-weight mixture (the paper) or, with
weights="evidence" (beyond the paper), from the mixture weighted by each component's Laplace
evidence exp(-U(z_m)) det(H_m)^(-1/2).

With infer_noise (as for the samplers) the MAPs, Hessians and Gaussians live in theta = (z, u),
zeta^2 = 10 sigmoid(u) ~ U(0, 10): the same joint potential the samplers draw from.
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


def laplace_components(posterior: TorchPosterior, z_maps: np.ndarray, infer_noise: bool = False) -> LaplaceComponents:
    """Hessians of the potential at the MAPs (M, P), repaired to be positive definite (see module doc).

    P = D, or D + 1 with infer_noise: then the rows are theta = (z, u) and the joint potential is used.
    """
    import torch
    from torch.func import hessian

    _, w = prior_factor(posterior.atlas, posterior.prior, posterior.sigma)
    floor = float(np.linalg.eigvalsh(w.T @ w).min())
    z = torch.as_tensor(np.asarray(z_maps), dtype=torch.float32)
    target = JointNoisePosterior(posterior) if infer_noise else posterior
    hess = hessian(lambda zz: target.potential(zz))
    vals, vecs, pots, repaired = [], [], [], 0
    for zm in z:
        h = hess(zm).detach().numpy().astype(np.float64)
        lam, v = np.linalg.eigh(0.5 * (h + h.T))
        repaired += int(lam.min() < floor)
        vals.append(np.maximum(lam, floor))
        vecs.append(v)
        with torch.no_grad():
            pots.append(float(target.potential(zm)))
    return LaplaceComponents(np.asarray(z_maps, dtype=np.float64), np.stack(vals), np.stack(vecs),
                             np.asarray(pots), repaired)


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


@method("laplace")
class Laplace(LatentPosteriorMethod):
    """Multimodal Laplace approximation of the DeepSDF latent posterior (needs the atlas; no normals).

    Returns iid mixture draws as `latent_samples` (1, samples, D), the MAPs, their potentials and
    mixture weights; the predictive is the atlas SDF over the draws, the mesh that of the best MAP.
    Cost: n_maps x map_steps batched gradient evaluations, plus n_maps Hessians (counted as D
    gradient evaluations each) and D x D eigendecompositions.
    """

    Params = LaplaceParams
    requires = ("torch",)

    def fit(self, observation: Observation, context: Context):
        import torch

        from shapeuq.methods.deepsdf.map_method import fit_map, initial_codes
        from shapeuq.methods.latent_method import draws_reconstruction, misfit_for, split_noise

        p = self.params
        atlas = context.atlas
        rng = context.rng(salts.LAPLACE_DRAWS)
        post = TorchPosterior(atlas, observation, zeta2=p.zeta2, prior=p.prior, sigma=p.sigma, likelihood=p.likelihood)
        t0 = time.perf_counter()
        z0 = initial_codes(atlas, p.n_maps, rng, kind=p.init, prior=p.prior, sigma=p.sigma)
        if p.infer_noise:
            z0 = np.concatenate([z0, np.full((p.n_maps, 1), zeta2_to_unconstrained(p.zeta2), np.float32)], axis=1)
        target = JointNoisePosterior(post) if p.infer_noise else post
        _, all_z, _ = fit_map(target, torch.as_tensor(z0), p.map_steps, p.map_lr)
        t1 = time.perf_counter()
        map_evals = post.n_evals
        comps = laplace_components(post, all_z.numpy(), infer_noise=p.infer_noise)
        t2 = time.perf_counter()
        draws, zeta2 = split_noise(comps.sample(p.samples, rng, p.weights)[None], p.infer_noise)
        w = comps.weights(p.weights)
        best = int(np.argmin(comps.values))
        diagnostics = {
            "grad_evals": int(map_evals + p.n_maps * all_z.shape[1]),
            "map_s": t1 - t0, "hessian_s": t2 - t1, "warmup_s": t2 - t0, "sampling_s": time.perf_counter() - t2,
            "n_repaired_hessians": comps.n_repaired,
            "weights_ess": float(1.0 / np.sum(w * w)),
            "map_potential_min": float(comps.values.min()), "map_potential_max": float(comps.values.max()),
        }
        artifacts = {"map_latents": comps.means[:, :atlas.latent_dim].astype(np.float32),
                     "map_potentials": comps.values, "mixture_weights": w}
        if zeta2 is not None:
            artifacts["map_zeta2"] = zeta2_from_unconstrained(comps.means[:, -1])
        return draws_reconstruction(atlas, draws, zeta2, p, diagnostics, artifacts,
                                    z_mesh=comps.means[best, :atlas.latent_dim],
                                    misfit=misfit_for(self, observation, context))
