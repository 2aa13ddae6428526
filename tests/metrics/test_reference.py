"""Accuracy against a reference posterior on known Gaussians and mixtures, and the reference cache."""

import numpy as np
import pytest

from shapeuq.metrics.reference import (ReferenceCache, compare_to_reference, energy_distance, energy_test,
                                       observation_digest, reference_directions, reference_key)

D = 12


def _posterior(rng):
    q = np.linalg.qr(rng.normal(size=(D, D)))[0]
    cov = (q * np.geomspace(9.0, 0.04, D)) @ q.T
    return rng.normal(size=D), cov


def test_energy_distance_brute_force():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(7, 3)), rng.normal(size=(5, 3)) + 1.0
    pair = lambda a, b: np.mean([np.linalg.norm(u - v) for u in a for v in b])  # noqa: E731
    assert energy_distance(x, y) == pytest.approx(2 * pair(x, y) - pair(x, x) - pair(y, y), rel=1e-12)


def test_energy_test_p_values_are_uniform_under_the_null():
    rng = np.random.default_rng(1)
    ps = [energy_test(rng.normal(size=(30, 2)), rng.normal(size=(30, 2)), permutations=99, seed=i)[1] for i in range(60)]
    assert 0.35 < np.mean(ps) < 0.65 and np.mean(np.array(ps) < 0.05) < 0.15


def test_directions_are_the_reference_principal_axes():
    rng = np.random.default_rng(2)
    ref = rng.normal(size=(20000, 3)) * [3.0, 1.0, 0.2]
    dirs, sd = reference_directions(ref, 2)
    np.testing.assert_allclose(np.abs(dirs), [[1, 0, 0], [0, 1, 0]], atol=0.02)
    np.testing.assert_allclose(sd, [3.0, 1.0], rtol=0.03)


def test_std_ratio_is_unbiased_where_the_leading_directions_are_noise():
    """An isotropic 64-d posterior: in-sample leading directions would make a correct row's std
    look about 10 % narrow; cross-fitted, the ratios centre on 1."""
    rng = np.random.default_rng(5)
    out = compare_to_reference(rng.normal(size=(8000, 64)), rng.normal(size=(8000, 64)), permutations=50)
    assert 0.97 < float(np.mean(out["std_ratio"])) < 1.03 and out["std_ratio_min"] > 0.93


def test_correct_sampler_is_accepted_and_mis_scaled_rows_are_rejected():
    rng = np.random.default_rng(3)
    mean, cov = _posterior(rng)
    ref = rng.multivariate_normal(mean, cov, size=4000)
    good = compare_to_reference(ref, rng.multivariate_normal(mean, cov, size=1000), seed=1)
    assert good["mean_error_max"] < 0.2 and 0.85 < good["std_ratio_min"] <= good["std_ratio_max"] < 1.15
    assert good["energy_p"] > 0.05
    exact = compare_to_reference(ref, mean=mean, cov=cov, seed=1)  # a Gaussian row (e.g. Laplace)
    assert exact["mean_error_max"] < 0.1 and exact["energy_p"] > 0.05
    narrow = compare_to_reference(ref, mean=mean, cov=0.64 * cov, seed=1)  # std x 0.8
    np.testing.assert_allclose(narrow["std_ratio"], 0.8, rtol=0.06)
    assert narrow["energy_p"] < 0.01
    wide = compare_to_reference(ref, mean=mean, cov=1.5625 * cov, seed=1)  # std x 1.25
    np.testing.assert_allclose(wide["std_ratio"], 1.25, rtol=0.06)
    assert wide["energy_p"] < 0.01


def _mixture(rng, n, weight, mean, cov, shift):
    first = rng.random(n) < weight
    x = rng.multivariate_normal(mean, cov, size=n)
    x[~first] += shift
    return x


def test_equal_weight_mixture_is_told_from_the_correctly_weighted_one():
    rng = np.random.default_rng(4)
    mean, cov = np.zeros(D), np.eye(D) * 0.25
    shift = np.zeros(D)
    shift[0] = 4.0  # two modes 8 sd apart
    ref = _mixture(rng, 4000, 0.9, mean, cov, shift)
    right = compare_to_reference(ref, _mixture(rng, 1000, 0.9, mean, cov, shift), seed=2)
    equal = compare_to_reference(ref, _mixture(rng, 1000, 0.5, mean, cov, shift), seed=2)
    assert right["energy_p"] > 0.05 and right["mean_error_max"] < 0.2
    assert equal["energy_p"] < 0.01 and equal["mean_error_max"] > 1.0 and equal["std_ratio_max"] > 1.4


def test_bad_inputs_are_explained():
    ref = np.random.default_rng(5).normal(size=(50, 3))
    with pytest.raises(ValueError, match="not both"):
        compare_to_reference(ref)
    with pytest.raises(ValueError, match="dimensions"):
        compare_to_reference(ref, np.zeros((10, 4)))
    with pytest.raises(ValueError, match="mean"):
        compare_to_reference(ref, mean=np.zeros(2), cov=np.eye(2))


def test_reference_cache_is_keyed_on_the_posterior(tmp_path):
    obs = (np.ones((4, 3)), np.array([0, 1, 2, 3]), np.zeros(4))
    base = dict(atlas_sha256="a" * 64, prior_sha256="missing", observation_sha256=observation_digest(*obs),
                likelihood="sum", prior="data", sigma=None, zeta2=1.0)
    key, definition = reference_key(**base)
    assert reference_key(**base) == (key, definition)  # deterministic
    moved = (obs[0] + 1e-9, obs[1], obs[2])
    for change in ({"observation_sha256": observation_digest(*moved)}, {"zeta2": "inferred"}, {"prior": "paper"},
                   {"likelihood": "mean"}, {"atlas_sha256": "b" * 64}, {"prior_sha256": "c" * 64}, {"sigma": 2.0}):
        assert reference_key(**{**base, **change})[0] != key, change
    cache = ReferenceCache(tmp_path / "refs")
    assert cache.load(key, definition) is None
    draws = np.random.default_rng(6).normal(size=(4, 10, 3)).astype(np.float32)
    cache.save(key, definition, draws, {"rhat_max": 1.002})
    got, info = cache.load(key, definition)
    np.testing.assert_array_equal(got, draws)
    assert info["rhat_max"] == 1.002 and info["definition"] == definition
    other_key, other = reference_key(**{**base, "zeta2": 2.0})
    (tmp_path / "refs" / f"{other_key}.npz").write_bytes((tmp_path / "refs" / f"{key}.npz").read_bytes())
    (tmp_path / "refs" / f"{other_key}.json").write_text((tmp_path / "refs" / f"{key}.json").read_text())
    with pytest.raises(ValueError, match="another posterior"):
        cache.load(other_key, other)
    with pytest.raises(ValueError, match="atlas_sha256"):
        reference_key(**{**base, "atlas_sha256": ""})
