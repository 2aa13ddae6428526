"""MAP reconstruction with the DeepSDF atlas: Adam on the negative log posterior (11), as the paper.

`fit_map` optimises M initialisations at once (one batched forward of shape (M, K, 4) per step)
and is reused by the Laplace method. The registered method `deepsdf-map` returns the best optimum
as a point estimate (zero spread: it scores geometry, not calibration) and keeps every local
optimum and its objective value in the artifacts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from shapeuq.core.params import param
from shapeuq.core.registry import method
from shapeuq.core.types import Context, Method, Observation, ObservationError
from shapeuq.methods.deepsdf.posterior import PosteriorParams
from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction

# where starting codes are drawn: the data prior or the posterior's own prior
CODE_DRAWS = ("data", "prior")


def fit_map(posterior, inits: torch.Tensor, steps: int, lr: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Minimise `posterior.potential` from each row of inits (M, D) with Adam for `steps` steps.

    Returns (z_best (D,), all_z (M, D), all_values (M,)): the final codes and their potentials
    (the potentials are independent, so Adam on their sum optimises each code on its own).
    """
    if steps < 1 or not lr > 0:
        raise ValueError(f"fit_map needs steps >= 1 and lr > 0, got steps={steps}, lr={lr}")
    z = inits.detach().to(torch.float32).clone().reshape(-1, inits.shape[-1]).requires_grad_(True)
    opt = torch.optim.Adam([z], lr=lr)
    for _ in range(int(steps)):
        opt.zero_grad(set_to_none=True)
        posterior.potential(z).sum().backward()
        opt.step()
    with torch.no_grad():
        values = posterior.potential(z)
        best = int(torch.argmin(values))
        return z[best].detach().clone(), z.detach().clone(), values.detach().clone()


def initial_codes(atlas, n: int, rng: np.random.Generator, kind: str = "data", prior: str = "paper",
                  sigma: float | None = None) -> np.ndarray:
    """n starting codes (n, D) float32: draws from the data prior ("data") or from the posterior's prior."""
    if kind not in CODE_DRAWS:
        raise ValueError(f"unknown MAP initialisation {kind!r}; choose one of {CODE_DRAWS}")
    mean, cov = atlas.prior("data") if kind == "data" else atlas.prior(prior, sigma)
    return rng.multivariate_normal(mean, cov, size=n, method="cholesky").astype(np.float32)


@method("deepsdf-map")
class DeepSDFMAP(Method):
    """MAP latent code of the DeepSDF atlas (the paper's eq. 3 / 11), best of several restarts.

    Needs: the atlas (no normals). Returns all four surfaces; the predictive is the MAP SDF with
    zero spread. Cost: n_inits * steps potential+gradient evaluations on K points, batched.
    Params: n_inits restarts drawn from `init` ("data": N(mean, shrunk cov) of the training
    latents; "prior": the posterior's prior, which for the paper's sigma is very wide), Adam
    `steps` and `lr`, and the posterior's zeta2 (mm^2), prior ("paper" | "data"), sigma and
    likelihood ("mean" | "sum"); mesh_resolution is the grid of `mesh()`.
    """

    @dataclass(frozen=True)
    class Params(PosteriorParams):
        n_inits: int = param(8, minimum=1)
        steps: int = param(300, minimum=1)
        lr: float = param(0.01, above=0.0)
        init: str = param("data", choices=CODE_DRAWS)
        mesh_resolution: int = param(128, minimum=8)

    needs = frozenset({"atlas"})
    requires = ("torch",)
    version = "1"

    @classmethod
    def input_digests(cls, params: dict[str, Any], atlas_path: str) -> dict[str, str]:
        from shapeuq.methods.deepsdf.prior_file import prior_digests

        return prior_digests(atlas_path)  # the restarts draw from the data prior

    def check(self, observation: Observation, context: Context) -> None:
        super().check(observation, context)
        if len(observation) == 0:
            raise ObservationError("deepsdf-map needs at least one observed point")

    def fit(self, observation: Observation, context: Context) -> LatentReconstruction:
        from shapeuq.methods.deepsdf.posterior import TorchPosterior

        p = self.params
        atlas = context.atlas
        t0 = time.perf_counter()
        post = TorchPosterior(atlas, observation, zeta2=p.zeta2, prior=p.prior, sigma=p.sigma,
                              likelihood=p.likelihood)
        inits = initial_codes(atlas, p.n_inits, context.rng(), p.init, p.prior, p.sigma)
        z_best, all_z, values = fit_map(post, torch.from_numpy(inits), p.steps, p.lr)
        vals = values.numpy().astype(np.float64)
        diagnostics = {
            "grad_evals": p.n_inits * p.steps,
            "potential_evals": int(post.n_evals),
            "objective_best": float(vals.min()),
            "objective_median": float(np.median(vals)),
            "objective_worst": float(vals.max()),
            "n_inits": p.n_inits,
            "optimise_s": time.perf_counter() - t0,
        }
        artifacts = {"latent_map": z_best.numpy(), "map_optima": all_z.numpy(),
                     "map_objective_values": vals, "map_inits": inits}
        return LatentReconstruction(atlas, z_best.numpy(), mesh_resolution=p.mesh_resolution,
                                    diagnostics=diagnostics, artifacts=artifacts, observed_points=observation.points)
