"""Surface maps colour each heart on its own scale (a healthy heart's 1 mm errors stay visible beside a
pathological heart's 14 mm) and draw the observed points on the coloured surfaces."""

import numpy as np
import trimesh
from PIL import Image

from shapeuq.publisher.surface_maps import SurfaceMap, colour_scales, surface_maps


def view(label, heart, err, rng):
    ico = trimesh.creation.icosphere(subdivisions=2, radius=30.0)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    return SurfaceMap(label, heart, [v], [f], [rng.uniform(0, 1, len(v))], [rng.uniform(0, err, len(v))],
                      ["lv_endo"], points=v[::7] * 1.02)


def test_each_heart_has_its_own_colour_scale(tmp_path):
    rng = np.random.default_rng(0)
    grid = [[view(m, "test-0 (healthy)", 1.0, rng), view(m, "test-ood-0 (DCM)", 14.0, rng)] for m in ("nuts", "laplace")]
    scales = colour_scales([v for row in grid for v in row])
    for heart, top in (("test-0 (healthy)", 1.0), ("test-ood-0 (DCM)", 14.0)):  # the 95th percentile of U(0, top)
        vals = np.concatenate([v.error[0] for row in grid for v in row if v.heart == heart])
        assert scales[heart, "error"] == np.percentile(vals, 95) and abs(scales[heart, "error"] - 0.95 * top) < 0.05 * top
    out = surface_maps(grid, tmp_path / "maps.png", "two hearts")
    w, h = Image.open(out).size
    assert w > 1.5 * h  # 2 hearts x (std, error) panels per row, two method rows
