"""Surface maps colour each heart on its own scale (a healthy heart's 1 mm errors stay visible beside a
pathological heart's 14 mm), show each heart from two opposite sides and draw the observed points of
the near side on the coloured surfaces."""

from types import SimpleNamespace

import numpy as np
import trimesh
from PIL import Image

from shapeuq.publisher.surface_maps import (VIEWS, SurfaceMap, colour_scales, facing, plot_coords, rv_azimuth,
                                            surface_maps)


def view(label, heart, err, rng):
    ico = trimesh.creation.icosphere(subdivisions=2, radius=30.0)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    return SurfaceMap(label, heart, [v], [f], [rng.uniform(0, 1, len(v))], [rng.uniform(0, err, len(v))],
                      ["lv_endo"], points=v[::7] * 1.02, rv_azimuth=180.0)


def test_each_heart_has_its_own_colour_scale_and_two_sides(tmp_path):
    rng = np.random.default_rng(0)
    grid = [[view(m, "test-0 (healthy)", 1.0, rng), view(m, "test-ood-0 (DCM)", 14.0, rng)] for m in ("nuts", "laplace")]
    scales = colour_scales([v for row in grid for v in row])
    for heart, top in (("test-0 (healthy)", 1.0), ("test-ood-0 (DCM)", 14.0)):  # the 95th percentile of U(0, top)
        vals = np.concatenate([v.error[0] for row in grid for v in row if v.heart == heart])
        assert scales[heart, "error"] == np.percentile(vals, 95) and abs(scales[heart, "error"] - 0.95 * top) < 0.05 * top
    one = surface_maps(grid[:1], tmp_path / "one.png", "one method")
    two = surface_maps(grid, tmp_path / "maps.png", "two hearts")
    (w1, h1), (w2, h2) = Image.open(one).size, Image.open(two).size
    assert w1 == w2 and w1 > h1  # 2 hearts x (std, error) columns; one method: its two sides as two rows
    assert len(VIEWS) == 2 and abs(abs(VIEWS[1][1] - VIEWS[0][1]) - 180) < 1e-9  # opposite sides
    assert h2 > 1.6 * h1  # a second method adds its two rows


def test_the_near_side_is_the_cameras_half():
    pts = plot_coords(np.array([[10.0, 0, 0], [-10.0, 0, 0], [0, 0, 10.0], [0, 0, -10.0], [0, 10.0, 0]]))
    # matplotlib's azimuth 0 looks from +x; plot coordinates put the data's z second (the long axis y is up)
    assert facing(pts, np.zeros(3), 0.0, elev=0.0).tolist() == [True, False, False, False, False]
    assert facing(pts, np.zeros(3), 80.0, elev=0.0).tolist() == [True, False, True, False, False]
    assert facing(pts, np.zeros(3), 0.0, elev=60.0).tolist() == [True, False, False, False, True]


def test_rv_azimuth_points_from_the_lv_to_the_rv_in_the_short_axis_plane():
    box = lambda c: np.asarray(c, float) + np.random.default_rng(1).normal(0, 0.1, (50, 3))  # noqa: E731
    shape = SimpleNamespace(vertices=[box([5, 0, 0]), box([5, 0, 0]), box([-20, 30, 0]), box([-20, 30, 0])])
    assert abs(rv_azimuth(shape) - 180.0) < 1.0  # RV on -x, whatever its height on the long axis
    shape.vertices[2] = box([5, 0, 25])
    assert abs(rv_azimuth(shape) - 90.0) < 1.0
    assert rv_azimuth(SimpleNamespace(vertices=[box([0, 0, 0])])) is None


def test_a_std_in_implicit_units_gets_a_scale_of_its_own(tmp_path):
    rng = np.random.default_rng(2)
    mm, implicit = view("laplace", "test-0", 1.0, rng), view("spsr", "test-0", 1.0, rng)
    implicit.std, implicit.std_unit = [0.01 * s for s in implicit.std], "implicit units"
    scales = colour_scales([mm, implicit])
    assert scales["test-0", "std"] == np.percentile(mm.std[0], 95)  # the mm scale is the mm views' alone
    assert scales["test-0", "std", "implicit units"] == np.percentile(implicit.std[0], 95)
    assert scales["test-0", "error"] == np.percentile(np.concatenate(mm.error + implicit.error), 95)
    assert surface_maps([[mm], [implicit]], tmp_path / "units.png", "units").exists()
