"""The `real` experiment: registered with its metrics, the held-out score on an oracle's fit of a
real frame, and its finding (held-out ECE against truth ECE across methods)."""

from __future__ import annotations

import numpy as np

from shapeuq.core.registry import EXPERIMENTS
from shapeuq.core.types import Context
from shapeuq.experiments.real import MIN_METHODS, heldout_agrees_with_truth


def _row(shape, label, held, truth, experiment="heldout-check"):
    return {"experiment": experiment, "status": "ok", "reference": False, "shape": shape, "method_label": label,
            "metrics": {"heldout_ece": held, "ece": truth}}


def test_registered_with_their_metrics():
    import shapeuq.experiments.real  # noqa: F401

    for name in ("real", "heldout-check"):
        assert EXPERIMENTS.get(name).metric_names()[0] == "heldout_slices"


def test_finding_ranks_methods_on_synthetic_hearts_only():
    agree = [_row(f"test-{i}", m, h, t) for i in range(2) for m, h, t in [("a", .1, .2), ("b", .2, .3), ("c", .3, .4)]]
    real_rows = [_row("patient1-ed", m, h, 1 - h, "real") for m, h in [("a", .1), ("b", .2), ("c", .3)]]
    assert heldout_agrees_with_truth(agree + real_rows).verdict == "agrees"  # real frames have no truth: left out
    flipped = [_row(r["shape"], r["method_label"], r["metrics"]["heldout_ece"], 1 - r["metrics"]["ece"]) for r in agree]
    assert heldout_agrees_with_truth(flipped).verdict == "disagrees"
    assert heldout_agrees_with_truth(agree[:MIN_METHODS - 1]).verdict == "not enough cells"


def test_heldout_score_of_a_real_frame():
    from shapeuq.core.registry import METHODS
    from shapeuq.datasets import real, slices
    from shapeuq.methods import references  # noqa: F401
    from shapeuq.metrics.heldout import heldout_slices

    shape = real.load_frame("patient1-es").shape
    obs = slices.cmr_slices(shape, np.random.default_rng(0), contours="recorded", hold_out="alternate")
    rec = METHODS.get("oracle")().run(obs, Context(seed=0, truth=shape))
    out = heldout_slices(shape, obs, rec, max_points=200)
    assert out["heldout_points"] == 200 and all(np.isfinite(v) for v in out.values())
    assert 0.5 < out["heldout_dist_mm"] < 3.0  # the held-out contours lie 1-2 mm from the fitted model


SUITE = """
name = "real-tiny"
description = "the real and heldout-check experiments, one oracle cell each"
seed = 0
atlas = "default"

[defaults]
timeout_s = 120
repetitions = 1
dataset = "synthetic"
shapes = ["test-0"]

[experiments.real]
dataset = "real"
shapes = ["patient2-es"]

[[experiments.real.methods]]
method = "oracle"
params = { n_samples = 50 }

[[experiments.real.scenarios]]
scenario = "cmr_slices"
params = { contours = "recorded", hold_out = "alternate", max_points = 300 }

[experiments.heldout-check]

[[experiments.heldout-check.methods]]
method = "oracle"
params = { n_samples = 50 }

[[experiments.heldout-check.scenarios]]
scenario = "cmr_slices"
params = { hold_out = "alternate", max_points = 300 }
"""


def test_a_suite_runs_both_experiments_cell_by_cell(tmp_path):
    """Planned from a suite file and run through the cell pipeline (observe, fit, score)."""
    from shapeuq.runners.cell import run_cell
    from shapeuq.runners.discovery import discover
    from shapeuq.runners.suite import load_suite

    discover()
    path = tmp_path / "real-tiny.toml"
    path.write_text(SUITE)
    suite = load_suite(str(path))
    assert suite.experiments == ["real", "heldout-check"]
    for cell in suite.cells:
        result = run_cell(cell)
        assert result.status == "ok", result.error
        m = result.metrics
        assert 0 <= m["heldout_ece"] <= 1 and m["heldout_points"] > 50 and np.isfinite(m["cd_mm"])
        assert "vol_lv_cavity_true_ml" in m
