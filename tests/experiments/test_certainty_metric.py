"""RV certainty map and per-node arrays on a sphere 'heart' with known answers."""

import numpy as np
import pytest
import trimesh

from shapeuq.core.types import Predictive, Reconstruction
from shapeuq.datasets.shape import Shape
from shapeuq.metrics.certainty import band_probability, node_errors, rv_certainty


def sphere_shape(r=20.0):
    m = trimesh.creation.icosphere(subdivisions=4, radius=r)
    return Shape("sphere", [m.vertices] * 4, [m.faces] * 4)


class ShiftedSphere(Reconstruction):
    """Predictive samples of the SDF of spheres of radius r + N(shift, spread^2)."""

    def __init__(self, shape, shift=0.0, spread=0.0, n=64, seed=0):
        super().__init__(covers=(0, 1, 2, 3))
        self.shape, self.radii = shape, 20.0 + shift + spread * np.random.default_rng(seed).standard_normal(n)

    def _predictive(self, points, s):
        d = np.linalg.norm(points, axis=1)
        return Predictive(samples=d[None, :] - self.radii[:, None])

    def _mesh(self, s, resolution):
        m = trimesh.creation.icosphere(subdivisions=3, radius=float(self.radii.mean()))
        return m.vertices, m.faces


def test_band_probability_gaussian_matches_samples():
    rng = np.random.default_rng(0)
    mu, sd = np.array([0.0, 1.0, -2.0]), np.array([1.0, 0.5, 2.0])
    samples = mu + sd * rng.standard_normal((200000, 3))
    p_g = band_probability(Predictive(mean=mu, std=sd), 1.0)
    p_s = band_probability(Predictive(samples=samples), 1.0)
    assert np.allclose(p_g, p_s, atol=5e-3)


def test_exact_reconstruction_is_certain_and_complete():
    shape = sphere_shape()
    out = rv_certainty(shape, None, ShiftedSphere(shape), resolution=24)
    assert out["rv_cert_precision"] > 0.99 and out["rv_cert_recall"] > 0.99
    assert out["rv_certainty_slice"].shape == out["rv_true_sdf_slice"].shape


def test_wrong_or_vague_reconstructions_score_lower():
    shape = sphere_shape()
    exact = rv_certainty(shape, None, ShiftedSphere(shape), resolution=24)
    shifted = rv_certainty(shape, None, ShiftedSphere(shape, shift=10.0), resolution=24)
    vague = rv_certainty(shape, None, ShiftedSphere(shape, spread=8.0), resolution=24)
    assert shifted["rv_cert_f1"] < 0.1 and exact["rv_cert_f1"] > 0.99
    assert vague["rv_cert_mean_on_truth"] < exact["rv_cert_mean_on_truth"] - 0.3


def test_node_errors_arrays():
    shape = sphere_shape()
    out = node_errors(shape, None, ShiftedSphere(shape, shift=1.0, spread=0.5), max_nodes=2000)
    assert out["node_abs_sdf"].shape == (2000,) and out["node_std"].shape == (2000,)
    assert out["node_abs_sdf_median_mm"] == pytest.approx(1.0, abs=0.3)
    assert out["node_std_median_mm"] == pytest.approx(0.5, rel=0.3)
