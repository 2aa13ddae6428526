"""Reference rows: the oracle is calibrated by construction, the overconfident one is not.

Unit tests on a sphere (closed-form coverage), then end to end through the harness on the
cohort heart test-0: `shapeuq run` + `shapeuq publish`, oracle ECE < 0.02, overconfident > 0.25.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

from shapeuq.core.registry import METHODS
from shapeuq.core.types import Context, MethodUnavailable, Observation
from shapeuq.methods.references import Oracle, Overconfident
from shapeuq.metrics.calibration import LEVELS, calibration, level_column

PLUGINS = str(Path(__file__).parent / "plugins")
OBS = Observation(points=np.zeros((1, 3)), surface=[0], sdf=[0.0])


def fit(cls, shape, seed=0, **params):
    return cls(cls.make_params(params)).run(OBS, Context(seed=seed, truth=shape))


def test_registered_as_references_that_need_the_truth():
    for name in ("oracle", "overconfident"):
        cls = METHODS.get(name)
        assert cls.reference and cls.needs == frozenset({"truth"})
    with pytest.raises(MethodUnavailable, match="ground-truth"):
        Oracle().run(OBS, Context(seed=0))
    with pytest.raises(ValueError, match="parameter .sigma_mm. of .oracle. must be > 0.0, got 0.0"):
        Oracle.make_params({"sigma_mm": 0.0})


def test_oracle_is_calibrated_and_overconfident_matches_closed_form(shape20):
    oracle = calibration(shape20, OBS, fit(Oracle, shape20), points="gt_band", max_points=2000)
    assert oracle["ece"] < 0.02
    assert oracle["mean_std_mm"] == pytest.approx(0.5, rel=0.02)
    over = calibration(shape20, OBS, fit(Overconfident, shape20), points="gt_band", max_points=2000)
    # truth - mean ~ N(0, sigma^2), intervals from std sigma/4: AC(q) = 2 Phi(z_{(1+q)/2} / 4) - 1
    expected = 2 * norm.cdf(norm.ppf(0.5 + LEVELS[:-1] / 2) / 4) - 1
    got = np.array([over[level_column(q)] for q in LEVELS[:-1]])
    assert np.allclose(got, expected, atol=0.02)
    assert over["ece"] > 0.25
    assert over["sharpness90_mm"] == pytest.approx(oracle["sharpness90_mm"] / 4, rel=0.03)
    # CRPS (proper) prefers the calibrated row; sharpness alone would not
    assert oracle["crps_mm"] < over["crps_mm"]


def test_same_seed_same_numbers_and_mesh_is_ground_truth(shape20):
    pts = np.random.default_rng(0).normal(scale=20, size=(50, 3))
    a = fit(Oracle, shape20, seed=3, n_samples=20).predictive(pts, 1).samples
    b = fit(Oracle, shape20, seed=3, n_samples=20).predictive(pts, 1).samples
    c = fit(Oracle, shape20, seed=4, n_samples=20).predictive(pts, 1).samples
    assert a.shape == (20, 50) and np.array_equal(a, b) and not np.allclose(a, c)
    v, f = fit(Oracle, shape20).mesh(2)
    assert np.array_equal(v, shape20.vertices[2]) and np.array_equal(f, shape20.faces[2])


def test_end_to_end_through_the_harness(tmp_path, monkeypatch):
    from shapeuq.cli import main

    monkeypatch.syspath_prepend(PLUGINS)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([PLUGINS, *filter(None, [os.environ.get("PYTHONPATH")])]))
    suite = tmp_path / "refs.toml"
    suite.write_text(
        'name = "metrics-e2e"\nseed = 11\n[defaults]\ntimeout_s = 300\nrepetitions = 1\n'
        'dataset = "synthetic"\nshapes = ["test-0"]\n[experiments.metrics-e2e]\n'
        '[[experiments.metrics-e2e.methods]]\nmethod = "oracle"\n'
        '[[experiments.metrics-e2e.methods]]\nmethod = "overconfident"\n'
        '[[experiments.metrics-e2e.scenarios]]\nscenario = "metrics-e2e-surface"\n'
    )
    results, board = tmp_path / "results", tmp_path / "board"
    common = ["--plugin", "shapeuq_metrics_e2e", "--results", str(results)]
    assert main(["run", str(suite), "--jobs", "1", "--quiet", *common]) == 0
    assert main(["publish", *common, "--out", str(board)]) == 0
    with open(board / "metrics-e2e.csv") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert rows["oracle"]["reference"] == "1" and rows["overconfident"]["reference"] == "1"
    assert float(rows["oracle"]["ece"]) < 0.02
    assert float(rows["overconfident"]["ece"]) > 0.25
    assert float(rows["oracle"]["cd_mm"]) < 1e-6  # the references' mesh is the ground truth
    markdown = (board / "metrics-e2e.md").read_text()
    assert "oracle (reference)" in markdown and "overconfident (reference)" in markdown
    assert "| ece ↓ |" in markdown and "cd_mm [mm] ↓" in markdown and "crps_mm [mm] ↓" in markdown
    assert "ac_q50 →0.5" in markdown
