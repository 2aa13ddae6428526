"""The headline calibration is scored on points of the truth, the same for every method of a cell."""

import numpy as np
import pytest
from scipy.stats import norm

from shapeuq.metrics.calibration import LEVELS, calibration, calibration_truth, level_column


class Recording:
    """Wraps a reconstruction and records the points its predictive is asked for."""

    def __init__(self, rec):
        self.rec, self.asked = rec, []
        self.covers = rec.covers

    def predictive(self, points, surface):
        self.asked.append((surface, np.array(points)))
        return self.rec.predictive(points, surface)

    def mesh(self, *a, **k):
        raise AssertionError("the truth-set calibration must not need the method's mesh")


def test_columns_are_the_gt_surface_and_gt_band_scores(shape20, sphere_rec):
    rec = sphere_rec(21.0, std=1.0)
    out = calibration_truth(shape20, None, rec, max_points=800, seed=3)
    surf = calibration(shape20, None, rec, points="gt_surface", max_points=800, seed=3)
    band = calibration(shape20, None, rec, points="gt_band", max_points=800, seed=3)
    assert out["ece_truth"] == surf["ece"] and out["crps_band_mm"] == band["crps_mm"]
    assert out["ac90_truth"] == surf[level_column(0.9)] and out["sharpness90_band_mm"] == band["sharpness90_mm"]
    # closed form on the true surface: mean -1 mm, std 1 mm -> 0 is covered iff z_{(1+q)/2} >= 1
    expected = np.mean(np.abs((norm.ppf(0.5 + LEVELS / 2) >= 1.0) - LEVELS))
    assert out["ece_truth"] == pytest.approx(expected, abs=0.01)


def test_every_method_is_scored_on_the_same_points_without_its_mesh(shape20, sphere_rec):
    # two reconstructions with different (and one empty) meshes: the same query points
    a, b = Recording(sphere_rec(21.0, std=1.0)), Recording(sphere_rec(18.0, std=0.3, empty=True))
    calibration_truth(shape20, None, a, max_points=300)
    calibration_truth(shape20, None, b, max_points=300)
    assert len(a.asked) == len(b.asked) == 8  # 4 surfaces x (truth, band)
    for (sa, pa), (sb, pb) in zip(a.asked, b.asked):
        assert sa == sb and np.array_equal(pa, pb)
