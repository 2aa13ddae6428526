"""The `real` experiment: registered with its metrics, the held-out score on an oracle's fit of a
real frame, and its finding (held-out ECE against truth ECE across methods)."""

from __future__ import annotations

import numpy as np

from shapeuq.core.registry import EXPERIMENTS
from shapeuq.core.types import Context
from shapeuq.experiments.real import MIN_METHODS, heldout_agrees_with_truth


def _row(shape, label, held, truth):
    return {"experiment": "real", "status": "ok", "reference": False, "shape": shape, "method_label": label,
            "metrics": {"heldout_ece": held, "ece": truth}}


def test_registered_with_its_metrics():
    import shapeuq.experiments.real  # noqa: F401

    assert EXPERIMENTS.get("real").metric_names()[0] == "heldout_slices"


def test_finding_ranks_methods_on_synthetic_hearts_only():
    agree = [_row(f"test-{i}", m, h, t) for i in range(2) for m, h, t in [("a", .1, .2), ("b", .2, .3), ("c", .3, .4)]]
    real_rows = [_row("patient1-ed", m, h, 1 - h) for m, h in [("a", .1), ("b", .2), ("c", .3)]]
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
