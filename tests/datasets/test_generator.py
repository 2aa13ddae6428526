"""Generated hearts: closed, non-self-intersecting, nested surfaces with adult anatomy."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.datasets import generator, meshcheck, stats


def test_surfaces_are_watertight_and_clean(heart):
    import trimesh

    for s in range(4):
        v, f = heart.mesh(s)
        assert meshcheck.is_watertight(f)
        tm = trimesh.Trimesh(v, f, process=False)
        assert tm.is_watertight and tm.is_winding_consistent  # peer library
        assert heart.volume(s) > 0  # outward winding
        assert not meshcheck.degenerate_faces(v, f, 1e-6).any()
        assert len(meshcheck.self_intersections(v, f)) == 0


def test_no_self_intersections_open3d(heart):
    import open3d as o3d

    v, f = heart.mesh(0)
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    assert not m.is_self_intersecting()


@pytest.mark.slow
def test_no_self_intersections_open3d_all_surfaces(heart):
    import open3d as o3d

    for s in range(4):
        v, f = heart.mesh(s)
        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
        assert not m.is_self_intersecting(), f"surface {s} self-intersects"


def test_self_intersection_check_detects_a_crossing():
    import trimesh

    a = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    b = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    b.apply_translation([5.0, 0, 0])
    v = np.concatenate([a.vertices, b.vertices])
    f = np.concatenate([a.faces, b.faces + len(a.vertices)])
    assert len(meshcheck.self_intersections(v, f)) > 0
    assert len(meshcheck.self_intersections(np.asarray(a.vertices), np.asarray(a.faces))) == 0


def test_containment_and_disjoint_cavities(heart):
    rng = np.random.default_rng(0)
    allv = np.concatenate(heart.vertices)
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    q = lo + (hi - lo) * rng.random((60000, 3))
    d = heart.sdf_all(q)
    tol = 0.05  # shared walls (septum, basal caps) are meshed separately: simplification error
    assert (d[:, 0] < 0).sum() > 1000 and (d[:, 2] < 0).sum() > 1000
    assert d[d[:, 0] < 0, 1].max() < tol          # LV cavity inside LV epicardium
    assert d[d[:, 2] < 0, 3].max() < tol          # RV cavity inside RV epicardium
    assert d[d[:, 2] < 0, 1].min() > -tol         # RV cavity outside the LV myocardium
    assert not np.any((d[:, 0] < 0) & (d[:, 2] < 0))  # cavities disjoint
    assert d[d[:, 0] < 0, 3].min() > 5.0          # the LV cavity is a whole LV wall away from the RV


def test_rv_septum_lies_on_lv_epicardium_and_rv_wall_is_thinner(heart):
    on_epi = np.abs(heart.sdf(heart.vertices[2], 1)) < 0.1
    assert 0.2 < on_epi.mean() < 0.8  # a septal part and a free wall
    m = stats.measure(heart)
    assert m["rv_wall_mm"] < m["lv_wall_mm"]


def test_measured_anatomy_is_adult(heart):
    m = stats.measure(heart)
    for key, (_, _, rng) in stats.MEASURES.items():
        if rng is not None:
            assert rng[0] <= m[key] <= rng[1], f"{key} = {m[key]:.1f} outside {rng}"


@pytest.mark.slow
def test_simplification_error_is_small(heart, bf):
    """Distance from marching-cubes vertices (rebuilt here) to the simplified mesh, brute force."""
    axes, fields = generator._fields_on_grid(heart.params, heart.params["grid_mm"])
    mc = generator._marching_cubes(fields[0], axes, heart.params["grid_mm"])
    rng = np.random.default_rng(1)
    pts = np.asarray(mc.vertices)[rng.choice(len(mc.vertices), 150, replace=False)]
    err = bf.point_triangle_distance(pts, *heart.mesh(0))
    assert err.max() < 0.05
    assert len(heart.faces[0]) < len(mc.faces) / 2


def test_same_seed_same_heart_and_params_in_population():
    from shapeuq.datasets import cohort

    p1 = generator.sample_accepted_params(np.random.default_rng(cohort._seed_sequence("train-07", 3)))
    p2 = generator.sample_accepted_params(np.random.default_rng(cohort._seed_sequence("train-07", 3)))
    p3 = generator.sample_accepted_params(np.random.default_rng(cohort._seed_sequence("train-08", 3)))
    assert p1 == p2 and p1 != p3
    for name, (_, _, lo, hi) in generator.PARAM_DISTRIBUTIONS.items():
        scale = 1.0 if name in generator._ANGLES_AND_RATIOS else p1["size"]
        assert lo * scale <= p1[name] <= hi * scale
    assert len(generator.PARAM_DISTRIBUTIONS) >= 10
    v1, f1, _ = generator.generate_heart(p1)
    v2, f2, _ = generator.generate_heart(p2)
    for a, b in zip(v1 + f1, v2 + f2):
        np.testing.assert_array_equal(a, b)
