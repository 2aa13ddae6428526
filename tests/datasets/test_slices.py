"""The cmr_slices scenario: plane sections (against trimesh), resampling spacing, points on their
planes and surfaces, per-slice shift statistics, dropped cap/septum points, parameters."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from shapeuq.core.params import ParamError, coerce, function_specs
from shapeuq.core.registry import SCENARIOS
from shapeuq.datasets import slices
from shapeuq.datasets.slice_observation import SliceObservation


@pytest.fixture(scope="module")
def clean(heart):
    """The default study of test-0 without shift or noise."""
    return slices.cmr_slices(heart, np.random.default_rng(0), shift_sd_mm=0.0, sigma=0.0)


def test_plane_section_matches_trimesh():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=3, radius=30.0)
    origin, normal = np.array([0.0, 7.3, 0.0]), np.array([0.2, 1.0, -0.1])
    loops = slices.plane_section(mesh.vertices, mesh.faces, origin, normal)
    assert len(loops) == 1
    ours = loops[0]
    segments = trimesh.intersections.mesh_plane(mesh, normal / np.linalg.norm(normal), origin)
    theirs = np.unique(np.round(segments.reshape(-1, 3), 6), axis=0)
    assert len(theirs) == len(ours)
    d = np.linalg.norm(ours[:, None] - theirs[None], axis=2).min(axis=1)
    assert d.max() < 1e-5
    # consecutive loop points are joined by a face: the loop is ordered
    assert np.linalg.norm(np.diff(ours, axis=0), axis=1).max() < 2 * np.linalg.norm(mesh.edges_unique_length.max())


def test_resampling_spacing_on_a_circle():
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    circle = np.stack([40 * np.cos(t), np.zeros_like(t), 40 * np.sin(t)], axis=1)
    pts = slices.resample_loop(circle, 2.0, phase=0.7)
    length = np.linalg.norm(np.diff(np.vstack([circle, circle[:1]]), axis=0), axis=1).sum()
    assert len(pts) == int(np.ceil((length - 0.7) / 2.0))
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 2 * 40 * np.sin(1.0 / 40), rtol=1e-4)  # the chord of a 2 mm arc


def test_points_lie_on_their_planes_and_surfaces(heart, clean):
    assert isinstance(clean, SliceObservation)
    np.testing.assert_array_equal(clean.points, clean.true_points)
    sax, lax = clean.slices("sax"), clean.slices("lax")
    assert len(lax) == 3 and len(sax) >= 6
    heights = [float(np.median(clean.points[clean.slice_id == k][:, 1])) for k in sax]
    for k in sax:
        on = clean.points[clean.slice_id == k]
        assert np.ptp(on[:, 1]) < 1e-9  # y = const
    np.testing.assert_allclose(-np.diff(heights), 10.0, atol=1e-9)  # 8 mm slices + 2 mm gap
    for k, deg in zip(lax, (0.0, 60.0, 120.0)):
        th = np.radians(deg)
        normal = np.cross([-np.cos(th), 0.0, -np.sin(th)], [0.0, 1.0, 0.0])
        assert np.abs(clean.points[clean.slice_id == k] @ normal).max() < 1e-9  # planes through the y axis
    for s in range(4):
        assert np.abs(heart.sdf(clean.points[clean.on(s)], s)).max() < 1e-6
    assert clean.surfaces_present == (0, 1, 2, 3)


def test_in_plane_spacing_of_the_contours(clean):
    from scipy.spatial import cKDTree

    gaps = []
    for k in clean.slices():
        for s in range(4):
            p = clean.points[(clean.slice_id == k) & clean.on(s)]
            if len(p) > 10:
                gaps.append(cKDTree(p).query(p, k=2)[0][:, 1])
    assert abs(np.median(np.concatenate(gaps)) - 2.0) < 0.1


def test_valve_openings_and_duplicate_septum_are_not_contoured(heart, clean):
    from shapeuq.datasets.generator import basal_plane

    n, q = basal_plane(heart.params)
    assert ((clean.points - q) @ n).max() <= -slices.CAP_MARGIN_MM
    assert np.abs(heart.sdf(clean.points[clean.on(3)], 1)).min() > slices.SEPTUM_TOL_MM
    assert np.abs(heart.sdf(clean.points[clean.on(1)], 2)).min() > slices.SEPTUM_TOL_MM
    on_septum = np.abs(heart.sdf(clean.points[clean.on(2)], 1)) < slices.SEPTUM_TOL_MM
    assert on_septum.mean() > 0.1  # the septum is contoured, as RV endocardium


def test_each_slice_moves_rigidly_within_its_plane(heart, clean):
    shifted = slices.cmr_slices(heart, np.random.default_rng(0), shift_sd_mm=2.0, sigma=0.0)
    np.testing.assert_array_equal(shifted.true_points, clean.true_points)  # same planes and points
    for k in shifted.slices():
        d = (shifted.points - shifted.true_points)[shifted.slice_id == k]
        assert np.ptp(d, axis=0).max() < 1e-9  # one shift per slice
    sax = shifted.slice_id < len(shifted.slices("sax"))
    assert np.abs((shifted.points - shifted.true_points)[sax][:, 1]).max() < 1e-12  # in plane


def test_shift_and_noise_statistics():
    """misregister on 3000 slices: shifts and noise are N(0, sd^2) along each in-plane axis."""
    rng = np.random.default_rng(1)
    n_slices = 3000
    normals = list(rng.normal(size=(n_slices, 3)))
    slice_id = np.repeat(np.arange(n_slices), 2)
    moved = slices.misregister(np.zeros((2 * n_slices, 3)), slice_id, normals, 1.75, 0.0, rng)
    shifts = moved[::2]
    np.testing.assert_allclose(moved[1::2], shifts)
    normals = np.array(normals) / np.linalg.norm(normals, axis=1, keepdims=True)
    assert np.abs(np.einsum("ij,ij->i", shifts, normals)).max() < 1e-12
    r2 = (shifts ** 2).sum(axis=1) / 1.75 ** 2  # chi-square with 2 degrees of freedom
    assert stats.kstest(r2, stats.chi2(2).cdf).pvalue > 0.01
    noisy = slices.misregister(np.zeros((2 * n_slices, 3)), slice_id, list(normals), 0.0, 1.4, rng)
    r2 = (noisy ** 2).sum(axis=1) / 1.4 ** 2
    assert stats.kstest(r2, stats.chi2(2).cdf).pvalue > 0.01
    assert np.abs(noisy[::2] - noisy[1::2]).min() > 0  # independent per point


def test_seed_normals_and_subsampling(heart):
    a = slices.cmr_slices(heart, np.random.default_rng(5), max_points=300, normals="oracle")
    b = slices.cmr_slices(heart, np.random.default_rng(5), max_points=300, normals="oracle")
    np.testing.assert_array_equal(a.points, b.points)
    assert len(a) == 300 and a.normals.shape == (300, 3) and a.normal_error_deg < 1e-6
    held = a.select(a.slices("sax")[1::2])
    assert set(held.slice_id.tolist()) == set(a.slices("sax")[1::2]) and held.params["slices"] == held.slices()


def test_parameters_are_declared_and_checked():
    fn = SCENARIOS.get("cmr_slices")
    specs = function_specs(fn, 2)
    values = coerce(specs, {"slice_gap_mm": 0, "long_axis_deg": [0, 90]}, owner="cmr_slices", kind="scenario")
    assert values["slice_thickness_mm"] == 8.0 and values["slice_gap_mm"] == 0.0 and values["sigma"] == 1.4
    for bad, word in [({"slice_thickness_mm": 0}, "slice_thickness_mm"), ({"shift_sd_mm": -1}, "shift_sd_mm"),
                      ({"surfaces": ["lv_mid"]}, "surfaces"), ({"spacing": 3}, "unknown parameter")]:
        with pytest.raises(ParamError, match=word):
            coerce(specs, bad, owner="cmr_slices", kind="scenario")


def test_long_axis_angles_are_checked(heart):
    with pytest.raises(ValueError, match=r"long_axis_deg must list angles in \[0, 180\)"):
        slices.cmr_slices(heart, np.random.default_rng(0), long_axis_deg=[200.0])


def test_alternate_hold_out_keeps_every_other_sax_slice_and_two_lax_views(heart, clean):
    split = slices.cmr_slices(heart, np.random.default_rng(0), shift_sd_mm=0.0, sigma=0.0, hold_out="alternate")
    sax, lax = clean.slices("sax"), clean.slices("lax")
    assert split.slices() == sorted(sax[::2] + lax[:2])
    assert split.held_out.slices() == sorted(sax[1::2] + lax[2:]) and split.held_out.held_out is None
    both = np.concatenate([split.points, split.held_out.points])
    assert len(both) == len(clean) and len(np.unique(both, axis=0)) == len(clean)
    assert split.params["hold_out"] == "alternate"


def test_recorded_contours_of_a_real_frame(heart):
    from shapeuq.datasets import real

    shape = real.load_frame("patient2-es").shape
    obs = slices.cmr_slices(shape, np.random.default_rng(0), contours="recorded", max_points=500, hold_out="alternate")
    full = real.contour_observation(shape)
    assert len(obs) + len(obs.held_out) == 500 and obs.params["contours"] == "recorded"
    both = np.concatenate([obs.points, obs.held_out.points])
    assert len(np.unique(np.concatenate([both, full.points]), axis=0)) == len(np.unique(full.points, axis=0))
    simulated = slices.cmr_slices(shape, np.random.default_rng(0), max_points=200)  # the reference, sliced
    assert len(simulated) == 200
    with pytest.raises(ValueError, match="use dataset 'real'"):
        slices.cmr_slices(heart, np.random.default_rng(0), contours="recorded")
