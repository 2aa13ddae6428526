"""User meshes: file round trips, labelled inputs, and a clear error for each bad mesh."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.core.types import SURFACES
from shapeuq.datasets import meshcheck
from shapeuq.datasets import meshes
from shapeuq.datasets.meshes import (MeshValidationError, cap_holes, load_heart, load_labelled_mesh,
                                     load_labelled_volume, load_shape, read_legacy_vtk, read_mesh, shape_from_meshes)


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


def _write_polydata(path, points, polys=(), strips=(), verts=(), lines=(), cell_data=None, binary=False,
                    offsets=False):
    """A legacy VTK POLYDATA file written here (version 3.0 layout, or 5.1 OFFSETS/CONNECTIVITY).

    `cell_data` {name: values} is written as SCALARS (ASCII) or as a FIELD (BINARY), one value per
    cell in VTK's order: vertices, lines, polygons, strips.
    """
    def block(values, dtype):
        values = np.asarray(values)
        if binary:
            return values.astype(">" + {"float": "f4", "double": "f8", "int": "i4", "vtktypeint64": "i8"}[dtype]
                                 ).tobytes() + b"\n"
        return (" ".join(repr(float(x)) if dtype in ("float", "double") else str(int(x)) for x in values.ravel())
                + "\n").encode()

    out = [b"# vtk DataFile Version " + (b"5.1" if offsets else b"3.0") + b"\nwritten by the test\n",
           b"BINARY\n" if binary else b"ASCII\n", b"DATASET POLYDATA\n"]
    out += [f"POINTS {len(points)} double\n".encode(), block(points, "double")]
    for key, cells in (("VERTICES", verts), ("LINES", lines), ("POLYGONS", polys), ("TRIANGLE_STRIPS", strips)):
        if not len(cells):
            continue
        if offsets:
            off = np.concatenate([[0], np.cumsum([len(c) for c in cells])])
            out += [f"{key} {len(off)} {off[-1]}\n".encode(), b"OFFSETS vtktypeint64\n", block(off, "vtktypeint64"),
                    b"CONNECTIVITY vtktypeint64\n", block(np.concatenate(cells), "vtktypeint64")]
        else:
            flat = np.concatenate([np.r_[len(c), c] for c in cells])
            out += [f"{key} {len(cells)} {len(flat)}\n".encode(), block(flat, "int")]
    if cell_data:
        n = len(next(iter(cell_data.values())))
        out.append(f"CELL_DATA {n}\n".encode())
        if binary:
            out.append(f"FIELD FieldData {len(cell_data)}\n".encode())
            for name, values in cell_data.items():
                out += [f"{name} 1 {n} int\n".encode(), block(values, "int")]
        else:
            for name, values in cell_data.items():
                out += [f"SCALARS {name} int 1\nLOOKUP_TABLE default\n".encode(), block(values, "int")]
    path.write_bytes(b"".join(out))
    return path


def _cube():
    """A 20 mm cube: bottom and top as quads, the four sides as one triangle strip around."""
    p = 20.0 * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
    quads = [[0, 3, 2, 1], [4, 5, 6, 7]]
    strip = [[4, 0, 5, 1, 6, 2, 7, 3, 4, 0]]
    return p, quads, strip


@pytest.mark.parametrize("binary, offsets", [(False, False), (True, False), (False, True), (True, True)])
def test_legacy_vtk_polydata_polygons_strips_and_labels(tmp_path, binary, offsets):
    import trimesh

    p, quads, strip = _cube()
    v, f, data = read_legacy_vtk(_write_polydata(tmp_path / "cube.vtk", p, quads, strip, binary=binary,
                                                 offsets=offsets))
    assert len(f) == 12 and meshcheck.is_watertight(f)  # fans of the quads, unrolled strip, consistent winding
    assert abs(abs(trimesh.Trimesh(v, f, process=False).volume) - 8000.0) < 1e-6

    surf = _spheres()  # a labelled heart, after one vertex cell and one line cell that carry labels too
    off = np.cumsum([0] + [len(vv) for vv, _ in surf.values()])
    pts = np.concatenate([vv for vv, _ in surf.values()])
    polys = [ff[i] + off[s] for s, (_, ff) in enumerate(surf.values()) for i in range(len(ff))]
    labels = np.r_[99, 98, np.concatenate([np.full(len(ff), 10 * (s + 1)) for s, (_, ff) in enumerate(surf.values())])]
    path = _write_polydata(tmp_path / "heart.vtk", pts, polys, verts=[[0]], lines=[[0, 1]],
                           cell_data={"label": labels}, binary=binary, offsets=offsets)
    shape = load_labelled_mesh(path, {"lv_endo": 10, "lv_epi": 20, "rv_endo": 30, "rv_epi": 40})
    for s, (vv, ff) in enumerate(surf.values()):
        assert abs(shape.volume(s) - trimesh.Trimesh(vv, ff).volume / 1000.0) < 1e-9


def test_legacy_vtk_agrees_with_vtk(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    p, quads, strip = _cube()
    path = _write_polydata(tmp_path / "cube.vtk", p, quads, strip, binary=True)
    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(path))
    tri = vtk.vtkTriangleFilter()
    tri.SetInputConnection(reader.GetOutputPort())
    tri.Update()
    ref = vtk_to_numpy(tri.GetOutput().GetPolys().GetData()).reshape(-1, 4)[:, 1:]
    v, f, _ = read_legacy_vtk(path)
    np.testing.assert_allclose(v, vtk_to_numpy(tri.GetOutput().GetPoints().GetData()))
    assert {tuple(np.roll(t, -np.argmin(t))) for t in f} == {tuple(np.roll(t, -np.argmin(t))) for t in ref}


def test_unreadable_files_raise_instead_of_ending_the_process(tmp_path):
    garbage = tmp_path / "lv_endo.vtu"
    garbage.write_bytes(b"not a mesh\n")  # meshio prints and calls sys.exit(1) on this
    with pytest.raises(MeshValidationError, match=r"cannot read mesh file '.*lv_endo\.vtu'"):
        read_mesh(garbage)
    empty = tmp_path / "empty.vtk"
    empty.write_bytes(b"")
    with pytest.raises(MeshValidationError, match=r"'.*empty\.vtk' is empty"):
        read_mesh(empty)
    p, quads, strip = _cube()
    whole = _write_polydata(tmp_path / "whole.vtk", p, quads, strip).read_bytes()
    (tmp_path / "cut.vtk").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(MeshValidationError, match=r"'.*cut\.vtk': ends inside the data of POINTS"):
        read_mesh(tmp_path / "cut.vtk")
    bad_ply = tmp_path / "bad.ply"
    bad_ply.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1 2\n")
    with pytest.raises(MeshValidationError, match=r"cannot read mesh file '.*bad\.ply' as PLY"):
        read_mesh(bad_ply)
    assert read_legacy_vtk(tmp_path / "whole.vtk")[1].shape == (12, 3)  # still here, still reading


def test_file_whose_content_is_not_its_extension(tmp_path):
    import trimesh

    ply = tmp_path / "lv_endo.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=10.0).export(ply, file_type="ply")
    with pytest.raises(MeshValidationError, match=r"'.*lv_endo\.stl' has the extension \.stl but its content is "
                                                  r"PLY.*rename it to end in \.ply"):
        read_mesh(ply)
    points_only = tmp_path / "points.obj"
    points_only.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(MeshValidationError, match=r"'.*points\.obj' holds no triangles: it may not be in the OBJ "
                                                  r"format its extension \.obj says"):
        read_mesh(points_only)


def test_non_finite_vertex_is_refused_by_name(tmp_path):
    surf = _spheres()
    v, f = surf["lv_epi"]
    v = v.copy()
    v[5] = np.nan
    surf["lv_epi"] = (v, f)
    with pytest.raises(MeshValidationError, match=r"surface lv_epi: 1 of its 642 vertices have non-finite"):
        shape_from_meshes(surf, crossing_tol_mm=None)  # the crossing check, which used to fail on it, is off
    p, quads, strip = _cube()
    p = p.copy()
    p[2, 1] = np.inf
    path = _write_polydata(tmp_path / "heart.vtk", p, quads, strip)
    named = dict(_spheres(), rv_endo=tuple(read_mesh(path)[:2]))
    with pytest.raises(MeshValidationError, match=r"surface rv_endo \(from '.*heart\.vtk'\): 1 of its 8"):
        shape_from_meshes(named, params={"source": {"rv_endo": str(path)}}, crossing_tol_mm=None)


def _c_tube(h=10.0, levels=4):
    """Side walls of a prism over a C-shaped (annular sector, 270 degrees) polygon, open at both ends."""
    a = np.radians(np.linspace(-135.0, 135.0, 40))
    ring = np.concatenate([np.c_[20 * np.cos(a), 20 * np.sin(a)], np.c_[12 * np.cos(a[::-1]), 12 * np.sin(a[::-1])]])
    m = len(ring)
    v = np.concatenate([np.c_[ring, np.full(m, z)] for z in np.linspace(0.0, h, levels)])
    inner = (v[:, 2] > 0) & (v[:, 2] < h)  # jitter the middle levels: no quad is planar, no edge grazes a face
    v[inner] += np.random.default_rng(0).uniform(-0.3, 0.3, size=(int(inner.sum()), 3))
    f = []
    for lev in range(levels - 1):
        for i in range(m):
            a0, a1 = lev * m + i, lev * m + (i + 1) % m
            f += [(a0, a1, a1 + m), (a0, a1 + m, a0 + m)]
    return v, np.array(f), ring


def test_cap_of_a_non_star_shaped_ring_does_not_fold():
    v, f, ring = _c_tube()
    area = 0.5 * abs(meshes._cross2(ring, np.roll(ring, -1, axis=0)).sum())
    # the C's centroid lies in its hole: a fan from it, the old cap, would fold over itself
    assert not meshes._fan_is_valid(ring, ring.mean(axis=0), 0.0)
    vc, fc, holes = cap_holes(v, f)
    assert holes == 2 and meshcheck.is_watertight(fc) and len(meshcheck.self_intersections(vc, fc)) == 0
    cap = vc[fc[len(f):]]
    n = np.cross(cap[:, 1] - cap[:, 0], cap[:, 2] - cap[:, 0])
    top = cap[:, 0, 2] > 5.0
    # every cap triangle faces the same way (out of the prism) and together they cover the C exactly once
    assert np.all(np.sign(n[:, 2]) == np.where(top, 1.0, -1.0)) or np.all(np.sign(n[:, 2]) == np.where(top, -1.0, 1.0))
    np.testing.assert_allclose([0.5 * np.abs(n[top, 2]).sum(), 0.5 * np.abs(n[~top, 2]).sum()], [area, area])
    vol = np.einsum("ij,ij->i", vc[fc[:, 0]], np.cross(vc[fc[:, 1]], vc[fc[:, 2]])).sum() / 6.0
    np.testing.assert_allclose(abs(vol), area * 10.0, rtol=5e-3)  # the jitter moves the walls a little


def test_cap_of_an_lv_endocardium_cut_by_a_wavy_plane(heart):
    from shapeuq.datasets.generator import basal_plane

    normal, point = basal_plane(heart.params)
    v, f = heart.mesh("lv_endo")
    c = v[f].mean(axis=1)
    wave = -4.0 - 1.0 * np.sin(3 * np.arctan2(c[:, 2], c[:, 0]))  # 3-5 mm below the base, three waves around
    f = f[(c - point) @ normal < wave]
    surf = dict(_surfaces(heart), lv_endo=(v, f))
    loop = np.asarray(meshcheck.boundary_loops(f)[0])
    _, q, _ = meshes._ring_plane(v[loop])
    assert not meshes._fan_is_valid(q, q.mean(axis=0), 0.0)  # the jagged cut is no star from its centroid
    shape = shape_from_meshes(surf, repair=True)
    vv, ff = shape.mesh("lv_endo")
    assert meshcheck.is_watertight(ff) and len(meshcheck.self_intersections(vv, ff)) == 0
    assert "capped 1 hole(s)" in shape.params["repairs"]["lv_endo"]
    assert 0.85 < shape.volume(0) / heart.volume(0) < 0.99  # a 3-5 mm slab of the base is gone


def _volcano(rim=15.0, height=10.0, n=24):
    """An open cup (flat bottom, wall up to `height`) with a cone in the middle rising to 2 x `height`."""
    profile = [(0.0, 2 * height)] + [(r, 2 * height * (1 - r / 5.0)) for r in np.linspace(1.0, 5.0, 5)]
    profile += [(r, 0.0) for r in np.linspace(7.0, rim, 5)] + [(rim, z) for z in np.linspace(2.0, height, 5)]
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = [[0.0, 0.0, profile[0][1]]]
    for r, z in profile[1:]:
        v += [[r * np.cos(t), r * np.sin(t), z] for t in a]
    f = [(0, 1 + i, 1 + (i + 1) % n) for i in range(n)]
    for k in range(len(profile) - 2):
        b0, b1 = 1 + k * n, 1 + (k + 1) * n
        for i in range(n):
            j = (i + 1) % n
            f += [(b0 + i, b1 + i, b1 + j), (b0 + i, b1 + j, b0 + j)]
    v = np.array(v, dtype=np.float64)
    v[:-n] += np.random.default_rng(0).uniform(-0.01, 0.01, size=(len(v) - n, 3))  # no coplanar faces; rim flat
    return v, np.array(f)


def test_self_intersections_are_blamed_on_the_cap_or_on_the_input():
    surf = _spheres()
    vol_v, vol_f = _volcano()
    assert len(meshcheck.self_intersections(vol_v, vol_f)) == 0  # the open input is clean
    surf["rv_epi"] = (vol_v + [50.0, 0, 0], vol_f)
    with pytest.raises(MeshValidationError, match="rv_epi: the automatic cap of its open boundary intersects the "
                                                  "surface.*the input itself does not.*Cap the surface yourself"):
        shape_from_meshes(surf, repair=True, crossing_tol_mm=None)
    import trimesh

    a = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    v = np.concatenate([a.vertices, a.vertices + [4.0, 0, 0]]) * 3
    f = np.concatenate([a.faces, a.faces + len(a.vertices)])
    f = f[v[f].mean(axis=1)[:, 2] < 20.0]  # open at the top and intersecting itself before any cap
    surf["rv_epi"] = (v + [50.0, 0, 0], f)
    with pytest.raises(MeshValidationError, match="rv_epi intersects itself.*before any repair"):
        shape_from_meshes(surf, repair=True, crossing_tol_mm=None)


def test_load_heart_dispatches_on_the_files(tmp_path):
    import trimesh

    paths = []
    for name, (v, f) in _spheres().items():
        paths.append(tmp_path / f"{name}.ply")
        trimesh.Trimesh(v, f, process=False).export(paths[-1])
    shape = load_heart(paths)
    assert shape.id == "lv_endo" and shape.params["source"]["rv_epi"].endswith("rv_epi.ply")
    assert load_heart(dict(zip(SURFACES, paths))).volume(1) == shape.volume(1)
    with pytest.raises(MeshValidationError, match="give the label of each surface"):
        load_heart(paths[:1])
    with pytest.raises(MeshValidationError, match="got 2 mesh file"):
        load_heart(paths[:2])
