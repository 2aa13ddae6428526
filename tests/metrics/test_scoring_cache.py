"""Metrics share one mesh per (surface, resolution) and one predictive per point set, with the
same values as without sharing."""

import numpy as np
import pytest

from shapeuq.core.types import Reconstruction
from shapeuq.metrics.calibration import calibration, calibration_distance, evaluation_points
from shapeuq.metrics.geometry import geometry
from shapeuq.metrics.localisation import localisation

OPTIONS = {"resolution": 64, "max_points": 200}


def counting(sphere_rec):
    class Counting(sphere_rec):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.calls = {"mesh": 0, "predictive": 0}

        def _mesh(self, surface, resolution):
            self.calls["mesh"] += 1
            return super()._mesh(surface, resolution)

        def _predictive(self, points, surface):
            self.calls["predictive"] += 1
            # a point-dependent spread, so that localisation has something to rank
            pred = super()._predictive(points, surface)
            return type(pred)(mean=pred.mean + 0.1 * np.sin(points[:, 0]), std=0.2 + 0.1 * np.abs(np.cos(points[:, 1])))

        def in_units(self, units):
            return type(self)(self.radius, self.covers, self.std, self.subdivisions)
    return Counting


def score(shape, rec):
    out = {}
    out.update(geometry(shape, None, rec, n_points=2000, resolution=64))
    out.update(calibration(shape, None, rec, **OPTIONS))
    out.update({k: v for k, v in localisation(shape, None, rec, **OPTIONS).items() if not isinstance(v, np.ndarray)})
    out.update(calibration_distance(shape, None, rec, **OPTIONS))
    return out


def test_cached_scores_equal_uncached_scores(shape20, sphere_rec):
    cls = counting(sphere_rec)
    cached, uncached = cls(21.0, subdivisions=3), cls(21.0, subdivisions=3)
    uncached.caching = False
    a, b = score(shape20, cached), score(shape20, uncached)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=0, abs=0), k
    # uncached: geometry, calibration and localisation mesh every surface; cached: once each
    assert cached.calls["mesh"] == 4 and uncached.calls["mesh"] == 12
    # calibration and localisation score the same points: one predictive per surface
    assert cached.calls["predictive"] == 4 and uncached.calls["predictive"] == 8


def test_shared_arrays_are_read_only(shape20, sphere_rec):
    rec = sphere_rec(21.0, subdivisions=3)
    v, f = rec.mesh(0, 64)
    assert rec.mesh(0, 64)[0] is v
    pts, truth = evaluation_points(shape20, rec, 0, "mesh_nodes", max_points=50, resolution=64)
    pred = rec.predictive(pts, 0)
    assert rec.predictive(pts.copy(), 0) is pred  # the same points, not the same array object
    assert rec.predictive(pts[:10], 0) is not pred
    for arr in (v, f, pts, truth, pred.mean, pred.std):
        with pytest.raises(ValueError):
            arr[0] = 0


def test_a_failed_mesh_fails_every_metric_without_meshing_again(sphere_rec):
    class Failing(sphere_rec):
        calls = 0

        def _mesh(self, surface, resolution):
            type(self).calls += 1
            raise ValueError("the level set is empty")

    rec = Failing(21.0)
    for _ in range(3):
        with pytest.raises(ValueError, match="empty"):
            rec.mesh(1, 64)
    assert Failing.calls == 1


def test_clear_cache_and_predictive_cache_bound(sphere_rec):
    rec = sphere_rec(21.0, subdivisions=2)
    pts = np.random.default_rng(0).normal(size=(Reconstruction.PREDICTIVE_CACHE_SIZE + 3, 1, 3)) * 20
    preds = [rec.predictive(p, 0) for p in pts]
    assert rec.predictive(pts[-1], 0) is preds[-1]
    assert rec.predictive(pts[0], 0) is not preds[0]  # the oldest was dropped
    rec.clear_cache()
    assert rec.predictive(pts[-1], 0) is not preds[-1]
