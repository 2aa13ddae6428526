"""run_numpyro's compiled programs are reused across fits of the same size: same draws as a fresh
sampler, and a refit adds no memory mappings (what exhausted long-lived workers' vm.max_map_count)."""

import numpy as np

from shapeuq.methods import numpyro_engine
from shapeuq.methods.numpyro_engine import Kernel, Schedule, run_numpyro
from shapeuq.runners.worker import map_count


def potential(theta, data):
    """A Gaussian centred on the mean of the data points (the data are a program argument)."""
    (points,) = data
    return 0.5 * ((theta - points.mean(0)) ** 2).sum() / 0.3


def test_reused_sampler_gives_a_fresh_samplers_numbers_and_no_new_mappings():
    import jax.numpy as jnp

    rng = np.random.default_rng(0)
    init = rng.normal(size=(2, 3)).astype(np.float32)
    datasets = [(jnp.asarray(rng.normal(loc=i, size=(10, 3)), jnp.float32),) for i in range(3)]
    opts = dict(kernel=Kernel("nuts", max_tree_depth=4), schedule=Schedule(30, 40), seed=4)
    fresh = [run_numpyro(potential, init, data=d, **opts) for d in datasets]
    key = ("test-reuse", 10)
    reused = [run_numpyro(potential, init, data=datasets[0], reuse=key, **opts)]
    before = map_count()
    reused += [run_numpyro(potential, init, data=d, reuse=key, **opts) for d in datasets[1:]]
    growth = map_count() - before
    assert sum(k[0] == key for k in numpyro_engine._SAMPLERS) == 1
    for a, b in zip(fresh, reused):
        np.testing.assert_array_equal(a.samples, b.samples)
        assert a.grad_evals == b.grad_evals and a.step_size == b.step_size
    # the draws follow their own data: the chains sit near each data set's mean
    for d, r in zip(datasets, reused):
        assert np.abs(r.samples.mean((0, 1)) - np.asarray(d[0]).mean(0)).max() < 0.5
    assert growth < 20, f"two reused fits added {growth} memory mappings"


def test_other_sizes_and_settings_get_their_own_programs():
    import jax.numpy as jnp

    init = np.zeros((1, 3), np.float32)
    small = (jnp.ones((5, 3), jnp.float32),)
    large = (jnp.ones((8, 3), jnp.float32),)
    key = ("test-sizes",)
    run_numpyro(potential, init, data=small, reuse=key, schedule=Schedule(5, 5))
    run_numpyro(potential, init, data=large, reuse=key, schedule=Schedule(5, 5))
    run_numpyro(potential, init, data=large, reuse=key, schedule=Schedule(5, 6))
    assert sum(k[0] == key for k in numpyro_engine._SAMPLERS) == 3
