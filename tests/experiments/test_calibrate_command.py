"""`shapeuq calibrate` end to end with the tiny atlas: validation runs, the calibration file beside
the atlas, and the conformal method that reads it."""

import json

import numpy as np
import pytest

from shapeuq.core.types import Context

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def calibrated(on_tiny_copy):
    from shapeuq.experiments import calibrate

    return on_tiny_copy(calibrate.main, "--temperatures", "1,4", "--alpha", "0.5")


def test_calibration_file_holds_the_conformal_rank_of_its_scores(calibrated):
    from shapeuq.experiments import predictive_fit as pf
    from shapeuq.methods.calibrated import ConformalParams, calibration_key

    data = json.loads((calibrated / "tiny.calibration.json").read_text())
    entry = data["models"][calibration_key(ConformalParams())]
    (sc,) = entry["conformal"]["scenarios"].values()
    n = sc["n"]
    assert n == len(sc["shapes"]) >= 3 and sc["k"] == pf.conformal_rank(n, 0.5) and sc["guarantee"] == sc["k"] / (n + 1)
    for s, scores in enumerate(sc["surface"]["scores"]):
        assert sc["surface"]["scales"][s] == sorted(scores)[sc["k"] - 1]
    assert sc["heart"]["scale"] == sorted(sc["heart"]["scores"])[sc["k"] - 1]
    assert entry["temperature"]["temperature"] in (1.0, 4.0) and entry["inflation"]["scale"] > 0
    cv = entry["cross_validation"]
    assert len(cv["misfit_theta_loho"]) == len(cv["inflations"]) == len(entry["shapes"])
    assert all(lo < hi for lo, hi in cv["misfit_theta_interval95"])


def test_conformal_method_reads_it(calibrated):
    from shapeuq.core.registry import METHODS, SCENARIOS
    from shapeuq.datasets.cohort import get_shape
    from shapeuq.methods.deepsdf.atlas import load_atlas
    from shapeuq.runners.discovery import discover

    discover()
    atlas = load_atlas(calibrated / "tiny.safetensors")
    obs = SCENARIOS.get("surface_points")(get_shape("test-0"), np.random.default_rng(0), n=60)
    cls = METHODS.get("conformal-laplace")
    rec = cls(cls.make_params({})).run(obs, Context(seed=0, atlas=atlas))
    data = json.loads((calibrated / "tiny.calibration.json").read_text())
    (entry,) = data["models"].values()
    (sc,) = entry["conformal"]["scenarios"].values()
    assert [rec.diagnostics[f"conformal_scale_{s}"] for s in range(4)] == sc["surface"]["scales"]
