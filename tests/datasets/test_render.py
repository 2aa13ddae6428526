"""The heart picture: a PNG with the LV (red) and RV (blue) myocardium visible."""

from __future__ import annotations

import numpy as np

from shapeuq.datasets import scenarios
from shapeuq.datasets.render import render_shape


def test_render_shape_writes_a_png_with_both_ventricles(tmp_path, heart):
    import matplotlib.image as mpimg

    obs = scenarios.sparsity(heart, np.random.default_rng(0), level=2)
    out = render_shape(heart, tmp_path / "sub" / "heart.png", observation=obs, dpi=50, resolution=90)
    img = mpimg.imread(out)[..., :3]
    assert img.shape[0] > 150 and img.shape[1] > 400
    red = (np.abs(img - np.array([0.80, 0.35, 0.35])) < 0.06).all(axis=-1).mean()
    blue = (np.abs(img - np.array([0.40, 0.55, 0.85])) < 0.06).all(axis=-1).mean()
    assert red > 0.01 and blue > 0.002
