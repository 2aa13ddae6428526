"""Reliability diagrams: one panel per method family (labelled variants together, the reference rows
apart), with a bootstrap band over hearts that is the table's bootstrap of each level's mean."""

import numpy as np
import pytest
from PIL import Image

from shapeuq.publisher import figures as figs
from shapeuq.publisher.bootstrap import bootstrap_mean


def cell(method, label, heart, ac, reference=False):
    return {"experiment": "samplers", "method": method, "method_label": label, "scenario": "surface_points",
            "scenario_label": "surface_points[n=100]", "scenario_params": {}, "shape": heart, "status": "ok",
            "reference": reference, "metrics": {c: float(v) for c, v in zip(figs.AC_COLUMNS, ac)},
            "artifacts": {}, "params": {}, "runtime_s": 1.0}


def test_the_band_is_the_bootstrap_interval_of_each_levels_mean_over_hearts():
    rng = np.random.default_rng(3)
    per_heart = np.clip(figs.LEVELS + rng.normal(0, 0.08, size=(5, len(figs.LEVELS))), 0, 1)
    lo, hi = figs.hearts_band(per_heart, seed=7)
    for j in range(len(figs.LEVELS)):
        s = bootstrap_mean(per_heart[:, j], seed=7)
        assert (lo[j], hi[j]) == pytest.approx((s.lo, s.hi), abs=1e-12)
    assert np.all(lo <= per_heart.mean(axis=0)) and np.all(per_heart.mean(axis=0) <= hi)
    assert np.all(hi - lo < np.ptp(per_heart, axis=0))  # an interval of the mean, narrower than the range
    assert np.isnan(figs.hearts_band(per_heart[:1])[0]).all()


def test_one_panel_per_method_family(tmp_path):
    q = figs.LEVELS
    rows = []
    for h in ("a", "b", "c"):
        rows += [cell("nuts-numpyro", "nuts-numpyro", h, q), cell("nuts-numpyro", "nuts-numpyro (noise model)", h, q ** 0.5),
                 cell("laplace", "laplace", h, q ** 2), cell("oracle", "oracle", h, q, reference=True),
                 cell("overconfident", "overconfident", h, q ** 3, reference=True)]
    assert [figs.method_family(r) for r in rows[:5]] == ["nuts-numpyro", "nuts-numpyro", "laplace",
                                                        "reference rows", "reference rows"]
    path = figs.calibration_curves(rows, tmp_path / "cal.png", "samplers")
    w, h = Image.open(path).size
    assert 2.4 < w / h < 3.6  # three panels side by side (nuts-numpyro, laplace, reference rows), not one
