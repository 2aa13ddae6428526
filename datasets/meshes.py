"""User meshes: four surfaces from files, a labelled surface mesh or a labelled volume, as a Shape.

Every loader ends in `shape_from_meshes`, which validates (and on request repairs) the surfaces:
missing surfaces, degenerate faces, open or non-manifold surfaces (holes can be capped),
self-intersections, suspicious units, and surfaces that cross each other.

File formats: PLY, OBJ, STL, OFF through trimesh; VTK, VTU and other meshio formats through
meshio; VTP through the `vtk` package when it is installed.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from shapeuq.core.types import SURFACES, surface_index
from shapeuq.datasets import meshcheck
from shapeuq.datasets.shape import Shape

UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "um": 1e-3}


class MeshValidationError(ValueError):
    """A user mesh cannot be used as a heart surface; the message says what to fix."""


def read_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """(vertices, triangles, per-triangle cell data) of a surface mesh file."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"mesh file {path!r} does not exist")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".vtp":
        return _read_vtp(path)
    if ext in (".ply", ".obj", ".stl", ".off", ".glb", ".gltf"):
        import trimesh

        m = trimesh.load(path, force="mesh", process=False)
        return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64), {}
    import meshio

    try:
        m = meshio.read(path)
    except Exception as exc:  # meshio raises several types for unknown/invalid files
        raise MeshValidationError(f"cannot read {path!r} with meshio ({exc}); use PLY, OBJ, STL, VTK or VTU") from exc
    tris, data = [], {}
    for i, block in enumerate(m.cells):
        if block.type != "triangle":
            continue
        tris.append(block.data)
        for key, arrays in m.cell_data.items():
            data.setdefault(key, []).append(np.asarray(arrays[i]).reshape(len(block.data), -1)[:, 0])
    if not tris:
        raise MeshValidationError(f"{path!r} has no triangle cells; export the surfaces as triangle meshes")
    return (np.asarray(m.points[:, :3], dtype=np.float64), np.concatenate(tris).astype(np.int64),
            {k: np.concatenate(v) for k, v in data.items()})


def _read_vtp(path: str):
    try:
        import vtk
        from vtk.util.numpy_support import vtk_to_numpy
    except ImportError:
        raise MeshValidationError(f"reading {path!r} (VTP) needs the `vtk` package; install it or convert the "
                                  "file to .vtk/.vtu/.ply") from None
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(path)
    reader.Update()
    tri = vtk.vtkTriangleFilter()
    tri.SetInputData(reader.GetOutput())
    tri.Update()
    poly = tri.GetOutput()
    pts = vtk_to_numpy(poly.GetPoints().GetData()).astype(np.float64)
    cells = vtk_to_numpy(poly.GetPolys().GetData()).reshape(-1, 4)[:, 1:].astype(np.int64)
    data = {}
    cd = poly.GetCellData()
    for i in range(cd.GetNumberOfArrays()):
        data[cd.GetArrayName(i)] = vtk_to_numpy(cd.GetArray(i)).reshape(len(cells), -1)[:, 0]
    return pts, cells, data


def cap_holes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Close each boundary loop with a fan around its centroid; returns (vertices, faces, holes)."""
    loops = meshcheck.boundary_loops(faces)
    vs, fs = [vertices], [faces]
    nv = len(vertices)
    for loop in loops:
        c = vertices[loop].mean(axis=0)
        vs.append(c[None])
        ring = np.asarray(loop)
        # the boundary runs along the faces' orientation; the cap runs against it
        fs.append(np.stack([np.roll(ring, -1), ring, np.full(len(ring), nv)], axis=1))
        nv += 1
    return np.concatenate(vs), np.concatenate(fs), len(loops)


def _clean(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices and drop unreferenced ones (keeps face order)."""
    uniq, inv = np.unique(np.round(vertices, 9), axis=0, return_inverse=True)
    faces = inv.reshape(-1)[faces]
    used, remap = np.unique(faces, return_inverse=True)
    return uniq[used], remap.reshape(faces.shape)


def check_units(vertices: list[np.ndarray]) -> str | None:
    """Warn (and return the message) when the heart's size suggests metres, centimetres or µm."""
    allv = np.concatenate(vertices)
    diag = float(np.linalg.norm(allv.max(axis=0) - allv.min(axis=0)))
    msg = None
    if diag < 2.0:
        msg = f"the heart is {diag:.3g} units across: it looks like metres; pass units='m'"
    elif diag < 40.0:
        msg = f"the heart is {diag:.3g} units across: it looks like centimetres; pass units='cm'"
    elif diag > 5000.0:
        msg = f"the heart is {diag:.3g} units across: it looks like micrometres; pass units='um'"
    if msg:
        warnings.warn(msg + " (a biventricular heart is about 80-200 mm across)", UserWarning, stacklevel=3)
    return msg


def _prepare_surface(name: str, v: np.ndarray, f: np.ndarray, repair: bool) -> tuple[np.ndarray, np.ndarray, list]:
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise MeshValidationError(f"surface {name}: need vertices (V, 3) and triangles (F, 3), got {v.shape} "
                                  f"and {f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshValidationError(f"surface {name}: face indices out of range 0..{len(v) - 1}")
    fixes = []
    v, f = _clean(v, f)
    bad = meshcheck.degenerate_faces(v, f)
    if bad.any():
        if not repair:
            raise MeshValidationError(f"surface {name}: {int(bad.sum())} degenerate faces (repeated vertex or zero "
                                      "area); pass repair=True to remove them")
        f = f[~bad]
        v, f = _clean(v, f)
        fixes.append(f"removed {int(bad.sum())} degenerate faces")
    if not meshcheck.is_watertight(f):
        loops = meshcheck.boundary_loops(f)
        if not repair:
            raise MeshValidationError(
                f"surface {name} is not watertight ({len(loops)} open boundary loop(s) or non-manifold/"
                "inconsistently wound edges); pass repair=True to cap the holes (e.g. an open basal plane)")
        import trimesh

        tm = trimesh.Trimesh(v, f, process=False)
        trimesh.repair.fix_winding(tm)
        v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
        v, f, holes = cap_holes(v, f)
        fixes.append(f"capped {holes} hole(s)")
        if not meshcheck.is_watertight(f):
            raise MeshValidationError(f"surface {name} has non-manifold edges that capping cannot fix; repair it "
                                      "in a mesh tool (e.g. MeshLab) first")
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0
    if vol < 0:
        f = f[:, ::-1].copy()
        fixes.append("flipped to outward orientation")
    crossing = meshcheck.self_intersections(v, f)
    if len(crossing):
        raise MeshValidationError(f"surface {name} intersects itself ({len(crossing)} edges pierce other faces, "
                                  f"e.g. near {np.round(v[crossing[0, 0]], 2).tolist()} mm); remesh it")
    return v, f, fixes


def check_crossings(shape: Shape, tol_mm: float = 0.5) -> None:
    """Raise if the surfaces cross: LV endo outside LV epi, RV endo outside RV epi, or a cavity
    entering the other ventricle's cavity (by more than `tol_mm`)."""
    rules = [  # (inner surface, other surface, sign: +1 = must be inside (sdf <= tol), -1 = outside)
        (0, 1, +1, "LV endocardium pokes out of the LV epicardium"),
        (2, 3, +1, "RV endocardium pokes out of the RV epicardium"),
        (2, 0, -1, "RV endocardium enters the LV cavity"),
        (0, 2, -1, "LV endocardium enters the RV cavity"),
    ]
    for a, b, sign, what in rules:
        d = shape.sdf(shape.vertices[a], b)
        bad = d > tol_mm if sign > 0 else d < -tol_mm
        if bad.any():
            depth = float(np.abs(d[bad]).max())
            raise MeshValidationError(f"surfaces cross: {what} at {int(bad.sum())} vertices (up to {depth:.2f} mm); "
                                      f"fix the segmentation or raise crossing_tol_mm (now {tol_mm})")


def shape_from_meshes(surfaces: Mapping[str | int, tuple[np.ndarray, np.ndarray]], shape_id: str = "user",
                      units: str = "mm", repair: bool = False, crossing_tol_mm: float | None = 0.5,
                      params: dict[str, Any] | None = None) -> Shape:
    """Validate four (vertices, faces) surfaces keyed by name or index and return a Shape in mm."""
    if units not in UNITS_TO_MM:
        raise ValueError(f"units must be one of {', '.join(UNITS_TO_MM)}, got {units!r}")
    given = {surface_index(k): v for k, v in surfaces.items()}
    missing = [SURFACES[s] for s in range(len(SURFACES)) if s not in given]
    if missing:
        raise MeshValidationError(f"missing surface(s) {', '.join(missing)}; a heart needs all four: "
                                  f"{', '.join(SURFACES)}")
    verts, faces, fixes = [], [], {}
    for s in range(len(SURFACES)):
        v, f, fx = _prepare_surface(SURFACES[s], given[s][0] * UNITS_TO_MM[units], given[s][1], repair)
        verts.append(v)
        faces.append(f)
        if fx:
            fixes[SURFACES[s]] = fx
    warn = check_units(verts)
    shape = Shape(shape_id, verts, faces, dict(params or {}, units=units, repairs=fixes, unit_warning=warn))
    if crossing_tol_mm is not None:
        check_crossings(shape, crossing_tol_mm)
    return shape


def load_shape(paths: Mapping[str | int, str | os.PathLike] | Sequence[str | os.PathLike], shape_id: str | None = None,
               units: str = "mm", repair: bool = False, crossing_tol_mm: float | None = 0.5) -> Shape:
    """Load four surface files, as a mapping {surface name or index: path} or a list in the order
    lv_endo, lv_epi, rv_endo, rv_epi."""
    if not isinstance(paths, Mapping):
        paths = dict(enumerate(paths))
    surfaces = {}
    for k, p in paths.items():
        v, f, _ = read_mesh(p)
        surfaces[k] = (v, f)
    sid = shape_id or os.path.splitext(os.path.basename(os.fspath(next(iter(paths.values())))))[0]
    return shape_from_meshes(surfaces, sid, units, repair, crossing_tol_mm,
                             params={"source": {SURFACES[surface_index(k)]: os.fspath(p) for k, p in paths.items()}})


def load_labelled_mesh(path: str | os.PathLike, labels: Mapping[str, int], label_key: str | None = None,
                       shape_id: str | None = None, units: str = "mm", repair: bool = False,
                       crossing_tol_mm: float | None = 0.5) -> Shape:
    """One surface mesh whose triangles carry a label (cell data `label_key`), with the mapping
    {surface name: label value}."""
    v, f, data = read_mesh(path)
    if not data:
        raise MeshValidationError(f"{os.fspath(path)!r} has no per-triangle labels; give four files to load_shape")
    if label_key is None:
        if len(data) != 1:
            raise MeshValidationError(f"{os.fspath(path)!r} has several cell arrays ({', '.join(data)}); "
                                      "choose one with label_key=")
        label_key = next(iter(data))
    if label_key not in data:
        raise MeshValidationError(f"no cell array {label_key!r} in {os.fspath(path)!r}; found {', '.join(data)}")
    lab = data[label_key]
    surfaces = {}
    for name, value in labels.items():
        sel = f[lab == value]
        if len(sel) == 0:
            raise MeshValidationError(f"no triangles with label {value} (for {name}); labels present: "
                                      f"{sorted(np.unique(lab).tolist())}")
        surfaces[name] = (v, sel)
    sid = shape_id or os.path.splitext(os.path.basename(os.fspath(path)))[0]
    return shape_from_meshes(surfaces, sid, units, repair, crossing_tol_mm, params={"source": os.fspath(path)})


def load_labelled_volume(volume: np.ndarray | str | os.PathLike, labels: Mapping[str, int | Sequence[int]],
                         spacing: float | Sequence[float] = 1.0, origin: Sequence[float] = (0.0, 0.0, 0.0),
                         shape_id: str = "user", units: str = "mm", smooth_voxels: float = 1.0,
                         crossing_tol_mm: float | None = None) -> Shape:
    """A label image (array or .npy/.npz file with `labels`, `spacing`, `origin`) to a Shape.

    `labels` maps each surface to the label value(s) it encloses, e.g. lv_endo: [1] (LV blood
    pool), lv_epi: [1, 2] (pool + LV myocardium), rv_endo: [3], rv_epi: [3, 4]. Each region is
    smoothed by a Gaussian of `smooth_voxels` voxels, meshed by marching cubes at 0.5 and
    simplified (two-sided error < 0.05 mm); the
    surfaces of a voxel image touch at shared walls, so crossings are not checked by default.
    """
    import trimesh
    from scipy.ndimage import gaussian_filter
    from skimage.measure import marching_cubes

    from shapeuq.datasets.generator import simplify

    if not isinstance(volume, np.ndarray):
        z = np.load(os.fspath(volume), allow_pickle=False)
        if isinstance(z, np.ndarray):
            volume = z
        else:
            with z:
                volume = z["labels"]
                spacing = z["spacing"] if "spacing" in z else spacing
                origin = z["origin"] if "origin" in z else origin
    vol = np.asarray(volume)
    if vol.ndim != 3:
        raise MeshValidationError(f"a label volume must be 3-D, got shape {vol.shape}")
    sp = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,))
    surfaces = {}
    for name, values in labels.items():
        mask = np.isin(vol, np.atleast_1d(values))
        if not mask.any():
            raise MeshValidationError(f"no voxels with label(s) {values} (for {name}); labels present: "
                                      f"{sorted(np.unique(vol).tolist())}")
        field = gaussian_filter(np.pad(mask.astype(np.float64), 3), smooth_voxels) if smooth_voxels > 0 \
            else np.pad(mask.astype(np.float64), 3)
        v, f, _, _ = marching_cubes(field, level=0.5, spacing=tuple(sp), gradient_direction="descent")
        mc = trimesh.Trimesh(v - 3 * sp + np.asarray(origin, dtype=np.float64), f, process=True)
        if mc.volume < 0:
            mc.invert()
        v, f, _ = simplify(mc)  # drops marching-cubes slivers; checked closed and self-intersection free
        surfaces[name] = (v, f)
    return shape_from_meshes(surfaces, shape_id, units, repair=True, crossing_tol_mm=crossing_tol_mm,
                             params={"source": "label volume", "spacing": sp.tolist()})
