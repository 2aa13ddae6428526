"""With the shipped atlas on a test heart, through the harness: Laplace, HMC and NUTS (both engines)
reach ECE < 0.1 on their mesh nodes and R-hat < 1.05 under the paper's likelihood, and so does the
dense-metric NUTS under the full noise model.

Slow (about 10 min on 2 cores with the shipped atlas): a one-heart suite (`test-0`, 200 points on all
four surfaces, the `samplers` experiment's metrics) run by `shapeuq run`, then read back from the
results store. The paper's posterior (its tempered likelihood, the data prior, the latent
predictive) with its sampler settings scaled down: 4 chains x (150 warm-up + 300 draws) (the paper:
20 x (100 + 500)), NUTS trees of depth <= 5 as in the default suite, Laplace 5 MAPs x 400 draws.
Under the full noise model (the ordinary Gaussian likelihood, zeta^2 ~ U(0, 10) inferred jointly,
the posterior predictive S(x, z) + N(0, zeta^2)) the posterior is sharp and correlated: the
diagonal-metric samplers do not converge within a test's budget (4 x (100 + 200) ran past 30 min
on 2 cores with the Pyro rows' trees at depth 10), so only `nuts-numpyro-warm` (the Laplace
covariance as its metric, the default suite's setting) is held to it here; the `samplers` page of
the leaderboard has every sampler under both posteriors.
"""

import pytest

from shapeuq.core.types import MethodUnavailable
from shapeuq.cli import main
from shapeuq.runners.store import Store

# the one-heart suite runs inside the first test's fixture; with the shipped atlas it can take more
# than pytest's 600 s default on 2 cores
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]

PAPER = 'prior = "data", n_predictive = 200'
NOISE_MODEL = 'prior = "data", likelihood = "sum", infer_noise = true, predictive = "observation", n_predictive = 200'
CHAINS = "chains = 4, warmup = 150, samples = 300"
SETTINGS = {
    "laplace": f"n_maps = 5, map_steps = 300, samples = 400, {PAPER}",
    "hmc-numpyro": f"{CHAINS}, {PAPER}",
    "nuts-numpyro": f"{CHAINS}, max_tree_depth = 5, {PAPER}",
    "hmc-pyro": f"{CHAINS}, {PAPER}",
    "nuts-pyro": f"{CHAINS}, max_tree_depth = 5, {PAPER}",
    "nuts-numpyro-warm": f"chains = 4, warmup = 100, samples = 400, max_tree_depth = 8, {NOISE_MODEL}",
}


@pytest.fixture(scope="module")
def calibration_rows(tmp_path_factory):
    from shapeuq.methods.deepsdf.atlas import load_atlas

    try:
        load_atlas("default")
    except MethodUnavailable as exc:  # the tiny atlas cannot mesh a heart closed: no mesh nodes to score
        pytest.skip(f"needs the trained default atlas: {exc}")
    root = tmp_path_factory.mktemp("atlas-calibration")
    methods = "".join(f'\n[[experiments.samplers.methods]]\nmethod = "{m}"\nparams = {{ {s} }}\n'
                      for m, s in SETTINGS.items())
    suite = root / "calibration.toml"
    suite.write_text(f'''name = "atlas-calibration"
description = "the samplers under the paper's posterior and the dense-metric NUTS under the noise model, on one test heart"
seed = 0
atlas = "default"

[defaults]
timeout_s = 1200
dataset = "synthetic"
repetitions = 1
shapes = ["test-0"]

[experiments.samplers]
{methods}
[[experiments.samplers.scenarios]]
scenario = "surface_points"
params = {{ n = 200 }}
''')
    assert main(["run", str(suite), "--jobs", "2", "--quiet", "--results", str(root / "results")]) == 0
    with Store(root / "results") as store:
        rows = {r["method"]: r for r in store.rows(suite="atlas-calibration")}
    for r in rows.values():
        m = r["metrics"]
        print(f"\n{r['method']}: ECE {m.get('ece', float('nan')):.3f}, R-hat max {m.get('rhat_max', float('nan')):.3f}, "
              f"mean std {m.get('mean_std_mm', float('nan')):.2f} mm, grad evals {m.get('grad_evals')}, "
              f"runtime {r['runtime_s']:.0f} s")
    return rows


@pytest.mark.parametrize("name", list(SETTINGS))
def test_calibrated_on_mesh_nodes(calibration_rows, name):
    row = calibration_rows[name]
    assert row["status"] == "ok", row["error"]
    assert row["metrics"]["ece"] < 0.1
    if name != "laplace":  # Laplace draws are independent: no chains, no R-hat
        assert row["metrics"]["rhat_max"] < 1.05
