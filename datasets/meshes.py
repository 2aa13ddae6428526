"""User meshes: four surfaces from files, a labelled surface mesh or a labelled volume, as a Shape.

Every loader ends in `shape_from_meshes`, which validates (and on request repairs) the surfaces:
missing surfaces, non-finite coordinates, degenerate faces, units (per surface and for the whole
heart), open or non-manifold surfaces (holes can be capped), self-intersections, and surfaces
that cross each other. Every refusal is a `MeshValidationError` naming the file and the surface.

File formats: PLY, OBJ, STL, OFF, GLB through trimesh; legacy VTK (`# vtk DataFile`, POLYDATA or
UNSTRUCTURED_GRID, ASCII or BINARY) by the reader here; VTU and other meshio formats through
meshio; VTP through the `vtk` package when it is installed. A file's first bytes are checked
against its extension, so a PLY named `.stl` is refused with the reason instead of read as empty.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from shapeuq.core.types import SURFACES, surface_index
from shapeuq.core.whole_number import whole_number
from shapeuq.datasets import meshcheck
from shapeuq.datasets.shape import Shape

UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "um": 1e-3}
# Plausible bounding-box diagonal (mm) of a whole biventricular heart; outside it the units are wrong.
HEART_DIAGONAL_MM = (40.0, 5000.0)
# A surface whose diagonal differs from the median surface's by more than this factor is in another unit.
SURFACE_SIZE_RATIO = 4.0


class MeshValidationError(ValueError):
    """A user mesh cannot be used as a heart surface; the message says what to fix."""


# ---------------------------------------------------------------------------------------------
# Reading files

_EXT_FORMAT = {".ply": "ply", ".stl": "stl", ".obj": "obj", ".off": "off", ".glb": "glb", ".gltf": "gltf",
               ".vtk": "vtk", ".vtp": "vtk-xml", ".vtu": "vtk-xml"}
_FORMAT_NAME = {"ply": "PLY", "stl": "STL", "obj": "OBJ", "off": "OFF", "glb": "binary glTF", "gltf": "glTF",
                "vtk": "legacy VTK", "vtk-xml": "VTK XML"}
_FORMAT_EXT = {"ply": ".ply", "stl": ".stl", "obj": ".obj", "off": ".off", "glb": ".glb", "gltf": ".gltf",
               "vtk": ".vtk", "vtk-xml": ".vtp (polydata) or .vtu (unstructured grid)"}
_TRIMESH_FORMATS = ("ply", "stl", "obj", "off", "glb", "gltf")


def sniff_format(path: str | os.PathLike) -> str | None:
    """The format a file's first bytes announce ('ply', 'stl', 'vtk', ...), or None when they say nothing."""
    path = os.fspath(path)
    with open(path, "rb") as fh:
        head = fh.read(512)
    text = head.lstrip()
    if head.startswith(b"ply"):
        return "ply"
    if head.startswith(b"# vtk DataFile"):
        return "vtk"
    if text.startswith((b"<?xml", b"<VTKFile")) and b"<VTKFile" in head:
        return "vtk-xml"
    if head.startswith(b"glTF"):
        return "glb"
    if len(head) >= 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == os.path.getsize(path):
        return "stl"  # binary STL: 80-byte header, triangle count, 50 bytes per triangle
    if text.startswith(b"solid"):
        return "stl"
    first = text.split(None, 1)[0] if text else b""
    if first.endswith(b"OFF") and first.isalnum():
        return "off"
    if b"\0" not in head:
        for line in text.splitlines():
            if line.strip() and not line.lstrip().startswith(b"#"):
                if re.match(rb"\s*(v|vn|vt|f|o|g|s|mtllib|usemtl)\s", line):
                    return "obj"
                break
    return None


def _guarded(path: str, what: str, fn: Callable[[], Any]) -> Any:
    """Run a third-party reader; any failure, `sys.exit` included, becomes a MeshValidationError naming the file.

    meshio prints its reason and calls `sys.exit(1)` on a file it cannot parse, which
    `except Exception` does not catch; its output is captured and put in the message instead.
    """
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            return fn()
    except KeyboardInterrupt:
        raise
    except MeshValidationError:
        raise
    except BaseException as exc:  # noqa: BLE001 - SystemExit from meshio, anything from the parsers
        said = " ".join(out.getvalue().split())
        detail = f"{type(exc).__name__}: {exc}" if not isinstance(exc, SystemExit) else "the reader gave up"
        raise MeshValidationError(f"cannot read mesh file {path!r} as {what} ({detail}"
                                  + (f"; it said: {said[:300]}" if said else "") + "); check that the file is "
                                  "complete and in the format its extension says, or export it again") from None


def read_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """(vertices, triangles, per-triangle cell data) of a surface mesh file."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"mesh file {path!r} does not exist")
    if os.path.isdir(path):
        raise MeshValidationError(f"mesh file {path!r} is a folder; give the mesh file inside it")
    if os.path.getsize(path) == 0:
        raise MeshValidationError(f"mesh file {path!r} is empty (0 bytes); export the surface again")
    ext = os.path.splitext(path)[1].lower()
    expected, found = _EXT_FORMAT.get(ext), sniff_format(path)
    if expected and found and found != expected and {expected, found} != {"glb", "gltf"}:
        raise MeshValidationError(f"mesh file {path!r} has the extension {ext} but its content is "
                                  f"{_FORMAT_NAME[found]} (from its first bytes); rename it to end in "
                                  f"{_FORMAT_EXT[found]}")
    fmt = expected or found
    if fmt == "vtk":
        v, f, data = read_legacy_vtk(path)
    elif fmt == "vtk-xml" and ext == ".vtp":
        v, f, data = _read_vtp(path)
    elif fmt in _TRIMESH_FORMATS:
        v, f, data = _read_trimesh(path, fmt)
    else:
        v, f, data = _read_meshio(path)
    if len(f) == 0:
        said = f"the {_FORMAT_NAME[fmt]} format its extension {ext} says" if expected else "a mesh format"
        raise MeshValidationError(f"mesh file {path!r} holds no triangles: it may not be in {said}, or it holds "
                                  "only points, lines or volume cells; export the surface as a triangle mesh")
    return v, f, data


def _read_trimesh(path: str, fmt: str):
    import trimesh

    m = _guarded(path, _FORMAT_NAME[fmt], lambda: trimesh.load(path, file_type=fmt, force="mesh", process=False))
    faces = getattr(m, "faces", None)
    if faces is None or len(faces) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), {}
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), {}


def _read_meshio(path: str):
    import meshio

    m = _guarded(path, "a meshio format", lambda: meshio.read(path))
    tris, data = [], {}
    for i, block in enumerate(m.cells):
        if block.type != "triangle":
            continue
        tris.append(block.data)
        for key, arrays in m.cell_data.items():
            data.setdefault(key, []).append(np.asarray(arrays[i]).reshape(len(block.data), -1)[:, 0])
    if not tris:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), {}
    return (np.asarray(m.points[:, :3], dtype=np.float64), np.concatenate(tris).astype(np.int64),
            {k: np.concatenate(v) for k, v in data.items()})


def _read_vtp(path: str):
    try:
        import vtk
        from vtk.util.numpy_support import vtk_to_numpy
    except ImportError:
        raise MeshValidationError(f"reading {path!r} (VTP) needs the `vtk` package; install it or convert the "
                                  "file to .vtk/.vtu/.ply") from None

    def read():
        reader = vtk.vtkXMLPolyDataReader()
        reader.SetFileName(path)
        reader.Update()
        tri = vtk.vtkTriangleFilter()
        tri.SetInputData(reader.GetOutput())
        tri.Update()
        return tri.GetOutput()

    poly = _guarded(path, "VTP", read)
    if poly.GetPoints() is None:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), {}
    pts = vtk_to_numpy(poly.GetPoints().GetData()).astype(np.float64)
    cells = vtk_to_numpy(poly.GetPolys().GetData()).reshape(-1, 4)[:, 1:].astype(np.int64)
    data = {}
    cd = poly.GetCellData()
    for i in range(cd.GetNumberOfArrays()):
        data[cd.GetArrayName(i)] = vtk_to_numpy(cd.GetArray(i)).reshape(len(cells), -1)[:, 0]
    return pts, cells, data


# ---------------------------------------------------------------------------------------------
# Legacy VTK (`# vtk DataFile Version x.y`): POLYDATA and UNSTRUCTURED_GRID, ASCII and BINARY

_VTK_DTYPES = {"unsigned_char": "u1", "char": "i1", "unsigned_short": "u2", "short": "i2", "unsigned_int": "u4",
               "int": "i4", "unsigned_long": "u8", "long": "i8", "float": "f4", "double": "f8",
               "vtktypeint8": "i1", "vtktypeuint8": "u1", "vtktypeint16": "i2", "vtktypeuint16": "u2",
               "vtktypeint32": "i4", "vtktypeuint32": "u4", "vtktypeint64": "i8", "vtktypeuint64": "u8",
               "vtkidtype": "i8"}
_TOKEN = re.compile(rb"\S+")
_POLY_SECTIONS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS")  # VTK's cell order in POLYDATA
# UNSTRUCTURED_GRID cell types that are surfaces: triangle, triangle strip, polygon, pixel, quad
_VTK_SURFACE_TYPES = {5: "polygon", 6: "strip", 7: "polygon", 8: "pixel", 9: "polygon"}


class _VtkCursor:
    """Reads keywords as words and data blocks as ASCII numbers or big-endian binary arrays."""

    def __init__(self, path: str, data: bytes, pos: int, binary: bool):
        self.path, self.data, self.pos, self.binary = path, data, pos, binary

    def fail(self, what: str) -> MeshValidationError:
        return MeshValidationError(f"legacy VTK file {self.path!r}: {what}; re-export it (e.g. from ParaView or "
                                   "3D Slicer) or convert it to PLY")

    def word(self, what: str = "a keyword") -> str:
        m = _TOKEN.search(self.data, self.pos)
        if m is None:
            raise self.fail(f"ends where {what} was expected (truncated file?)")
        self.pos = m.end()
        return m.group().decode("latin-1")

    def peek(self) -> str | None:
        m = _TOKEN.search(self.data, self.pos)
        return None if m is None else m.group().decode("latin-1")

    def done(self) -> bool:
        return self.peek() is None

    def count(self, what: str) -> int:
        try:
            return whole_number(self.word(what), minimum=0)
        except ValueError as exc:
            raise self.fail(f"{what}: {exc}") from None

    def array(self, n: int, dtype: str, what: str) -> np.ndarray:
        code = _VTK_DTYPES.get(dtype.lower())
        if code is None:
            raise self.fail(f"{what} has the data type {dtype!r}, which this reader does not know "
                            f"(known: {', '.join(_VTK_DTYPES)})")
        if self.binary:
            end = self.data.find(b"\n", self.pos)  # the data starts after the keyword line
            if end < 0:
                raise self.fail(f"ends before the data of {what}")
            start = end + 1
            size = n * int(code[1])
            if start + size > len(self.data):
                raise self.fail(f"ends inside the binary data of {what} ({n} values of {dtype})")
            out = np.frombuffer(self.data, dtype=">" + code, count=n, offset=start)
            self.pos = start + size
            return out.astype(code)
        found = list(itertools.islice(_TOKEN.finditer(self.data, self.pos), n))
        if len(found) < n:
            raise self.fail(f"ends inside the data of {what} ({len(found)} of {n} values)")
        try:
            out = np.array([m.group() for m in found], dtype=bytes).astype(np.float64 if code[0] == "f" else np.int64)
        except ValueError:
            raise self.fail(f"the data of {what} holds something that is not a number") from None
        if found:
            self.pos = found[-1].end()
        return out

    def skip_metadata(self) -> None:
        """Skip a METADATA block (component names, information keys): text up to an empty line."""
        nl = self.data.find(b"\n", self.pos)
        while nl >= 0:
            nxt = self.data.find(b"\n", nl + 1)
            line = self.data[nl + 1: nxt if nxt >= 0 else len(self.data)]
            if not line.strip():
                self.pos = nl + 1
                return
            nl = nxt
        self.pos = len(self.data)

    def cells(self, keyword: str) -> tuple[np.ndarray, np.ndarray]:
        """(offsets (n + 1,), connectivity) of a POLYGONS/CELLS/... section, old or 5.x layout."""
        a, b = self.count(f"the cell count of {keyword}"), self.count(f"the size of {keyword}")
        if self.peek() == "OFFSETS":  # version 5.x: OFFSETS and CONNECTIVITY arrays
            self.word()
            off = self.array(a, self.word("the OFFSETS type"), f"{keyword} OFFSETS")
            if self.word("CONNECTIVITY") != "CONNECTIVITY":
                raise self.fail(f"{keyword}: CONNECTIVITY must follow OFFSETS")
            conn = self.array(b, self.word("the CONNECTIVITY type"), f"{keyword} CONNECTIVITY")
            if len(off) == 0:
                off = np.zeros(1, dtype=np.int64)
            if off[0] != 0 or off[-1] != len(conn) or np.any(np.diff(off) < 0):
                raise self.fail(f"{keyword}: OFFSETS do not index CONNECTIVITY ({len(conn)} entries)")
            return off.astype(np.int64), conn.astype(np.int64)
        flat = self.array(b, "int", keyword)  # version <= 4: n cells, each "k i1 ... ik"
        starts = np.empty(a, dtype=np.int64)
        p = 0
        for c in range(a):
            if p >= len(flat):
                raise self.fail(f"{keyword}: {a} cells announced but the data ends after {c}")
            starts[c] = p
            p += int(flat[p]) + 1
        if p != len(flat):
            raise self.fail(f"{keyword}: the cell sizes add up to {p} entries, the header says {len(flat)}")
        sizes = flat[starts]
        return np.concatenate([[0], np.cumsum(sizes)]), np.delete(flat, starts)


def _triangulate_cells(off: np.ndarray, conn: np.ndarray, kind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (T, 3) and the cell of each from cells of kind 'polygon' (fan), 'strip' or 'pixel'."""
    conn = conn.copy()
    sizes = np.diff(off)
    pixel = np.nonzero((kind == "pixel") & (sizes == 4))[0]
    conn[off[pixel] + 2], conn[off[pixel] + 3] = conn[off[pixel] + 3], conn[off[pixel] + 2].copy()
    ntri = np.where(kind == "none", 0, np.maximum(sizes - 2, 0))
    cell = np.repeat(np.arange(len(sizes)), ntri)
    j = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    base = off[:-1][cell]
    strip = kind[cell] == "strip"
    a = np.where(strip, conn[base + j], conn[base])
    b, c = conn[base + j + 1], conn[base + j + 2]
    odd = strip & (j % 2 == 1)  # every other strip triangle is wound the other way
    tri = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
    # strips repeat a vertex to turn; those zero-area triangles are not part of the surface
    keep = ~strip | ((tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2]))
    return tri[keep], cell[keep]


def read_legacy_vtk(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """(vertices, triangles, per-triangle cell data) of a legacy VTK file, POLYDATA or UNSTRUCTURED_GRID.

    Polygons, quads and pixels are triangulated by fan, triangle strips unrolled; vertices, lines
    and volume cells carry no triangles. CELL_DATA SCALARS and FIELD arrays become per-triangle
    data (first component), e.g. labels for `load_labelled_mesh`. ASCII and BINARY (big-endian).
    """
    path = os.fspath(path)
    with open(path, "rb") as fh:
        data = fh.read()
    lines = data.split(b"\n", 3)
    if not data.startswith(b"# vtk DataFile") or len(lines) < 4:
        raise MeshValidationError(f"legacy VTK file {path!r} does not start with '# vtk DataFile Version' and a "
                                  "title and ASCII/BINARY line; it is not a legacy VTK file")
    mode = lines[2].strip().upper()
    if mode not in (b"ASCII", b"BINARY"):
        raise MeshValidationError(f"legacy VTK file {path!r}: the third line must be ASCII or BINARY, got "
                                  f"{lines[2][:40]!r}")
    cur = _VtkCursor(path, data, len(data) - len(lines[3]), mode == b"BINARY")
    if cur.word().upper() != "DATASET":
        raise cur.fail("DATASET must follow the header")
    dataset = cur.word("the dataset type").upper()
    if dataset not in ("POLYDATA", "UNSTRUCTURED_GRID"):
        raise cur.fail(f"the dataset is {dataset}, not a surface; export the surface as POLYDATA")
    points, sections, types, cell_data = None, {}, None, {}
    section, n_section = None, 0
    while not cur.done():
        key = cur.word().upper()
        if key == "POINTS":
            n = cur.count("the point count")
            points = cur.array(3 * n, cur.word("the point type"), "POINTS").reshape(n, 3).astype(np.float64)
        elif key in _POLY_SECTIONS or key == "CELLS":
            sections[key] = cur.cells(key)
        elif key == "CELL_TYPES":
            types = cur.array(cur.count("the CELL_TYPES count"), "int", "CELL_TYPES")
        elif key in ("POINT_DATA", "CELL_DATA"):
            section, n_section = key, cur.count(f"the {key} count")
        elif key == "SCALARS":
            name, dtype = cur.word("the SCALARS name"), cur.word("the SCALARS type")
            ncomp = cur.count("the SCALARS components") if cur.peek() and cur.peek().isdigit() else 1
            if cur.word("LOOKUP_TABLE").upper() != "LOOKUP_TABLE":
                raise cur.fail(f"SCALARS {name}: LOOKUP_TABLE must follow")
            cur.word("the lookup table name")
            values = cur.array(ncomp * n_section, dtype, f"SCALARS {name}").reshape(n_section, ncomp)
            if section == "CELL_DATA":
                cell_data[name] = values[:, 0]
        elif key == "FIELD":
            cur.word("the FIELD name")
            for _ in range(cur.count("the FIELD array count")):
                while cur.peek() == "METADATA":
                    cur.word()
                    cur.skip_metadata()
                name = cur.word("a FIELD array name")
                ncomp, ntup = cur.count(f"the components of {name}"), cur.count(f"the tuples of {name}")
                values = cur.array(ncomp * ntup, cur.word(f"the type of {name}"), f"FIELD array {name}")
                if section == "CELL_DATA" and ntup == n_section:
                    cell_data[name] = values.reshape(ntup, ncomp)[:, 0]
        elif key in ("VECTORS", "NORMALS", "TENSORS"):
            name, dtype = cur.word(f"the {key} name"), cur.word(f"the {key} type")
            cur.array((9 if key == "TENSORS" else 3) * n_section, dtype, f"{key} {name}")
        elif key == "TEXTURE_COORDINATES":
            name, dim, dtype = cur.word(), cur.count("the texture dimension"), cur.word("the texture type")
            cur.array(dim * n_section, dtype, f"TEXTURE_COORDINATES {name}")
        elif key == "COLOR_SCALARS":
            name, nval = cur.word(), cur.count("the COLOR_SCALARS size")
            cur.array(nval * n_section, "unsigned_char" if cur.binary else "float", f"COLOR_SCALARS {name}")
        elif key == "LOOKUP_TABLE":
            name, size = cur.word(), cur.count("the LOOKUP_TABLE size")
            cur.array(4 * size, "unsigned_char" if cur.binary else "float", f"LOOKUP_TABLE {name}")
        elif key == "METADATA":
            cur.skip_metadata()
        else:
            raise cur.fail(f"unknown section {key!r} (near byte {cur.pos})")
    if points is None:
        raise cur.fail("it has no POINTS")
    if dataset == "POLYDATA":
        parts = [(k, sections[k]) for k in _POLY_SECTIONS if k in sections]
        offs, conns, kinds, shift = [np.zeros(1, dtype=np.int64)], [], [], 0
        for k, (off, conn) in parts:
            offs.append(off[1:] + shift)
            conns.append(conn)
            shift += len(conn)
            kinds.append(np.full(len(off) - 1, {"POLYGONS": "polygon", "TRIANGLE_STRIPS": "strip"}.get(k, "none")))
        off, conn = np.concatenate(offs), np.concatenate(conns) if conns else np.zeros(0, dtype=np.int64)
        kind = np.concatenate(kinds) if kinds else np.zeros(0, dtype="<U7")
    else:
        if "CELLS" not in sections:
            raise cur.fail("the UNSTRUCTURED_GRID has no CELLS")
        off, conn = sections["CELLS"]
        if types is None or len(types) != len(off) - 1:
            raise cur.fail(f"CELL_TYPES must give one type per cell ({len(off) - 1})")
        kind = np.array([_VTK_SURFACE_TYPES.get(int(t), "none") for t in types], dtype="<U7")
    if len(conn) and (conn.min() < 0 or conn.max() >= len(points)):
        raise cur.fail(f"cells use point {int(conn.max())} but there are {len(points)} POINTS")
    tri, cell = _triangulate_cells(off, conn, kind)
    labels = {}
    for name, values in cell_data.items():
        if len(values) != len(off) - 1:
            raise cur.fail(f"CELL_DATA {name} has {len(values)} values for {len(off) - 1} cells")
        labels[name] = values[cell]
    return points, tri, labels


# ---------------------------------------------------------------------------------------------
# Capping holes

def _ring_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, 2-D coordinates (k, 2), in-plane axes (2, 3)) of a ring projected on its best-fit plane."""
    origin = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - origin, full_matrices=False)
    return origin, (points - origin) @ vt[:2].T, vt[:2]


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _polygon_centroid(q: np.ndarray) -> np.ndarray:
    """Area centroid of a simple 2-D polygon (falls back to the vertex mean when the area is ~0)."""
    nxt = np.roll(q, -1, axis=0)
    w = _cross2(q, nxt)
    area = w.sum() / 2.0
    if abs(area) < 1e-12 * max(float(np.abs(q).max()) ** 2, 1e-300):
        return q.mean(axis=0)
    return ((q + nxt) * w[:, None]).sum(axis=0) / (6.0 * area)


def _fan_is_valid(q: np.ndarray, p: np.ndarray, tol: float) -> bool:
    """True when the fan from p triangulates the polygon q: every triangle turns the same way, once around."""
    a, b = q - p, np.roll(q, -1, axis=0) - p
    cr = _cross2(a, b)
    if np.abs(cr).min() <= tol:
        return False
    if not (np.all(cr > 0) or np.all(cr < 0)):
        return False
    turn = np.arctan2(cr, np.einsum("ij,ij->i", a, b)).sum()
    return abs(abs(turn) - 2 * np.pi) < 1e-6


def _is_simple(q: np.ndarray) -> bool:
    """True when no two non-adjacent edges of the closed 2-D polygon q meet."""
    k = len(q)
    a, b = q, np.roll(q, -1, axis=0)
    i, j = np.triu_indices(k, 2)
    keep = ~((i == 0) & (j == k - 1))  # the first and last edges share a vertex
    i, j = i[keep], j[keep]
    d1 = _cross2(b[i] - a[i], a[j] - a[i]) * _cross2(b[i] - a[i], b[j] - a[i])
    d2 = _cross2(b[j] - a[j], a[i] - a[j]) * _cross2(b[j] - a[j], b[i] - a[j])
    return not np.any((d1 <= 0) & (d2 <= 0))


def _ear_clip(q: np.ndarray, order: Sequence[int], tol: float, forbidden: set[frozenset]) -> np.ndarray:
    """Triangles (k - 2, 3) of positions in q, ear-clipping the simple polygon q[order] (counter-clockwise).

    The scan goes on from the last ear, so the cap's chords spread across the hole. An ear whose
    closing diagonal is in `forbidden` (an edge the mesh already has) is skipped: it would
    repeat a surface triangle instead of capping.
    """
    idx = list(order)
    tris = []
    i = 0
    while len(idx) > 3:
        n = len(idx)
        for _ in range(n):
            ia, ib, ic = idx[(i - 1) % n], idx[i % n], idx[(i + 1) % n]
            a, b, c = q[ia], q[ib], q[ic]
            if _cross2(b - a, c - a) > tol and frozenset((ia, ic)) not in forbidden:  # convex, new diagonal
                rest = q[[v for v in idx if v not in (ia, ib, ic)]]
                inside = ((_cross2(b - a, rest - a) >= -tol) & (_cross2(c - b, rest - b) >= -tol)
                          & (_cross2(a - c, rest - c) >= -tol))
                if not inside.any():
                    tris.append((ia, ib, ic))
                    del idx[i % n]
                    i = (i - 1) % (n - 1)
                    break
            i = (i + 1) % n
        else:
            raise MeshValidationError(f"ear clipping of its open boundary found no ear with {n} of its vertices "
                                      "left (the boundary is degenerate in its plane, or the surface already joins "
                                      "its vertices across the hole)")
    if any(frozenset(e) in forbidden for e in ((idx[0], idx[1]), (idx[1], idx[2]), (idx[2], idx[0]))):
        raise MeshValidationError("the last cap triangle of its open boundary would repeat a surface triangle")
    tris.append(tuple(idx))
    return np.asarray(tris, dtype=np.int64)


def trim_boundary_teeth(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Remove, repeatedly, the triangles with two or three edges on an open boundary; returns (faces, removed).

    A cut along the triangles leaves such teeth along the boundary; their third edge joins
    two boundary vertices across the hole, which no cap may repeat, and they make the boundary
    zigzag. Taking them away makes the hole one triangle bigger each and the boundary smoother.
    """
    faces = np.asarray(faces)
    removed = 0
    while len(faces):
        directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        _, inv, counts = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True, return_counts=True)
        on_boundary = (counts[inv.reshape(-1)] == 1).reshape(3, -1).sum(axis=0)
        teeth = on_boundary >= 2
        if not teeth.any():
            break
        faces = faces[~teeth]
        removed += int(teeth.sum())
    return faces, removed


def cap_holes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Close each boundary loop with a cap that does not fold over itself; returns (vertices, faces, holes).

    Each loop is projected on its best-fit plane. When the loop is star-shaped from its area
    centroid (as a roughly round basal ring is), the cap is a fan from that centroid, put back on
    the plane; otherwise (a crescent, a kinked ring) the projected loop is ear-clipped. Either
    way the cap's projection is a triangulation of the loop, so the cap cannot intersect itself.
    Triangles jutting into a hole are removed first (`trim_boundary_teeth`). Raises
    MeshValidationError when a loop's projection is not a simple polygon.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces, _ = trim_boundary_teeth(faces)
    loops = meshcheck.boundary_loops(faces)
    vs, fs = [vertices], [faces]
    nv = len(vertices)
    on_ring = np.zeros(len(vertices), dtype=bool)
    for loop in loops:
        on_ring[loop] = True
    edges = meshcheck.unique_edges(faces)
    edges = edges[on_ring[edges].all(axis=1)]  # mesh edges between boundary vertices
    for loop in loops:
        ring = np.asarray(loop, dtype=np.int64)
        origin, q, axes = _ring_plane(vertices[ring])
        scale = float(np.abs(q).max())
        tol = 1e-9 * scale * scale
        orient = np.sign(_cross2(q, np.roll(q, -1, axis=0)).sum())  # +1: the loop runs counter-clockwise
        centre = _polygon_centroid(q)
        if _fan_is_valid(q, centre, tol):
            vs.append((origin + centre @ axes)[None])
            # the boundary runs along the faces' orientation; the cap runs against it
            fs.append(np.stack([np.roll(ring, -1), ring, np.full(len(ring), nv)], axis=1))
            nv += 1
            continue
        if not _is_simple(q):
            raise MeshValidationError(f"its open boundary of {len(ring)} vertices crosses itself when seen along "
                                      "its mean direction, so no flat cap fits it")
        pos = {int(g): i for i, g in enumerate(ring)}
        forbidden = {frozenset((pos[int(a)], pos[int(b)])) for a, b in edges
                     if int(a) in pos and int(b) in pos}
        forbidden -= {frozenset((i, (i + 1) % len(ring))) for i in range(len(ring))}  # the boundary itself
        order = range(len(ring)) if orient > 0 else range(len(ring) - 1, -1, -1)
        tri = _ear_clip(q, order, tol, forbidden)  # counter-clockwise in the plane
        tri = tri[:, ::-1] if orient > 0 else tri  # against the loop's direction
        fs.append(ring[tri])
    return np.concatenate(vs), np.concatenate(fs), len(loops)


# ---------------------------------------------------------------------------------------------
# Validation

def _where(name: str, source: str | None) -> str:
    return f"surface {name} (from {source!r})" if source else f"surface {name}"


def _sources(params: Mapping[str, Any] | None) -> dict[str, str]:
    """Surface name -> source file, from params['source'] (a path for all or a mapping per surface)."""
    src = (params or {}).get("source")
    if isinstance(src, Mapping):
        return {SURFACES[surface_index(k)]: os.fspath(v) for k, v in src.items()}
    if isinstance(src, (str, os.PathLike)):
        return {name: os.fspath(src) for name in SURFACES}
    return {}


def _clean(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices and drop unreferenced ones (keeps face order)."""
    uniq, inv = np.unique(np.round(vertices, 9), axis=0, return_inverse=True)
    faces = inv.reshape(-1)[faces]
    used, remap = np.unique(faces, return_inverse=True)
    return uniq[used], remap.reshape(faces.shape)


def _arrays(where: str, v: Any, f: Any) -> tuple[np.ndarray, np.ndarray]:
    """The surface's referenced vertices (V, 3) and triangles (F, 3), checked for shape, range and finiteness."""
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise MeshValidationError(f"{where}: need vertices (V, 3) and triangles (F, 3), got {v.shape} and "
                                  f"{f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.isfinite(f)) or not np.all(f == np.round(f)):
            raise MeshValidationError(f"{where}: triangle indices must be whole numbers")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise MeshValidationError(f"{where}: triangle indices out of range 0..{len(v) - 1} (found {int(f.min())}.."
                                  f"{int(f.max())})")
    used, remap = np.unique(f, return_inverse=True)
    v, f = v[used], remap.reshape(f.shape)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise MeshValidationError(f"{where}: {int(bad.sum())} of its {len(v)} vertices have non-finite coordinates "
                                  f"(NaN or infinity), e.g. {v[bad][0].tolist()}; fix the export or remove those "
                                  "vertices and the triangles that use them")
    return v, f


def _diagonal(v: np.ndarray) -> float:
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def _unit_guess(ratio: float) -> str:
    """The unit a size `ratio` times too small suggests (10: centimetres, 1000: metres)."""
    guesses = {10.0: "centimetres", 100.0: "decimetres", 1000.0: "metres", 25.4: "inches"}
    best = min(guesses, key=lambda r: abs(np.log(ratio / r)))
    return guesses[best] if abs(np.log(ratio / best)) < np.log(2.0) else "another unit"


def check_units(vertices: Sequence[np.ndarray], names: Sequence[str] = SURFACES,
                sources: Mapping[str, str] | None = None) -> None:
    """Raise MeshValidationError unless every surface (in mm) is sized like the others and the heart like a heart.

    A surface more than SURFACE_SIZE_RATIO times smaller or larger (bounding-box diagonal) than
    the median surface is in another unit than the rest; a whole heart outside
    HEART_DIAGONAL_MM (about 80-200 mm for an adult) needs `units=`.
    """
    sources = sources or {}
    diag = np.array([_diagonal(v) for v in vertices])
    ref = float(np.median(diag))
    sizes = ", ".join(f"{n} {d:.3g}" for n, d in zip(names, diag))
    for name, d in zip(names, diag):
        ratio = ref / max(d, 1e-300)
        if ratio > SURFACE_SIZE_RATIO:
            raise MeshValidationError(
                f"{_where(name, sources.get(name))} is {d:.3g} mm across, {ratio:.4g}x smaller than the other "
                f"surfaces (bounding-box diagonals in mm: {sizes}): it looks like it is in {_unit_guess(ratio)}; "
                "export all four surfaces in the same unit (or scale this one to mm)")
        if ratio < 1.0 / SURFACE_SIZE_RATIO:
            raise MeshValidationError(
                f"{_where(name, sources.get(name))} is {d:.3g} mm across, {1 / ratio:.4g}x larger than the other "
                f"surfaces (bounding-box diagonals in mm: {sizes}): the others look like they are in "
                f"{_unit_guess(1 / ratio)}; export all four surfaces in the same unit")
    heart = _diagonal(np.concatenate(list(vertices)))
    lo, hi = HEART_DIAGONAL_MM
    if lo <= heart <= hi:
        return
    if heart < 2.0:
        unit = "metres; pass units=\"m\""
    elif heart < lo:
        unit = "centimetres; pass units=\"cm\""
    else:
        unit = "micrometres; pass units=\"um\""
    files = sorted(set(sources.values()))
    raise MeshValidationError(f"the heart{' in ' + ', '.join(map(repr, files)) if files else ''} is {heart:.3g} "
                              f"mm across after the given units: it looks like {unit} (a biventricular heart is "
                              f"about 80-200 mm across; accepted {lo:g}-{hi:g} mm)")


def _self_intersection_text(v: np.ndarray, crossing: np.ndarray) -> str:
    return (f"{len(crossing)} edges pierce other faces, e.g. near {np.round(v[crossing[0, 0]], 2).tolist()} mm")


def _prepare_surface(where: str, v: np.ndarray, f: np.ndarray, repair: bool) -> tuple[np.ndarray, np.ndarray, list]:
    """Clean, repair on request and check one surface (vertices in mm, referenced and finite)."""
    fixes = []
    v, f = _clean(v, f)
    bad = meshcheck.degenerate_faces(v, f)
    if bad.any():
        if not repair:
            raise MeshValidationError(f"{where}: {int(bad.sum())} degenerate faces (repeated vertex or zero "
                                      "area); pass repair=True to remove them")
        f = f[~bad]
        if len(f) == 0:
            raise MeshValidationError(f"{where}: every face is degenerate (repeated vertex or zero area)")
        v, f = _clean(v, f)
        fixes.append(f"removed {int(bad.sum())} degenerate faces")
    capped = False
    if not meshcheck.is_watertight(f):
        loops = meshcheck.boundary_loops(f)
        if not repair:
            raise MeshValidationError(
                f"{where} is not watertight ({len(loops)} open boundary loop(s) or non-manifold/"
                "inconsistently wound edges); pass repair=True to cap the holes (e.g. an open basal plane)")
        import trimesh

        tm = trimesh.Trimesh(v, f, process=False)
        trimesh.repair.fix_winding(tm)
        v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
        f, teeth = trim_boundary_teeth(f)
        if teeth:
            fixes.append(f"removed {teeth} triangles jutting into the hole(s)")
        crossing = meshcheck.self_intersections(v, f)
        if len(crossing):  # checked before capping, so that only the input's own crossings are blamed on it
            raise MeshValidationError(f"{where} intersects itself ({_self_intersection_text(v, crossing)}), "
                                      "before any repair; remesh it")
        try:
            v, f, holes = cap_holes(v, f)
        except MeshValidationError as exc:
            raise MeshValidationError(f"{where}: the automatic cap failed: {exc}; cap the surface yourself (e.g. "
                                      "MeshLab: Filters > Remeshing > Close Holes) and load it again") from None
        fixes.append(f"capped {holes} hole(s)")
        capped = True
        if not meshcheck.is_watertight(f):
            raise MeshValidationError(f"{where} has non-manifold edges that capping cannot fix; repair it "
                                      "in a mesh tool (e.g. MeshLab) first")
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0
    if vol < 0:
        f = f[:, ::-1].copy()
        fixes.append("flipped to outward orientation")
    crossing = meshcheck.self_intersections(v, f)
    if len(crossing):
        if capped:
            raise MeshValidationError(
                f"{where}: the automatic cap of its open boundary intersects the surface "
                f"({_self_intersection_text(v, crossing)}); the input itself does not intersect itself. Cap the "
                "surface yourself (e.g. MeshLab: Filters > Remeshing > Close Holes, or cut it with a flat plane "
                "first) and load it again")
        raise MeshValidationError(f"{where} intersects itself ({_self_intersection_text(v, crossing)}); remesh it")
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
    """Validate four (vertices, faces) surfaces keyed by name or index and return a Shape in mm.

    `params['source']` (a path, or a mapping surface -> path) names the files in the errors.
    """
    if units not in UNITS_TO_MM:
        raise ValueError(f"units must be one of {', '.join(UNITS_TO_MM)}, got {units!r}")
    given = {surface_index(k): v for k, v in surfaces.items()}
    missing = [SURFACES[s] for s in range(len(SURFACES)) if s not in given]
    if missing:
        raise MeshValidationError(f"missing surface(s) {', '.join(missing)}; a heart needs all four: "
                                  f"{', '.join(SURFACES)}")
    sources = _sources(params)
    where = [_where(SURFACES[s], sources.get(SURFACES[s])) for s in range(len(SURFACES))]
    raw = [_arrays(where[s], *given[s]) for s in range(len(SURFACES))]
    raw = [(v * UNITS_TO_MM[units], f) for v, f in raw]
    check_units([v for v, _ in raw], SURFACES, sources)
    verts, faces, fixes = [], [], {}
    for s in range(len(SURFACES)):
        v, f, fx = _prepare_surface(where[s], *raw[s], repair)
        verts.append(v)
        faces.append(f)
        if fx:
            fixes[SURFACES[s]] = fx
    shape = Shape(shape_id, verts, faces, dict(params or {}, units=units, repairs=fixes))
    if crossing_tol_mm is not None:
        check_crossings(shape, crossing_tol_mm)
    return shape


# ---------------------------------------------------------------------------------------------
# Loaders

def load_shape(paths: Mapping[str | int, str | os.PathLike] | Sequence[str | os.PathLike], shape_id: str | None = None,
               units: str = "mm", repair: bool = False, crossing_tol_mm: float | None = 0.5) -> Shape:
    """Load four surface files, as a mapping {surface name or index: path} or a list in the order
    lv_endo, lv_epi, rv_endo, rv_epi."""
    if not isinstance(paths, Mapping):
        paths = list(paths)
        if len(paths) != len(SURFACES):
            raise MeshValidationError(f"got {len(paths)} mesh file(s); give four, in the order {', '.join(SURFACES)} "
                                      "(or one labelled file to load_labelled_mesh)")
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
    path = os.fspath(path)
    v, f, data = read_mesh(path)
    if not data:
        raise MeshValidationError(f"{path!r} has no per-triangle labels; give four files to load_shape")
    if label_key is None:
        if len(data) != 1:
            raise MeshValidationError(f"{path!r} has several cell arrays ({', '.join(data)}); choose one with "
                                      "label_key=")
        label_key = next(iter(data))
    if label_key not in data:
        raise MeshValidationError(f"no cell array {label_key!r} in {path!r}; found {', '.join(data)}")
    lab = data[label_key]
    surfaces = {}
    for name, value in labels.items():
        sel = f[lab == value]
        if len(sel) == 0:
            raise MeshValidationError(f"{path!r}: no triangles with label {value} (for {name}); labels present in "
                                      f"{label_key!r}: {sorted(np.unique(lab).tolist())}")
        surfaces[name] = (v, sel)
    sid = shape_id or os.path.splitext(os.path.basename(path))[0]
    return shape_from_meshes(surfaces, sid, units, repair, crossing_tol_mm, params={"source": path})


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

    source = "label volume"
    if not isinstance(volume, np.ndarray):
        source = os.fspath(volume)
        z = _guarded(source, "a NumPy .npy/.npz label volume", lambda: np.load(source, allow_pickle=False))
        if isinstance(z, np.ndarray):
            volume = z
        else:
            with z:
                if "labels" not in z:
                    raise MeshValidationError(f"{source!r} has no array 'labels' (found {', '.join(z.files)})")
                volume = z["labels"]
                spacing = z["spacing"] if "spacing" in z else spacing
                origin = z["origin"] if "origin" in z else origin
    vol = np.asarray(volume)
    if vol.ndim != 3:
        raise MeshValidationError(f"{source}: a label volume must be 3-D, got shape {vol.shape}")
    sp = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,))
    surfaces = {}
    for name, values in labels.items():
        mask = np.isin(vol, np.atleast_1d(values))
        if not mask.any():
            raise MeshValidationError(f"{source}: no voxels with label(s) {values} (for {name}); labels present: "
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
                             params={"source": source, "spacing": sp.tolist()})


_VOLUME_EXTS = (".npy", ".npz")


def load_heart(files: Sequence[str | os.PathLike] | Mapping[str, str | os.PathLike],
               labels: Mapping[str, int | Sequence[int]] | None = None, label_key: str | None = None,
               shape_id: str | None = None, units: str = "mm", repair: bool = False,
               crossing_tol_mm: float | None = 0.5) -> Shape:
    """A heart from files, whichever way they come: what `shapeuq show shape FILE...` calls.

    Four files (a list in the order lv_endo, lv_epi, rv_endo, rv_epi, or a mapping surface ->
    file) go to `load_shape`; one file with `labels` to `load_labelled_mesh`, or to
    `load_labelled_volume` for a .npy/.npz label image (labels may then list several values;
    its surfaces touch at shared walls, so crossings are not checked and `repair` is implied).
    """
    if isinstance(files, Mapping) or len(files) != 1:
        if labels:
            raise MeshValidationError("labels= is for one labelled file; four surface files need no labels")
        return load_shape(files, shape_id, units, repair, crossing_tol_mm)
    path = os.fspath(files[0])
    if not labels:
        raise MeshValidationError(f"one file {path!r}: give the label of each surface (e.g. lv_endo=1, lv_epi=2, "
                                  "rv_endo=3, rv_epi=4) or four surface files")
    if path.lower().endswith(_VOLUME_EXTS):
        if not os.path.exists(path):
            raise FileNotFoundError(f"label volume {path!r} does not exist")
        return load_labelled_volume(path, labels, shape_id=shape_id or os.path.splitext(os.path.basename(path))[0],
                                    units=units)
    single = {}
    for name, value in labels.items():
        vals = np.atleast_1d(value)
        if len(vals) != 1:
            raise MeshValidationError(f"{path!r}: a labelled mesh has one label per surface, got {list(vals)} for "
                                      f"{name}")
        single[name] = vals[0].item()
    return load_labelled_mesh(path, single, label_key, shape_id, units, repair, crossing_tol_mm)
