"""A Reconstruction given by latent codes of an atlas: one (MAP) or many (posterior samples).

The predictive at a point is the distribution of the atlas SDF over the latent samples (a point
estimate for a single code), optionally plus the observation noise N(0, zeta^2) of each sample
(the model's posterior predictive), or plus the misfit field e(x) of `misfit.MisfitModel`; the
mesh is the zero level set of the MMSE (sample mean) or MAP code.
"""

from __future__ import annotations

import zlib
from typing import Any

import numpy as np

from shapeuq.core.types import SURFACES, Predictive, Reconstruction


class LatentReconstruction(Reconstruction):
    """Reconstruction of all four surfaces from latent code(s) of `atlas`.

    z_samples: (S, D) posterior samples, or (D,) a single code (MAP: zero-spread predictive).
    z_mesh: the code whose level sets `mesh` returns (default: the sample mean, i.e. the MMSE).
    noise_var: None (the predictive is S(x, z) over the samples) or the noise variance in mm^2 of
        each sample, (S,) or a scalar: the predictive adds N(0, noise_var) to each sample's value,
        with draws seeded by the query points (the same points give the same numbers).
    observed_points: the fitted points (mm), or None; the mesh box grows to hold them (`Atlas.bounds_for`).
    misfit: None, or (MisfitModel, the Observation): the predictive adds N(0, v(x)) to each
        sample, v from the distance to the nearest observed point, the surface, the samples' std,
        the position in the atlas's frame and how well the draws fit the observed points.
    """

    def __init__(self, atlas: Any, z_samples: np.ndarray, *, z_mesh: np.ndarray | None = None,
                 mesh_resolution: int = 128, covers: tuple[int, ...] = tuple(range(len(SURFACES))),
                 diagnostics: dict[str, Any] | None = None, artifacts: dict[str, np.ndarray] | None = None,
                 noise_var: np.ndarray | float | None = None, misfit: tuple[Any, Any] | None = None,
                 observed_points: np.ndarray | None = None):
        super().__init__(covers, diagnostics, artifacts)
        z = np.asarray(z_samples, dtype=np.float32)
        d = atlas.latent_dim
        if z.shape not in ((d,),) and not (z.ndim == 2 and z.shape[1] == d and len(z) >= 1):
            raise ValueError(f"latent codes must have shape ({d},) or (S, {d}), got {z.shape}")
        self.atlas = atlas
        self.z_samples = z
        self.z_mesh = (np.asarray(z_mesh, dtype=np.float32).reshape(d) if z_mesh is not None
                       else (z if z.ndim == 1 else z.mean(axis=0)))
        self.mesh_resolution = int(mesh_resolution)
        self.noise_var = None
        if noise_var is not None:
            if self.is_point:
                raise ValueError("observation noise needs posterior samples, not a single code")
            var = np.broadcast_to(np.asarray(noise_var, dtype=np.float64), (len(z),)).copy()
            if not np.all(np.isfinite(var)) or np.any(var < 0):
                raise ValueError("noise_var must be finite and non-negative (mm^2)")
            self.noise_var = var
        if misfit is not None and (self.is_point or noise_var is not None):
            raise ValueError("the misfit field needs posterior samples and replaces the observation noise")
        self.misfit = misfit
        self.observed_points = observed_points
        self._rho: float | None = None

    @property
    def is_point(self) -> bool:
        return self.z_samples.ndim == 1

    def _predictive(self, points: np.ndarray, surface: int) -> Predictive:
        sdf = self.atlas.sdf_mm_numpy(points, self.z_samples)[..., surface]
        if self.is_point:
            return Predictive.point(sdf.astype(np.float64))
        sdf = sdf.astype(np.float64)
        if self.noise_var is None and self.misfit is None:
            return Predictive(samples=sdf)
        pts = np.ascontiguousarray(points, dtype=np.float64)
        rng = np.random.default_rng([zlib.crc32(pts.tobytes()), surface])
        if self.noise_var is not None:
            scale = np.sqrt(self.noise_var)[:, None]
        else:
            from shapeuq.datasets.shape import nearest_distance
            from shapeuq.methods.deepsdf.misfit_model import normalised

            model, obs = self.misfit
            std = sdf.std(axis=0, ddof=1) if len(sdf) > 1 else np.zeros(sdf.shape[1])
            v = model.variance(nearest_distance(pts, obs.points), std, surface, normalised(self.atlas, pts),
                               self._fit_rms())
            scale = np.sqrt(v)[None, :]
        return Predictive(samples=sdf + scale * rng.standard_normal(sdf.shape))

    def field_draws(self, points: np.ndarray, surfaces: tuple[int, ...], n: int) -> np.ndarray:
        """The atlas SDF of at most n latent draws, evenly spaced over the samples (the shape
        posterior: no observation noise or misfit field), (S, K, len(surfaces)); a MAP gives one."""
        z = self.z_samples[None] if self.is_point else self.z_samples
        z = z[np.unique(np.linspace(0, len(z) - 1, min(int(n), len(z))).round().astype(int))]
        return self.atlas.sdf_mm_numpy(points, z)[..., list(surfaces)].astype(np.float64)

    def _fit_rms(self) -> float:
        """rho of the misfit model: RMS residual of the posterior mean at the observed points (cached)."""
        if self._rho is None:
            from shapeuq.methods.deepsdf.misfit_model import fit_residual_rms

            obs = self.misfit[1]
            values = self.atlas.sdf_mm_numpy(obs.points, self.z_samples).astype(np.float64)  # (S, K, 4)
            mean = values.mean(axis=0)[np.arange(len(obs.points)), obs.surface]
            self._rho = fit_residual_rms(mean, obs.sdf)
        return self._rho

    def _mesh(self, surface: int, resolution: int | None) -> tuple[np.ndarray, np.ndarray]:
        if self.observed_points is None:
            return self.atlas.mesh(self.z_mesh, surface, resolution or self.mesh_resolution)
        return self.atlas.mesh(self.z_mesh, surface, resolution or self.mesh_resolution,
                               bounds=self.atlas.bounds_for(self.observed_points))
