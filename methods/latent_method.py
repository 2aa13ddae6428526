"""The base of every method that draws latent codes of the atlas (Laplace, HMC, NUTS): the
posterior and predictive settings, the misfit check, and the reconstruction built from draws."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shapeuq.core.params import param
from shapeuq.core.types import Context, Method, Observation
from shapeuq.methods.deepsdf.posterior import (PREDICTIVES, ZETA2_MAX, PosteriorParams, zeta2_from_unconstrained,
                                               zeta2_to_unconstrained)


@dataclass(frozen=True)
class LatentParams(PosteriorParams):
    """The posterior (`PosteriorParams`) and predictive settings of the methods that draw latent codes.

    infer_noise: sample zeta^2 jointly (zeta2 is then its initial value, below zeta2_max).
    n_predictive: posterior draws (thinned evenly over the pooled draws) used by the predictive.
    predictive: "latent" (the paper: S(x, z) over the draws), "observation" (plus N(0, zeta^2) of
        each draw, the model's posterior predictive) or "misfit" (plus the misfit field fitted on
        validation hearts for this method and setting; see `posterior.PREDICTIVES`, `deepsdf.misfit_model`).
    spread: the draws' spread about their pooled mean is scaled by this factor before anything uses
        them (1: the method itself). Any other value makes a deliberately wrong posterior with the
        method's convergence diagnostics: the rows the control and the reference comparison must reject.
    """

    infer_noise: bool = False
    n_predictive: int = param(200, minimum=1)
    predictive: str = param("latent", choices=PREDICTIVES,
                            doc="'latent': the paper's S(x, z) over the draws; 'observation': plus the noise "
                                "N(0, zeta^2); 'misfit': plus the misfit field fitted on validation hearts")
    spread: float = param(1.0, above=0.0, keyed="non-default",
                          doc="scale the draws' spread about their mean (1: the method; else a deliberately wrong posterior)")

    def validate(self) -> None:
        if self.infer_noise:
            zeta2_to_unconstrained(self.zeta2, self.zeta2_max)


def misfit_for(method: Method, observation: Observation, context: Context) -> tuple[Any, Observation] | None:
    """(misfit model, the observation) when the method's predictive is "misfit", else None.

    The models come from `context.misfit` (the "misfit" resource the harness loads once per worker),
    or from the file beside `context.atlas` for a caller that builds its own Context. Raises
    MethodUnavailable (naming the command that fits one) if the atlas has no model for this method
    and setting; called from `check`, so the cell is skipped before any work.
    """
    if method.params.predictive != "misfit":
        return None
    from shapeuq.methods.deepsdf.misfit_model import model_key, models_beside

    models = context.misfit if context.misfit is not None else models_beside(context.atlas)
    return models.model(model_key(method.name, method.params)), observation


def predictive_noise(params: Any, zeta2: np.ndarray | None) -> np.ndarray | float | None:
    """The noise variance each predictive draw carries: None for "latent", else its zeta^2 draw
    (noise inference) or the fixed zeta^2."""
    if params.predictive in ("latent", "misfit"):
        return None
    return params.zeta2 if zeta2 is None else zeta2


class LatentPosteriorMethod(Method):
    """Base of the methods that draw from the latent posterior (Laplace, HMC, NUTS): they need the
    atlas, and with predictive="misfit" the atlas's misfit model (checked before any work; its file
    joins the cell's key)."""

    needs = frozenset({"atlas"})

    @classmethod
    def needs_for(cls, params: dict[str, Any]) -> frozenset[str]:
        """The atlas, and the misfit models (resource "misfit") when the predictive is "misfit"."""
        return cls.needs | ({"misfit"} if params.get("predictive") == "misfit" else set())

    def check(self, observation: Observation, context: Context) -> None:
        super().check(observation, context)
        misfit_for(self, observation, context)

    @classmethod
    def input_digests(cls, params: dict[str, Any], atlas_path: str) -> dict[str, str]:
        from shapeuq.methods.deepsdf.misfit_model import input_digests
        from shapeuq.methods.deepsdf.prior_file import prior_digests

        return {**input_digests(params, atlas_path), **prior_digests(atlas_path)}  # starts draw from the data prior


def split_noise(samples: np.ndarray, infer_noise: bool,
                zeta2_max: float = ZETA2_MAX) -> tuple[np.ndarray, np.ndarray | None]:
    """(latent draws (C, N, D), zeta^2 draws (C, N) or None) from sampler draws (C, N, P)."""
    if not infer_noise:
        return samples.astype(np.float32), None
    zeta2 = zeta2_from_unconstrained(samples[..., -1], zeta2_max).astype(np.float32)
    return samples[..., :-1].astype(np.float32), zeta2


def thin_pooled(latents: np.ndarray, n: int) -> np.ndarray:
    """At most n draws (n, D), evenly spaced over the pooled chains (bounds the predictive's cost)."""
    pooled = latents.reshape(-1, latents.shape[-1])
    if len(pooled) <= n:
        return pooled
    return pooled[np.linspace(0, len(pooled) - 1, n).round().astype(int)]


def scaled_spread(draws: np.ndarray, factor: float) -> np.ndarray:
    """Draws (..., D) with their spread about the pooled mean scaled by `factor` (same dtype)."""
    if factor == 1.0:
        return draws
    mean = draws.reshape(-1, draws.shape[-1]).mean(axis=0, dtype=np.float64)
    return (mean + factor * (draws - mean)).astype(draws.dtype)


def draws_reconstruction(atlas: Any, latents: np.ndarray, zeta2: np.ndarray | None, params: Any,
                         diagnostics: dict[str, Any], artifacts: dict[str, np.ndarray],
                         z_mesh: np.ndarray | None = None, misfit: tuple[Any, Observation] | None = None,
                         observed_points: np.ndarray | None = None):
    """A LatentReconstruction from posterior draws (C, N, D) and their zeta^2 (C, N) or None.

    Shared by the samplers and Laplace: stores the draws (and zeta^2 with its mean and std), thins
    both to `params.n_predictive` for the predictive (adding the noise if `params.predictive` asks),
    and meshes `z_mesh` (default: the MMSE, the mean of the draws); `misfit` (see `misfit_for`)
    adds the misfit field to the predictive; the mesh box holds `observed_points` (`Atlas.bounds_for`);
    `params.spread` scales the latent draws about their mean first (`scaled_spread`).
    """
    from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction

    latents = scaled_spread(latents, float(params.spread))
    artifacts = {"latent_samples": latents, **artifacts}
    if zeta2 is not None:
        artifacts["zeta2_samples"] = zeta2
        diagnostics["zeta2_mean"] = float(zeta2.mean())
        diagnostics["zeta2_std"] = float(zeta2.std(ddof=1)) if zeta2.size > 1 else 0.0
    noise = predictive_noise(params, None if zeta2 is None else thin_pooled(zeta2[..., None], params.n_predictive)[:, 0])
    mesh = latents.reshape(-1, latents.shape[-1]).mean(0) if z_mesh is None else z_mesh
    return LatentReconstruction(atlas, thin_pooled(latents, params.n_predictive), z_mesh=mesh,
                                diagnostics=diagnostics, artifacts=artifacts, noise_var=noise, misfit=misfit,
                                observed_points=observed_points)
