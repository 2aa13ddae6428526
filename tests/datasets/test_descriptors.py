"""Shape descriptors: RV wrap on spheres (closed form), base tilt against the generator's
parameter, the widest arc, and the real frames beside cohort hearts."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.datasets import descriptors
from shapeuq.datasets.shape import Shape


def _sphere(radius, centre):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    return np.asarray(m.vertices) + centre, np.asarray(m.faces)


def test_rv_wrap_and_reach_of_two_spheres():
    """An RV sphere of radius r whose centre is d from the LV axis subtends 2 asin(r / d)."""
    parts = [_sphere(20.0, [0, 0, 0]), _sphere(28.0, [0, 0, 0]), _sphere(20.0, [-35.0, 0, 0]), _sphere(23.0, [-35.0, 0, 0])]
    shape = Shape("spheres", [v for v, _ in parts], [f for _, f in parts])
    assert descriptors.rv_wrap_deg(shape) == pytest.approx(np.degrees(2 * np.arcsin(20.0 / 35.0)), abs=0.5)
    assert descriptors.rv_reach(shape) == pytest.approx((28.0 + 20.0) / 56.0, abs=0.01)


def test_widest_arc():
    assert descriptors.widest_arc_deg(np.radians([350.0, 10.0, 30.0])) == pytest.approx(40.0)
    assert descriptors.widest_arc_deg(np.radians(np.arange(0.0, 360.0, 10.0))) == pytest.approx(350.0)


def test_base_tilt_is_the_generators(heart):
    assert descriptors.base_tilt_deg(heart) == pytest.approx(heart.params["base_tilt_deg"], abs=1.5)


def test_real_frames_beside_cohort_hearts(heart):
    from shapeuq.datasets import real

    rows = descriptors.beside_cohort({"patient1-ed": descriptors.describe(real.load_frame("patient1-ed").shape)},
                                     {heart.id: descriptors.describe(heart), "twin": descriptors.describe(heart)})
    assert [r["descriptor"] for r in rows] == list(descriptors.DESCRIPTORS)
    by = {r["descriptor"]: r for r in rows}
    assert by["lv_volume_ml"]["patient1-ed_outside"] == (by["lv_volume_ml"]["patient1-ed"] != by["lv_volume_ml"]["cohort_min"])
    table = descriptors.markdown(rows)
    assert table.count("\n") == len(rows) + 1 and "patient1-ed" in table.splitlines()[0]
