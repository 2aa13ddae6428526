"""User meshes: file round trips, labelled inputs, and a clear error for each bad mesh."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.core.types import SURFACES
from shapeuq.datasets import meshcheck
from shapeuq.datasets.meshes import (MeshValidationError, cap_holes, load_labelled_mesh, load_labelled_volume,
                                     load_shape, shape_from_meshes)


def test_file_round_trip_ply_obj_stl_vtk(tmp_path, heart):
    import meshio
    import trimesh

    paths = {}
    for s, (name, ext) in enumerate(zip(SURFACES, ["ply", "obj", "stl", "vtk"])):
        paths[name] = tmp_path / f"{name}.{ext}"
        v, f = heart.mesh(s)
        if ext == "vtk":
            meshio.write(paths[name], meshio.Mesh(v, [("triangle", f)]))
        else:
            trimesh.Trimesh(v, f, process=False).export(paths[name])
    shape = load_shape(paths, shape_id="mine")
    q = np.random.default_rng(0).normal(scale=30.0, size=(500, 3))
    np.testing.assert_allclose(shape.sdf_all(q), heart.sdf_all(q), atol=1e-3)  # STL stores float32
    assert shape.id == "mine" and shape.params["units"] == "mm"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_shape([tmp_path / "nope.ply"] * 4)


def _surfaces(heart):
    return {SURFACES[s]: heart.mesh(s) for s in range(4)}


def _spheres():
    """A toy heart of icospheres: LV r 20 / 28 mm at the origin, RV r 15 / 18 mm beside it."""
    import trimesh

    out = {}
    for name, r, cx in (("lv_endo", 20, 0), ("lv_epi", 28, 0), ("rv_endo", 15, 50), ("rv_epi", 18, 50)):
        m = trimesh.creation.icosphere(subdivisions=3, radius=r)
        out[name] = (np.asarray(m.vertices) + [cx, 0, 0], np.asarray(m.faces))
    return out


def test_missing_surface():
    surf = _spheres()
    del surf["rv_epi"]
    with pytest.raises(MeshValidationError, match="missing surface.*rv_epi"):
        shape_from_meshes(surf)


def test_open_surface_error_and_cap(heart):
    surf = _surfaces(heart)
    v, f = surf["lv_endo"]
    top = v[f].mean(axis=1)[:, 1] > v[:, 1].max() - 1.5  # cut the basal cap open
    surf["lv_endo"] = (v, f[~top])
    with pytest.raises(MeshValidationError, match="lv_endo is not watertight.*repair=True"):
        shape_from_meshes(surf)
    shape = shape_from_meshes(surf, repair=True)
    assert meshcheck.is_watertight(shape.faces[0]) and "capped 1 hole(s)" in shape.params["repairs"]["lv_endo"]
    assert abs(shape.volume(0) - heart.volume(0)) / heart.volume(0) < 0.03


def test_cap_holes_closes_a_cut_sphere():
    import trimesh

    sph = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    keep = sph.triangles_center[:, 2] < 5.0
    v, f, holes = cap_holes(np.asarray(sph.vertices), np.asarray(sph.faces)[keep])
    assert holes == 1 and meshcheck.is_watertight(f)
    closed = trimesh.Trimesh(v, f, process=False)
    assert closed.is_watertight and closed.volume > 0


def test_degenerate_faces():
    surf = _spheres()
    v, f = surf["rv_endo"]
    surf["rv_endo"] = (v, np.concatenate([f, [[f[0, 0], f[0, 0], f[0, 1]]]]))
    with pytest.raises(MeshValidationError, match="rv_endo: 1 degenerate faces"):
        shape_from_meshes(surf)
    shape = shape_from_meshes(surf, repair=True)
    assert len(shape.faces[2]) == len(f)


def test_heart_in_metres_or_centimetres_is_refused_unless_units_say_so():
    surf = {k: (v / 1000.0, f) for k, (v, f) in _spheres().items()}
    with pytest.raises(MeshValidationError, match='looks like metres; pass units="m"'):
        shape_from_meshes(surf, crossing_tol_mm=None)
    shape = shape_from_meshes(surf, units="m")
    np.testing.assert_allclose(shape.sdf(np.zeros((1, 3)), 1), [-28.0], atol=0.5)
    assert shape.volume(0) > 30.0  # mL: r 20 mm gives 33.5 mL, not the 0 mL of an unscaled metre heart
    with pytest.raises(MeshValidationError, match='looks like centimetres; pass units="cm"'):
        shape_from_meshes({k: (v / 10.0, f) for k, (v, f) in _spheres().items()})
    with pytest.raises(MeshValidationError, match='micrometres; pass units="um"'):
        shape_from_meshes({k: (v * 1000.0, f) for k, (v, f) in _spheres().items()}, crossing_tol_mm=None)


def test_one_surface_in_metres_among_mm_is_refused_by_name(tmp_path):
    import trimesh

    surf = _spheres()
    v, f = surf["rv_endo"]
    surf["rv_endo"] = (v / 1000.0, f)  # the whole heart still looks like mm
    with pytest.raises(MeshValidationError, match=r"surface rv_endo is 0\.0\d+ mm across, \d+x smaller.*metres"):
        shape_from_meshes(surf, crossing_tol_mm=None)
    surf["rv_endo"] = (v / 10.0, f)
    with pytest.raises(MeshValidationError, match="surface rv_endo .*centimetres"):
        shape_from_meshes(surf, crossing_tol_mm=None)
    paths = {}
    for name, (vv, ff) in _spheres().items():
        paths[name] = tmp_path / f"{name}.ply"
        trimesh.Trimesh(vv / 1000.0 if name == "lv_epi" else vv, ff, process=False).export(paths[name])
    with pytest.raises(MeshValidationError, match=r"surface lv_epi \(from '.*lv_epi\.ply'\).*metres"):
        load_shape(paths)


def test_crossing_surfaces():
    surf = _spheres()
    surf["lv_endo"], surf["lv_epi"] = surf["lv_epi"], surf["lv_endo"]
    with pytest.raises(MeshValidationError, match="LV endocardium pokes out of the LV epicardium"):
        shape_from_meshes(surf)


def test_self_intersecting_surface():
    import trimesh

    a = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    v = np.concatenate([a.vertices, a.vertices + [4.0, 0, 0]])
    f = np.concatenate([a.faces, a.faces + len(a.vertices)])
    surf = _spheres()
    surf["rv_epi"] = (v * 5, f)
    with pytest.raises(MeshValidationError, match="rv_epi intersects itself"):
        shape_from_meshes(surf)


def test_labelled_surface_mesh(tmp_path, heart):
    import meshio

    off = np.cumsum([0] + [len(v) for v in heart.vertices])
    v = np.concatenate(heart.vertices)
    f = np.concatenate([heart.faces[s] + off[s] for s in range(4)])
    lab = np.concatenate([np.full(len(heart.faces[s]), 10 * (s + 1)) for s in range(4)])
    path = tmp_path / "heart.vtk"
    meshio.write(path, meshio.Mesh(v, [("triangle", f)], cell_data={"label": [lab]}))
    shape = load_labelled_mesh(path, {"lv_endo": 10, "lv_epi": 20, "rv_endo": 30, "rv_epi": 40})
    for s in range(4):
        assert abs(shape.volume(s) - heart.volume(s)) < 1e-6
    with pytest.raises(MeshValidationError, match="no triangles with label 50"):
        load_labelled_mesh(path, {"lv_endo": 50, "lv_epi": 20, "rv_endo": 30, "rv_epi": 40})


def test_labelled_volume_of_spheres_matches_closed_form():
    """LV: spheres r 10 / 14 mm; RV: spheres r 8 / 10 mm beside it; volumes vs 4/3 pi r^3."""
    sp = 0.5
    x, y, z = np.meshgrid(np.arange(-18, 40, sp), np.arange(-18, 18, sp), np.arange(-18, 18, sp), indexing="ij")
    r_lv = np.sqrt(x ** 2 + y ** 2 + z ** 2)
    r_rv = np.sqrt((x - 27) ** 2 + y ** 2 + z ** 2)
    labels = np.zeros(x.shape, dtype=np.int8)
    labels[r_lv < 14] = 2
    labels[r_lv < 10] = 1
    labels[r_rv < 10] = 4
    labels[r_rv < 8] = 3
    shape = load_labelled_volume(labels, {"lv_endo": [1], "lv_epi": [1, 2], "rv_endo": 3, "rv_epi": [3, 4]},
                                 spacing=sp, origin=(-18, -18, -18))
    for s, r in enumerate([10, 14, 8, 10]):
        assert abs(shape.volume(s) / (4 / 3 * np.pi * r ** 3 / 1000) - 1) < 0.05
    with pytest.raises(MeshValidationError, match="no voxels with label"):
        load_labelled_volume(labels, {"lv_endo": [7]})


@pytest.mark.slow
def test_labelled_volume_of_a_heart(tmp_path, heart):
    allv = np.concatenate(heart.vertices)
    lo = allv.min(axis=0) - 3
    sp = 1.5
    n = np.ceil((allv.max(axis=0) + 3 - lo) / sp).astype(int)
    g = np.stack(np.meshgrid(*[lo[i] + sp * (np.arange(n[i]) + 0.5) for i in range(3)], indexing="ij"), -1)
    d = heart.sdf_all(g.reshape(-1, 3)).reshape(*n, 4)
    labels = np.zeros(n, dtype=np.int16)
    labels[d[..., 1] < 0] = 2
    labels[d[..., 0] < 0] = 1
    labels[(d[..., 3] < 0) & (d[..., 1] >= 0)] = 4
    labels[(d[..., 2] < 0) & (d[..., 1] >= 0)] = 3
    path = tmp_path / "labels.npz"
    np.savez(path, labels=labels, spacing=np.array([sp] * 3), origin=lo + sp / 2)
    shape = load_labelled_volume(path, {"lv_endo": [1], "lv_epi": [1, 2], "rv_endo": [3], "rv_epi": [3, 4]})
    for s in range(4):
        assert abs(shape.volume(s) / heart.volume(s) - 1) < 0.05
    q = heart.sample_surface(200, 1, np.random.default_rng(0))[0]
    assert np.abs(shape.sdf(q, 1)).mean() < 0.6
