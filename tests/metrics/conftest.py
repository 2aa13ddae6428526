"""Fixtures for the metrics tests: sphere-based fake Shapes and reconstructions with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from shapeuq.core.types import Predictive, Reconstruction
from shapeuq.datasets.shape import Shape


def sphere(radius: float, subdivisions: int = 4, centre=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(centre), np.asarray(m.faces)


def sphere_shape(radius: float = 20.0, subdivisions: int = 4, sid: str = "sphere") -> Shape:
    v, f = sphere(radius, subdivisions)
    return Shape(sid, [v] * 4, [f] * 4)


class SphereReconstruction(Reconstruction):
    """Mesh: a sphere of `radius`; predictive: Gaussian with mean = SDF of that sphere and a given std."""

    def __init__(self, radius: float, covers=(0, 1, 2, 3), std: float = 0.0, subdivisions: int = 4,
                 empty: bool = False):
        super().__init__(covers=covers)
        self.radius, self.std, self.subdivisions, self.empty = radius, std, subdivisions, empty

    def _predictive(self, points, surface):
        return Predictive(mean=np.linalg.norm(points, axis=1) - self.radius, std=np.full(len(points), self.std))

    def _mesh(self, surface, resolution):
        if self.empty:
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        return sphere(self.radius, self.subdivisions)


@pytest.fixture(scope="module")
def shape20() -> Shape:
    return sphere_shape(20.0)


@pytest.fixture(scope="session")
def make_sphere():
    """sphere(radius, subdivisions=4, centre=(0, 0, 0)) -> (vertices, faces)."""
    return sphere


@pytest.fixture(scope="session")
def sphere_rec():
    """The SphereReconstruction class (pytest's importlib mode cannot import conftest directly)."""
    return SphereReconstruction


def _ar1(rng: np.random.Generator, phi: float, chains: int, draws: int, dims: int = 1) -> np.ndarray:
    x = np.empty((chains, draws, dims))
    x[:, 0] = rng.standard_normal((chains, dims))
    noise = rng.standard_normal((chains, draws, dims)) * np.sqrt(1 - phi**2)
    for t in range(1, draws):
        x[:, t] = phi * x[:, t - 1] + noise[:, t]
    return x


@pytest.fixture
def ar1():
    """ar1(rng, phi, chains, draws, dims=1): stationary Gaussian AR(1) chains (chains, draws, dims),
    x_t = phi x_{t-1} + sqrt(1 - phi^2) e_t, whose integrated autocorrelation time is (1 + phi) / (1 - phi)."""
    return _ar1
