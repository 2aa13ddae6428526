"""A linear-in-z test atlas, S(x, z) = A(x) z + b(x), whose latent posterior is exactly Gaussian.

It has the interface of `shapeuq.methods.deepsdf.atlas.Atlas` (torch, numpy and JAX SDFs, priors,
meshing), so that the samplers are tested without a trained network.
"""

from __future__ import annotations

import os

# One thread, as the harness pins each cell: on a shared 2-core machine multi-threaded torch and
# XLA spin-wait and run 10x slower. The XLA flag only acts if jax is not imported yet.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import numpy as np
import pytest
import torch

torch.set_num_threads(1)

from shapeuq.core.types import Observation


class LinearAtlas:
    """S_s(x, z) = scale * (|x_n| - r_s) + sum_d amp * cos(W_sd . x_n + phi_sd) z_d, x_n = (x - c) / scale."""

    n_surfaces = 4

    def __init__(self, latent_dim: int = 8, seed: int = 0, amp: float = 1.0, sigma: float = 1.0):
        rng = np.random.default_rng(seed)
        self.latent_dim = latent_dim
        self.center = np.array([1.0, -2.0, 3.0])
        self.scale = 50.0
        self.radii = np.array([0.5, 0.65, 0.35, 0.45])
        self.freq = rng.normal(0.0, 3.0, size=(4, latent_dim, 3))
        self.phase = rng.uniform(0.0, 2 * np.pi, size=(4, latent_dim))
        self.amp = amp
        self.sigma = sigma
        self.training_latents = rng.normal(0.3, 0.8, size=(40, latent_dim))

    # --- the linear map, numpy float64 -------------------------------------------------------
    def design(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A (K, 4, D), b (K, 4)) in mm."""
        xn = (np.asarray(points_mm, dtype=np.float64) - self.center) / self.scale
        a = self.amp * np.cos(np.einsum("sdi,ki->ksd", self.freq, xn) + self.phase)
        b = self.scale * (np.linalg.norm(xn, axis=1)[:, None] - self.radii[None, :])
        return a, b

    def sdf_mm_numpy(self, points_mm, z):
        a, b = self.design(points_mm)
        z = np.asarray(z, dtype=np.float64)
        if z.ndim == 1:
            return np.einsum("ksd,d->ks", a, z) + b
        return np.einsum("ksd,bd->bks", a, z) + b[None]

    def sdf_mm_torch(self, points_mm, z):
        import torch

        xn = (points_mm.to(torch.float32) - torch.as_tensor(self.center, dtype=torch.float32)) / self.scale
        freq = torch.as_tensor(self.freq, dtype=torch.float32)
        phase = torch.as_tensor(self.phase, dtype=torch.float32)
        a = self.amp * torch.cos(torch.einsum("sdi,ki->ksd", freq, xn) + phase)
        b = self.scale * (torch.linalg.norm(xn, dim=1)[:, None] - torch.as_tensor(self.radii, dtype=torch.float32))
        if z.dim() == 1:
            return torch.einsum("ksd,d->ks", a, z) + b
        return torch.einsum("ksd,bd->bks", a, z) + b[None]

    def jax_sdf_mm(self, points_mm, z):
        import jax.numpy as jnp

        xn = (jnp.asarray(points_mm, jnp.float32) - jnp.asarray(self.center, jnp.float32)) / self.scale
        a = self.amp * jnp.cos(jnp.einsum("sdi,ki->ksd", jnp.asarray(self.freq, jnp.float32), xn)
                               + jnp.asarray(self.phase, jnp.float32))
        b = self.scale * (jnp.linalg.norm(xn, axis=1)[:, None] - jnp.asarray(self.radii, jnp.float32))
        return jnp.einsum("ksd,d->ks", a, z) + b

    def prior(self, kind: str = "paper", sigma: float | None = None):
        d = self.latent_dim
        if kind == "paper":
            s = self.sigma if sigma is None else sigma
            return np.zeros(d), s * s * np.eye(d)
        if kind == "data":
            lat = self.training_latents
            return lat.mean(0), np.cov(lat, rowvar=False) + 1e-3 * np.eye(d)
        raise ValueError(kind)

    def mesh(self, z, surface: int, resolution: int = 32):
        from skimage.measure import marching_cubes

        lin = np.linspace(-1.0, 1.0, resolution) * self.scale
        grid = np.stack(np.meshgrid(lin, lin, lin, indexing="ij"), -1).reshape(-1, 3) + self.center
        vol = self.sdf_mm_numpy(grid, z)[:, surface].reshape(resolution, resolution, resolution)
        step = lin[1] - lin[0]
        verts, faces, _, _ = marching_cubes(vol, 0.0, spacing=(step, step, step))
        return verts + lin[0] + self.center, faces

    # --- the exact posterior ------------------------------------------------------------------
    def exact_posterior(self, obs: Observation, zeta2=1.0, prior="paper", sigma=None, likelihood="mean"):
        """(mean (D,), cov (D, D)) of the Gaussian posterior of eq. (11)."""
        a, b = self.design(obs.points)
        rows = a[np.arange(len(obs)), obs.surface]  # (K, D)
        off = b[np.arange(len(obs)), obs.surface] - obs.sdf
        c = len(obs) if likelihood == "mean" else 1
        mu, cov = self.prior(prior, sigma)
        p = np.linalg.inv(cov)
        h = rows.T @ rows / (c * zeta2) + p
        cov_post = np.linalg.inv(h)
        return cov_post @ (p @ mu - rows.T @ off / (c * zeta2)), cov_post


def make_observation(atlas: LinearAtlas, k: int = 60, noise: float = 0.5, seed: int = 1,
                     surfaces=(0, 1, 2, 3)) -> Observation:
    """K points near the zero level sets of a random latent, with N(0, noise^2) target noise."""
    rng = np.random.default_rng(seed)
    surface = rng.choice(np.asarray(surfaces), size=k)
    dirs = rng.normal(size=(k, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pts = atlas.center + atlas.scale * atlas.radii[surface][:, None] * dirs
    return Observation(points=pts, surface=surface, sdf=rng.normal(0.0, noise, size=k), seed=seed)


@pytest.fixture
def linear_atlas():
    return LinearAtlas()


@pytest.fixture
def make_obs():
    return make_observation
