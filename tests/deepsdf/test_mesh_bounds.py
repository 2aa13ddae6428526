"""The meshing box follows the observation: it grows past observed points outside the training box
and is the training box exactly when every point lies inside it."""

import copy

import numpy as np
import pytest
from toy import radii, toy_sdf

from shapeuq.methods.deepsdf.atlas import MESH_MARGIN_MM, Atlas
from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction


def _sphere_points(i: int, surface: int, n: int = 200) -> np.ndarray:
    """Points on toy shape i's analytic sphere `surface` (lv_epi: centred at the origin)."""
    d = np.random.default_rng(3).normal(size=(n, 3))
    return radii(i)[surface] * d / np.linalg.norm(d, axis=1, keepdims=True)


def _with_box(atlas: Atlas, box: np.ndarray) -> Atlas:
    meta = copy.deepcopy(atlas.meta)
    meta["normalisation"]["box_mm"] = np.asarray(box).tolist()
    return Atlas(atlas.net, atlas.training_latents, meta, name="boxed")


def test_points_inside_keep_the_training_box_and_the_mesh_bit_for_bit(toy_atlas):
    z = toy_atlas.training_latents[1]
    pts = _sphere_points(1, 1)
    box = toy_atlas.default_bounds()
    assert np.all((pts > box[0]) & (pts < box[1]))
    assert np.array_equal(toy_atlas.bounds_for(pts), box)
    plain = LatentReconstruction(toy_atlas, z, mesh_resolution=24)
    followed = LatentReconstruction(toy_atlas, z, mesh_resolution=24, observed_points=pts)
    for s in (0, 1):  # the LV spheres (the toy atlas's small RV spheres vanish on this coarse grid)
        (v0, f0), (v1, f1) = plain.mesh(s), followed.mesh(s)
        assert np.array_equal(v0, v1) and np.array_equal(f0, f1)


def test_box_grows_only_on_the_sides_points_pass():
    class Box:
        bounds_for = Atlas.bounds_for

        def default_bounds(self):
            return np.array([[-10.0, -10.0, -10.0], [10.0, 10.0, 10.0]])

    pts = np.array([[-14.0, 0.0, 0.0], [0.0, 12.0, 9.0]])
    expected = np.array([[-14.0 - MESH_MARGIN_MM, -10.0, -10.0], [10.0, 12.0 + MESH_MARGIN_MM, 10.0]])
    np.testing.assert_array_equal(Box().bounds_for(pts), expected)
    with pytest.raises(ValueError, match="finite"):
        Box().bounds_for(np.array([[np.nan, 0.0, 0.0]]))


def test_a_heart_cut_open_by_the_training_box_is_meshed_whole_in_the_grown_box(toy_atlas):
    import trimesh

    i, s = 2, 1  # lv_epi, a sphere of radius 32 mm about the origin
    z = toy_atlas.training_latents[i]
    c = toy_atlas.center
    tight = _with_box(toy_atlas, np.stack([c - 25.0, c + 25.0]))  # a training box that cuts the sphere
    pts = _sphere_points(i, s)
    with pytest.raises(ValueError, match="open"):
        LatentReconstruction(tight, z, mesh_resolution=30).mesh(s)
    verts, faces = LatentReconstruction(tight, z, mesh_resolution=30, observed_points=pts).mesh(s)
    assert trimesh.Trimesh(verts, faces, process=True).is_watertight
    assert np.abs(toy_sdf(verts, i)[:, s]).mean() < 3.0  # on the analytic sphere, not on the box
