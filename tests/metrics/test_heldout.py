"""heldout_slices: a predictive calibrated by construction scores ECE near 0 at held-out points,
with the closed-form CRPS and distance; an overconfident one does not."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.core.types import ObservationError
from shapeuq.datasets.slice_observation import SliceObservation
from shapeuq.metrics.heldout import heldout_slices

SIGMA = 1.0


def _observation(k=4000, seed=0):
    """Points 20 mm from the centre displaced radially by N(0, SIGMA^2); odd slices held out."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = u * (20.0 + SIGMA * rng.standard_normal(k))[:, None]
    slice_id = rng.integers(0, 10, size=k)
    obs = SliceObservation(points=pts, surface=np.zeros(k, dtype=int), sdf=np.zeros(k), slice_id=slice_id,
                           slice_view={s: "sax" for s in range(10)})
    return obs.hold_out(range(1, 10, 2))


def test_calibrated_predictive_scores_near_zero_ece(shape20, sphere_rec):
    """Predictive N(|y| - 20, SIGMA^2) of the observed value 0 at y = x + e n, e ~ N(0, SIGMA^2):
    the observed value lies in the central q-interval with probability q."""
    obs = _observation()
    out = heldout_slices(shape20, obs, sphere_rec(20.0, covers=(0,), std=SIGMA), max_points=None)
    assert out["heldout_points"] == len(obs.held_out) > 1500
    assert out["heldout_ece"] < 0.025
    assert out["heldout_ac90"] == pytest.approx(0.9, abs=0.025)
    assert out["heldout_crps_mm"] == pytest.approx(SIGMA / np.sqrt(np.pi), rel=0.04)  # E CRPS = sigma / sqrt(pi)
    assert out["heldout_dist_mm"] == pytest.approx(SIGMA * np.sqrt(2 / np.pi), rel=0.04)  # E |e|


def test_overconfident_predictive_is_not_calibrated(shape20, sphere_rec):
    out = heldout_slices(shape20, _observation(), sphere_rec(20.0, covers=(0,), std=SIGMA / 4))
    assert out["heldout_ece"] > 0.3


def test_needs_held_out_slices_on_covered_surfaces(shape20, sphere_rec):
    obs = _observation()
    with pytest.raises(ObservationError, match="hold_out='alternate'"):
        heldout_slices(shape20, obs.held_out, sphere_rec(20.0))
    with pytest.raises(ObservationError, match="covers none of the held-out surfaces"):
        heldout_slices(shape20, obs, sphere_rec(20.0, covers=(1, 2)))


def test_max_points_subsamples_with_the_seed(shape20, sphere_rec):
    obs, rec = _observation(), sphere_rec(20.0, covers=(0,), std=SIGMA)
    a = heldout_slices(shape20, obs, rec, max_points=300, seed=1)
    assert a == heldout_slices(shape20, obs, rec, max_points=300, seed=1) and a["heldout_points"] == 300
