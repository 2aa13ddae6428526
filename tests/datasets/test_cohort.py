"""Cohort ids, caching, registration and DeepSDF training samples."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.core.registry import DATASETS
from shapeuq.datasets import cohort


def test_ids_and_split():
    assert cohort.shape_ids("test") == ["test-0", "test-1", "test-2", "test-3"]
    train = cohort.shape_ids("train")
    assert len(train) == 40 and train[0] == "train-00" and train[-1] == "train-39"
    assert len(cohort.shape_ids("all")) == 44
    with pytest.raises(ValueError, match="unknown split"):
        cohort.shape_ids("val")
    with pytest.raises(ValueError, match="unknown synthetic shape id"):
        cohort.get_shape("test-7")
    with pytest.raises(ValueError, match="unknown synthetic shape id"):
        cohort.get_shape("train-40")


def test_cached_heart_is_reloaded_identically(heart, private_cache):
    path = cohort._shape_path("test-0", 0)
    assert path.exists() and cohort.COHORT_VERSION in str(path)
    again = cohort.get_shape("test-0")
    for s in range(4):
        np.testing.assert_array_equal(again.vertices[s], heart.vertices[s])
        np.testing.assert_array_equal(again.faces[s], heart.faces[s])
    assert again.params == heart.params


def test_registered_dataset(heart, private_cache):
    ds = DATASETS.get("synthetic")
    assert ds.ids("test") == cohort.shape_ids("test")
    assert ds.load("test-0").id == "test-0"


def test_training_samples(heart, private_cache):
    a = cohort.training_samples("test-0", n_near=4000, n_uniform=400)
    assert a["points"].shape == (4400, 3) and a["sdf"].shape == (4400, 4)
    assert a["points"].dtype == np.float32 and a["sdf"].dtype == np.float32
    np.testing.assert_allclose(a["sdf"], heart.sdf_all(a["points"]), atol=1e-4)
    near = a["sdf"][:4000]
    # each surface gets 1000 near points; the nearest of the 4 surfaces is within a few sigma
    assert (np.abs(near).min(axis=1) < 3 * 3.0).mean() > 0.97
    per = np.abs(near.reshape(4, 1000, 4))
    for s in range(4):  # points drawn around surface s are close to it
        assert np.median(per[s, :, s]) < 2.0
    box = a["sdf"][4000:]
    assert (box > 0).all(axis=1).mean() > 0.3  # uniform box points: mostly outside every surface
    b = cohort.training_samples("test-0", n_near=4000, n_uniform=400)  # from the cache
    np.testing.assert_array_equal(a["points"], b["points"])
