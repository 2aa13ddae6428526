"""With the shipped atlas on a test heart, through the harness: Laplace, HMC and NUTS (both engines)
reach ECE < 0.1 on their mesh nodes and R-hat < 1.05.

Slow (over 10 min on 2 cores with the shipped atlas): a one-heart suite (`test-0`, 200 points on all four surfaces, the
`samplers` experiment's metrics) run by `shapeuq run`, then read back from the results store. The
paper's sampler settings scaled down: 4 chains x (100 warm-up + 200 draws) (the paper: 20 x (100 +
500)), HMC 200 warm-up steps (see HMC below), Laplace 5 MAPs x 400 draws; under the full noise
model: the ordinary Gaussian likelihood ("sum"), zeta^2 ~ U(0, 10) inferred jointly (the paper's
noise inference), the data prior, and the model's posterior predictive S(x, z) + N(0, zeta^2)
("observation"). The `samplers` page of the leaderboard has the same samplers under the paper's
tempered likelihood as well.
"""

import pytest

from shapeuq.core.types import MethodUnavailable
from shapeuq.cli import main
from shapeuq.runners.store import Store

# the one-heart suite runs inside the first test's fixture; with the shipped atlas it takes more than
# pytest's 600 s default on 2 cores
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]

MODEL = 'prior = "data", likelihood = "sum", infer_noise = true, predictive = "observation", n_predictive = 200'
CHAINS = "chains = 4, warmup = 100, samples = 200"
# HMC: with 100 warm-up steps one of four chains ended with a step size about 10x smaller than the
# others (72 leapfrog steps per draw on average instead of 6; R-hat 1.06); with 200 it did not
HMC = "chains = 4, warmup = 200, samples = 200"
SETTINGS = {
    "laplace": "n_maps = 5, map_steps = 300, samples = 400",
    "hmc-numpyro": HMC,
    "nuts-numpyro": CHAINS,
    "hmc-pyro": HMC,
    "nuts-pyro": CHAINS,
}


@pytest.fixture(scope="module")
def calibration_rows(tmp_path_factory):
    from shapeuq.methods.deepsdf.atlas import load_atlas

    try:
        load_atlas("default")
    except MethodUnavailable as exc:  # the tiny atlas cannot mesh a heart closed: no mesh nodes to score
        pytest.skip(f"needs the trained default atlas: {exc}")
    root = tmp_path_factory.mktemp("atlas-calibration")
    methods = "".join(f'\n[[experiments.samplers.methods]]\nmethod = "{m}"\nparams = {{ {s}, {MODEL} }}\n'
                      for m, s in SETTINGS.items())
    suite = root / "calibration.toml"
    suite.write_text(f'''name = "atlas-calibration"
description = "the samplers under the noise model on one test heart"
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
