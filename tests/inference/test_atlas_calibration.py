"""With the shipped atlas on a test heart: Laplace, HMC and NUTS are calibrated on the mesh nodes.

Slow (minutes): the paper's sampler settings scaled down (4 chains x (100 + 100); HMC 4 x (200 + 300), see HMC below; 5 MAPs), K = 200
points on all four surfaces of the first test heart, under the full noise model: the ordinary
Gaussian likelihood ("sum"), zeta^2 ~ U(0, 10) inferred jointly (the paper's noise inference), the
data prior, and the model's posterior predictive S(x, z) + N(0, zeta^2) ("observation"). With the
paper's tempered likelihood and the latent-only predictive the same samplers reach ECE 0.15-0.2
on this atlas (leaderboard/samplers.md): over-confident, the atlas's misfit exceeds the spread.
Prints ECE and R-hat so that `pytest -s` shows the numbers reported in the README.
"""

import numpy as np
import pytest

from shapeuq.core.types import Context, MethodUnavailable

pytestmark = pytest.mark.slow

MODEL = {"likelihood": "sum", "infer_noise": True, "prior": "data", "predictive": "observation"}
CHAINS = {"chains": 4, "warmup": 100, "samples": 100}
# HMC: with 100 warm-up steps one of the four chains ended with a step size about 10x smaller than the
# others (72 leapfrog steps per draw on average instead of 6; R-hat 1.06); with 200 it did not. A fixed
# trajectory of pi/2 moves each draw a quarter period, so HMC also needs more draws than NUTS for the
# same R-hat (100 per chain gave 1.06-1.07, with healthy step sizes)
HMC = {**CHAINS, "warmup": 200, "samples": 300}
SETTINGS = {
    "laplace": {"n_maps": 5, "map_steps": 300, "samples": 400},
    "hmc-numpyro": HMC,
    "nuts-numpyro": CHAINS,
    "hmc-pyro": HMC,
    "nuts-pyro": CHAINS,
}


@pytest.fixture(scope="module")
def heart():
    from shapeuq.datasets.cohort import get_shape, shape_ids
    from shapeuq.datasets.scenarios import surface_points
    from shapeuq.methods.deepsdf.atlas import load_atlas

    try:
        atlas = load_atlas("default")
    except MethodUnavailable as exc:  # the tiny atlas cannot mesh a heart closed: no mesh nodes to score
        pytest.skip(f"needs the trained default atlas: {exc}")
    shape = get_shape(shape_ids("test")[0])
    obs = surface_points(shape, np.random.default_rng(0), n=200)
    return atlas, shape, obs


@pytest.mark.parametrize("name", list(SETTINGS))
def test_calibrated_on_mesh_nodes(heart, name):
    import arviz as az

    import shapeuq.methods.laplace  # noqa: F401
    import shapeuq.methods.mcmc_numpyro  # noqa: F401
    import shapeuq.methods.mcmc_pyro  # noqa: F401
    from shapeuq.core.registry import METHODS
    from shapeuq.metrics.calibration import calibration

    atlas, shape, obs = heart
    cls = METHODS.get(name)
    rec = cls(cls.make_params({**MODEL, **SETTINGS[name], "n_predictive": 200})).fit(obs, Context(seed=0, atlas=atlas))
    scores = calibration(shape, obs, rec, points="mesh_nodes", max_points=400, resolution=64)
    draws = rec.artifacts["latent_samples"]
    rhat = float(np.max(az.rhat(az.convert_to_dataset({"z": draws}))["z"].values)) if draws.shape[0] > 1 else 1.0
    print(f"\n{name} ({atlas.name}): ECE {scores['ece']:.3f}, R-hat max {rhat:.3f}, "
          f"mean std {scores['mean_std_mm']:.2f} mm, diagnostics {rec.diagnostics}")
    assert scores["ece"] < 0.1
    assert rhat < 1.05
