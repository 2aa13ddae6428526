"""Cohort ids, caching, registration and DeepSDF training samples."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.core.registry import DATASETS
from shapeuq.datasets import cohort


def test_ids_and_split():
    test = cohort.shape_ids("test")
    assert len(test) == 12 and test[0] == "test-0" and test[-1] == "test-11"
    train = cohort.shape_ids("train")
    assert len(train) == 60 and train[0] == "train-00" and train[-1] == "train-59"
    assert cohort.shape_ids("val") == [f"val-{i}" for i in range(8)]
    ood = cohort.shape_ids("test-ood")
    assert ood == ["dcm-0", "dcm-1", "hcm-0", "hcm-1", "rv-dilated-0", "rv-dilated-1"]
    assert [cohort.kind_of(i) for i in ood] == ["dcm", "dcm", "hcm", "hcm", "rv-dilated", "rv-dilated"]
    assert {cohort.kind_of(i) for i in train + test + cohort.shape_ids("val")} == {"healthy"}
    everything = cohort.shape_ids("all")
    assert len(everything) == len(set(everything)) == 60 + 8 + 12 + 6
    with pytest.raises(ValueError, match="unknown split"):
        cohort.shape_ids("validation")
    for bad in ("test-12", "train-60", "train-5", "val-8", "dcm-2", "test-01"):
        with pytest.raises(ValueError, match="unknown synthetic shape id"):
            cohort.get_shape(bad)


def test_healthy_splits_alternate_sexes_and_stratify_sizes():
    from scipy.stats import norm

    for split in ("train", "test"):
        ids = cohort.shape_ids(split)
        for sex_code, sex in enumerate(("male", "female")):
            mine = ids[sex_code::2]
            sizes = sorted(cohort._sex_and_size(i, 0, np.random.default_rng(0)) for i in mine)
            assert {s for s, _ in sizes} == {sex}
            median, log_sd = __import__("shapeuq.datasets.generator", fromlist=["x"]).SIZE_DISTRIBUTIONS[sex]
            q = norm.cdf(np.log(np.array([z for _, z in sizes]) / median) / log_sd)
            # one heart per quantile stratum: the midpoints (k + 0.5) / n, each exactly once
            np.testing.assert_allclose(np.sort(q), (np.arange(len(mine)) + 0.5) / len(mine), atol=1e-9)


def test_dataset_describes_itself():
    text = DATASETS.get("synthetic").description
    for word in ("biventricular", "train: 60 healthy", "test: 12 healthy", "2 dcm", "2 hcm", "2 rv-dilated"):
        assert word in text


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
