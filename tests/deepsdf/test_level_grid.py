"""The level grid against the dense grid: same signs everywhere, same values where marching cubes
reads them, same meshes, fewer evaluations."""

import numpy as np
import pytest
from skimage.measure import marching_cubes

from shapeuq.methods.deepsdf.atlas import load_atlas
from shapeuq.methods.deepsdf.level_grid import level_grid, stride_for


def _dense(evaluate, axes):
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.asarray(evaluate(pts)).reshape(*[len(a) for a in axes], -1)


def _spheres(pts):
    """Two channels of exact signed distances: a sphere and a union of two small spheres."""
    a = np.linalg.norm(pts - [1.0, 0.0, 0.5], axis=1) - 20.0
    b = np.minimum(np.linalg.norm(pts - [-25.0, 10, 0], axis=1), np.linalg.norm(pts - [25.0, -5, 3], axis=1)) - 6.0
    return np.stack([a, b], axis=1)


def _mesh(vol):
    verts, faces, _, _ = marching_cubes(vol, level=0.0)
    return verts, faces


def test_stride_divides_the_axis():
    assert stride_for(64) == 3 and stride_for(65) == 4 and stride_for(33) == 4 and stride_for(3) is None
    assert stride_for(5) == 2  # (5 - 1) / 4 = 1 coarse cell is too few; 2 is the first that leaves two


@pytest.mark.parametrize("n", [64, 65, 61])
def test_exact_distances_give_the_dense_meshes(n):
    axes = [np.linspace(-40, 40, n), np.linspace(-35, 38, n), np.linspace(-30, 30, n)]
    dense = _dense(_spheres, axes)
    vals, evaluated = level_grid(_spheres, axes)
    assert evaluated < 0.6 * n ** 3  # most of the box is far from both surfaces
    assert np.array_equal(np.sign(vals), np.sign(dense))
    for c in range(2):
        v1, f1 = _mesh(dense[..., c])
        v2, f2 = _mesh(vals[..., c])
        assert np.array_equal(f1, f2) and np.allclose(v1, v2, atol=1e-9)


def test_unaligned_axes_are_evaluated_densely():
    axes = [np.linspace(-40, 40, 64), np.linspace(-40, 40, 65), np.linspace(-40, 40, 64)]
    vals, evaluated = level_grid(_spheres, axes)
    assert evaluated == 64 * 65 * 64 and np.array_equal(vals, _dense(_spheres, axes))


@pytest.mark.parametrize("which", [0, 7, 23])
def test_atlas_grid_matches_the_dense_grid(which):
    atlas = load_atlas("default")
    z = atlas.training_latents[which]
    bounds = atlas.default_bounds()
    axes = [np.linspace(bounds[0, i], bounds[1, i], 64) for i in range(3)]
    evaluate = lambda pts: atlas.sdf_mm_numpy(pts, z, engine=atlas.mesh_engine)  # noqa: E731
    dense = _dense(evaluate, axes)
    slopes = max(np.abs(np.diff(dense, axis=ax)).max() / (axes[ax][1] - axes[ax][0]) for ax in range(3))
    assert slopes < 2.0  # the bound level_grid assumes, with room
    vals, evaluated = level_grid(evaluate, axes)
    assert evaluated < 0.8 * 64 ** 3
    assert np.array_equal(np.sign(vals), np.sign(dense))
    for s in range(4):
        v1, f1 = _mesh(dense[..., s])
        v2, f2 = _mesh(vals[..., s])
        assert np.array_equal(f1, f2) and np.allclose(v1, v2, atol=1e-4)
