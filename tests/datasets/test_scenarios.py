"""Observation scenarios: counts, noise along normals, sparsity ranges, normals."""

from __future__ import annotations

import inspect
import json

import numpy as np
import pytest

from shapeuq.core.registry import SCENARIOS
from shapeuq.datasets import normals
from shapeuq.datasets import scenarios as sc


def test_registered_with_json_defaults():
    for name in ("surface_points", "sparsity", "lv_only"):
        fn = SCENARIOS.get(name)
        defaults = {k: p.default for k, p in inspect.signature(fn).parameters.items()
                    if p.default is not inspect.Parameter.empty}
        assert {"sigma", "normals", "normal_noise_deg"} <= set(defaults)
        json.dumps(defaults)


def test_surface_points_counts_labels_and_targets(heart):
    obs = sc.surface_points(heart, np.random.default_rng(0), n=203, surfaces=[0, 2, 3])
    assert len(obs) == 203 and obs.surfaces_present == (0, 2, 3)
    areas = np.array([heart.area(s) for s in (0, 2, 3)])
    np.testing.assert_allclose(np.bincount(obs.surface, minlength=4)[[0, 2, 3]], 203 * areas / areas.sum(), atol=1)
    np.testing.assert_array_equal(obs.sdf, 0.0)
    np.testing.assert_allclose(obs.points, obs.true_points)
    d = heart.sdf_all(obs.points)[np.arange(len(obs)), obs.surface]
    assert np.abs(d).max() < 1e-6
    assert obs.normals is None and obs.normals_source == "none"


def test_noise_is_along_the_normal_with_requested_sd(heart):
    sigma = 0.8
    obs = sc.surface_points(heart, np.random.default_rng(1), n=20000, surfaces=[1], sigma=sigma)
    step = obs.points - obs.true_points
    n = heart.normals(obs.true_points, 1)
    along = np.einsum("ij,ij->i", step, n)
    np.testing.assert_allclose(np.linalg.norm(step - along[:, None] * n, axis=1), 0.0, atol=1e-9)
    assert abs(along.std() / sigma - 1) < 0.03 and abs(along.mean()) < 0.03
    # the signed distance of the noisy point is the noise itself (the paper's eq. 7)
    d = heart.sdf(obs.points[:2000], 1)
    np.testing.assert_allclose(d.std() / sigma, 1.0, atol=0.06)


def test_same_rng_same_observation(heart):
    a = sc.sparsity(heart, np.random.default_rng(7), level=3, sigma=0.5, normals="oracle", normal_noise_deg=4.0)
    b = sc.sparsity(heart, np.random.default_rng(7), level=3, sigma=0.5, normals="oracle", normal_noise_deg=4.0)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.normals, b.normals)


@pytest.mark.parametrize("level", [1, 2, 3, 4, 5])
def test_sparsity_counts_and_y_range(heart, level):
    obs = sc.sparsity(heart, np.random.default_rng(level), level=level)
    assert len(obs) == 20 * level
    assert set(obs.surfaces_present) <= {0, 1}
    y = np.concatenate([heart.vertices[0][:, 1], heart.vertices[1][:, 1]])
    cut = y.min() + (y.max() - y.min()) * level / 5
    assert obs.true_points[:, 1].max() <= cut + 1e-9
    if level == 5:
        assert obs.true_points[:, 1].max() > cut - 10  # the whole range is used
    else:
        assert obs.true_points[:, 1].max() > cut - (y.max() - y.min()) / 5


def test_lv_only(heart):
    obs = sc.lv_only(heart, np.random.default_rng(8), n=150, sigma=0.3)
    assert len(obs) == 150 and obs.surfaces_present == (0, 1) and obs.scenario == "lv_only"


def test_oracle_normals_perturbation_angle(heart):
    obs = sc.surface_points(heart, np.random.default_rng(9), n=4000, normals="oracle", normal_noise_deg=6.0)
    # |N(0, s^2)| has mean s * sqrt(2 / pi)
    assert abs(obs.normal_error_deg - 6.0 * np.sqrt(2 / np.pi)) < 0.3
    exact = sc.surface_points(heart, np.random.default_rng(9), n=50, normals="oracle")
    assert exact.normal_error_deg < 1e-6 and exact.normals_source == "oracle"


def test_estimated_normals_of_dense_clean_cloud(heart):
    rng = np.random.default_rng(10)
    p, n = heart.sample_surface(2000, 1, rng)
    err = normals.angular_error_deg(normals.estimate_normals(p), n)
    assert np.median(err) < 3.0 and err.mean() < 6.0 and (err > 90).mean() < 0.01
    obs = sc.surface_points(heart, rng, n=400, surfaces=[0], normals="estimated")
    assert obs.normals_source == "estimated" and 0 < obs.normal_error_deg < 20


def test_bad_parameters_are_explained(heart):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="level must be 1..5"):
        sc.sparsity(heart, rng, level=6)
    with pytest.raises(ValueError, match="normals must be one of"):
        sc.surface_points(heart, rng, normals="guessed")
    with pytest.raises(ValueError, match="at least 5 points"):
        sc.surface_points(heart, rng, n=8, normals="estimated")


def test_allocate_is_exact():
    c = sc.allocate(10, np.array([1.0, 1.0, 1.0]))
    assert c.sum() == 10 and c.max() - c.min() <= 1
