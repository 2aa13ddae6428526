"""The cohort's population: healthy hearts match published reference statistics, and every
pathological heart meets its kind's definition on its measured mesh."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.datasets import cohort, generator, stats


def _coarse_sub_cohort(n: int = 60) -> dict[str, np.ndarray]:
    """Voxel measures (2 mm) of n healthy parameter draws with the cohort's sex/size stratification."""
    rng = np.random.default_rng(3)
    rows = []
    for i in range(n):
        sex = generator.SEXES[i % 2]
        size = generator.size_factor(sex, ((i // 2) + 0.5) / (n // 2))
        rows.append(generator.coarse_measures(generator.sample_params(rng, "healthy", sex, size), 2.0))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_coarse_volumes_agree_with_the_meshes(heart):
    """The voxel estimate used below is checked against the exact mesh volumes of a built heart."""
    coarse = generator.coarse_measures(heart.params, 2.0)
    exact = stats.measure(heart)
    for key in ("lv_volume_ml", "rv_volume_ml", "lv_myocardium_ml"):
        assert coarse[key] == pytest.approx(exact[key], rel=0.03), key


def test_healthy_population_matches_the_reference_statistics():
    m = _coarse_sub_cohort()
    for key, (mean, sd, _) in stats.TARGETS.items():
        assert abs(m[key].mean() / mean - 1) <= stats.TARGET_TOLERANCE, (key, m[key].mean(), mean)
        assert abs(m[key].std(ddof=1) / sd - 1) <= stats.TARGET_TOLERANCE, (key, m[key].std(ddof=1), sd)
    # size is the dominant mode: LV and RV cavity volumes rise together across the population
    assert np.corrcoef(m["lv_volume_ml"], m["rv_volume_ml"])[0, 1] > 0.7
    assert np.corrcoef(m["lv_volume_ml"], m["lv_myocardium_ml"])[0, 1] > 0.7


def test_built_heart_has_realistic_walls(heart):
    m = stats.measure(heart)
    (lo, hi), _ = stats.WALL_TARGETS["lv_wall_mm"]
    assert lo - 0.5 <= m["lv_wall_mm"] <= hi  # one heart of a population whose mean is in range
    assert m["lv_wall_apex_mm"] < m["lv_wall_mm"]  # thinner at the apex
    (lo, hi), _ = stats.WALL_TARGETS["rv_wall_mm"]
    assert lo <= m["rv_wall_mm"] <= hi


def test_definitions_reject_a_healthy_heart(heart):
    m = stats.measure(heart)
    for kind in ("dcm", "hcm", "rv-dilated"):
        assert stats.definition_failures(kind, m), kind


@pytest.mark.parametrize("shape_id", ["dcm-0", "hcm-0", "rv-dilated-0"])
def test_pathological_heart_meets_its_definition(shape_id, private_cache):
    from shapeuq.datasets import meshcheck

    shape = cohort.get_shape(shape_id)
    kind = shape.params["kind"]
    assert kind == cohort.kind_of(shape_id)
    assert stats.definition_failures(kind, stats.measure(shape)) == []
    for s in range(4):
        v, f = shape.mesh(s)
        assert meshcheck.is_watertight(f) and shape.volume(s) > 0
        assert len(meshcheck.self_intersections(v, f)) == 0


@pytest.mark.slow
def test_every_pathological_heart_meets_its_definition(private_cache):
    for shape_id in cohort.shape_ids("test-ood"):
        shape = cohort.get_shape(shape_id)
        assert stats.definition_failures(shape.params["kind"], stats.measure(shape)) == [], shape_id
