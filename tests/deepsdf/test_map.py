"""MAP reconstruction: batched Adam against a closed form, and end to end on the toy atlas."""

import numpy as np
import pytest
import torch

from shapeuq.core.registry import METHODS
from shapeuq.core.types import Context, MethodUnavailable, Observation, ObservationError
from shapeuq.methods.deepsdf.map_method import DeepSDFMAP, fit_map, initial_codes
from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction


class Quadratic:
    """U(z) = 0.5 sum_d w_d (z_d - m_d)^2, batched like TorchPosterior; minimiser m in closed form."""

    def __init__(self, m, w):
        self.m, self.w, self.n_evals = torch.tensor(m), torch.tensor(w), 0

    def potential(self, z):
        self.n_evals += 1 if z.dim() == 1 else z.shape[0]
        return 0.5 * (self.w * (z - self.m) ** 2).sum(-1)


def test_fit_map_finds_the_closed_form_minimum_and_batches_exactly():
    post = Quadratic([1.0, -2.0, 0.5], [1.0, 4.0, 0.25])
    inits = torch.tensor([[0.0, 0.0, 0.0], [3.0, 1.0, -1.0], [-2.0, -4.0, 2.0]])
    z_best, all_z, values = fit_map(post, inits, steps=500, lr=0.05)
    torch.testing.assert_close(all_z, post.m.expand(3, 3), atol=1e-3, rtol=0)
    assert values.shape == (3,) and torch.all(values < 1e-5)
    assert post.n_evals == 3 * 501
    _, zb, _ = fit_map(post, inits, steps=50, lr=0.02)
    for i in range(3):  # batched Adam = M independent runs (Adam is elementwise)
        _, zi, _ = fit_map(post, inits[i:i + 1], steps=50, lr=0.02)
        torch.testing.assert_close(zi[0], zb[i])
    assert torch.equal(z_best, all_z[int(torch.argmin(values))])
    with pytest.raises(ValueError, match="steps >= 1"):
        fit_map(post, inits, steps=0, lr=0.1)


def _self_observation(atlas, z, n_per_surface=60, seed=0):
    """Points on the atlas's own level sets for code z (so the MAP can reach zero residual)."""
    rng = np.random.default_rng(seed)
    pts, surf = [], []
    for s in range(4):
        verts, _ = atlas.mesh(z, s, resolution=40)
        pick = rng.choice(len(verts), n_per_surface, replace=len(verts) < n_per_surface)
        pts.append(verts[pick])
        surf.append(np.full(n_per_surface, s))
    pts = np.concatenate(pts)
    return Observation(points=pts, surface=np.concatenate(surf), sdf=np.zeros(len(pts)))


def test_map_method_recovers_a_shape_of_the_atlas(toy_atlas):
    z_true = toy_atlas.training_latents[3]
    obs = _self_observation(toy_atlas, z_true)
    params = DeepSDFMAP.make_params({"n_inits": 4, "steps": 200, "lr": 0.05, "mesh_resolution": 32})
    rec = DeepSDFMAP(params).run(obs, Context(seed=3, atlas=toy_atlas))
    assert rec.covers == (0, 1, 2, 3)
    start = toy_atlas.sdf_mm_numpy(obs.points, rec.artifacts["map_inits"])
    start_rms = np.sqrt(np.mean(np.take_along_axis(start, obs.surface[None, :, None], 2) ** 2, axis=(1, 2)))
    pred = rec.predictive(obs.points, 0)
    assert np.all(pred.std == 0)
    resid = np.concatenate([rec.predictive(obs.points[obs.on(s)], s).mean for s in range(4)])
    assert np.sqrt(np.mean(resid**2)) < 0.5 and np.sqrt(np.mean(resid**2)) < 0.2 * start_rms.min()
    vals = rec.artifacts["map_objective_values"]
    assert rec.artifacts["map_optima"].shape == (4, toy_atlas.latent_dim) and vals.shape == (4,)
    assert rec.diagnostics["objective_best"] == pytest.approx(vals.min())
    assert rec.diagnostics["grad_evals"] == 4 * 200
    np.testing.assert_array_equal(rec.artifacts["latent_map"], rec.artifacts["map_optima"][np.argmin(vals)])
    verts, faces = rec.mesh("lv_endo")
    assert len(faces) > 0
    again = DeepSDFMAP(params).run(obs, Context(seed=3, atlas=toy_atlas))
    np.testing.assert_array_equal(again.artifacts["latent_map"], rec.artifacts["latent_map"])


def test_latent_reconstruction_with_samples(toy_atlas):
    z = toy_atlas.training_latents[:5]
    rec = LatentReconstruction(toy_atlas, z, mesh_resolution=24)
    pts = np.random.default_rng(0).uniform(-30, 30, (40, 3))
    pred = rec.predictive(pts, "rv_epi")
    assert pred.kind == "samples" and pred.samples.shape == (5, 40)
    for i in range(5):
        np.testing.assert_allclose(pred.samples[i], toy_atlas.sdf_mm_numpy(pts, z[i])[:, 3], rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(rec.z_mesh, z.mean(axis=0))
    with pytest.raises(ValueError, match="latent codes must have shape"):
        LatentReconstruction(toy_atlas, np.zeros((2, 3)))


def test_registration_params_and_errors(toy_atlas):
    assert METHODS.get("deepsdf-map") is DeepSDFMAP and "atlas" in DeepSDFMAP.needs
    with pytest.raises(ValueError, match="parameter .prior. of .deepsdf-map. must be one of paper, data, data-lw, got .flat."):
        DeepSDFMAP.make_params({"prior": "flat"})
    with pytest.raises(ValueError, match="unknown parameter"):
        DeepSDFMAP.make_params({"n_init": 3})
    obs = Observation(points=np.zeros((2, 3)), surface=[0, 1], sdf=[0, 0])
    with pytest.raises(MethodUnavailable, match="atlas"):
        DeepSDFMAP().run(obs, Context())
    empty = Observation(points=np.zeros((0, 3)), surface=[], sdf=[])
    with pytest.raises(ObservationError, match="at least one"):
        DeepSDFMAP().run(empty, Context(atlas=toy_atlas))
    rng = np.random.default_rng(0)
    draws = initial_codes(toy_atlas, 2000, rng, "data")
    mean, cov = toy_atlas.prior("data")
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=4 * np.sqrt(cov.diagonal().max() / 2000))
