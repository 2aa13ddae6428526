"""Readers of the biv-me files: CMR contour points, slice geometry, fitted control points, model.

Each reader is a small parser of its own (no pandas): a malformed line is refused with a
`RealDataError` naming the file, the line number, what is wrong and how to fix it.

- contour file (`GPFile_*.txt`): an optional header, then tab-separated `x y z contour-type slice weight
  time-frame` in mm, scanner coordinates; the fifth column is the image slice, not the frame.
- slice file (`SliceInfoFile.txt`): per slice its DICOM ImagePositionPatient,
  ImageOrientationPatient and PixelSpacing (a slice listed twice must repeat the same values).
- control points (`*_model_frame_NNN.txt`): the fitted model's 388 control points, `x,y,z,Frame`.
- model: the subdivision matrix S (vertices = S @ control points), the faces (1-based in the file)
  and each face's material (LV_ENDOCARDIAL, RV_SEPTUM, ..., the valve caps and their rings).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CONTOUR_TYPES = (
    "SAX_LV_ENDOCARDIAL", "SAX_LV_EPICARDIAL", "SAX_RV_FREEWALL", "SAX_RV_SEPTUM", "SAX_RV_EPICARDIAL",
    "LAX_LV_ENDOCARDIAL", "LAX_LV_EPICARDIAL", "LAX_RV_FREEWALL", "LAX_RV_SEPTUM", "LAX_RV_EPICARDIAL",
)
LANDMARK_TYPES = ("APEX_POINT", "MITRAL_VALVE", "AORTA_VALVE", "TRICUSPID_VALVE", "PULMONARY_VALVE", "RV_INSERT")
# contour type (without its SAX_/LAX_ prefix) -> surface index (lv_endo, lv_epi, rv_endo, rv_epi);
# the RV endocardium is contoured in two parts, the free wall and the septum
SURFACE_OF_CONTOUR = {"LV_ENDOCARDIAL": 0, "LV_EPICARDIAL": 1, "RV_FREEWALL": 2, "RV_SEPTUM": 2, "RV_EPICARDIAL": 3}
N_CONTROL_POINTS = 388


class RealDataError(ValueError):
    """A real-data file cannot be read; the message names the file (and line) and the fix."""


def _fail(path: str | os.PathLike, line: int | None, what: str) -> RealDataError:
    where = f"{os.fspath(path)}:{line}" if line is not None else os.fspath(path)
    return RealDataError(f"{where}: {what}")


def _lines(path: str | os.PathLike) -> list[str]:
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read().splitlines()
    except OSError as exc:
        raise _fail(path, None, f"cannot be read ({exc.strerror}); check the path") from None
    except UnicodeDecodeError:
        raise _fail(path, None, "is not UTF-8 text; give the biv-me text file, not a binary one") from None


def _number(path, line: int, text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _fail(path, line, f"{what} {text!r} is not a number") from None
    if not np.isfinite(value):
        raise _fail(path, line, f"{what} {text!r} is not finite")
    return value


def _integer(path, line: int, text: str, what: str) -> int:
    value = _number(path, line, text, what)
    if not value.is_integer():
        raise _fail(path, line, f"{what} {text!r} is not an integer")
    return int(value)


def _columns(path) -> list[tuple[int, list[str]]]:
    """(1-based line number, whitespace-separated columns) of each non-empty line of a text file."""
    return [(i, text.split()) for i, text in enumerate(_lines(path), start=1) if text.strip()]


@dataclass
class ContourFile:
    """The rows of one contour file: points (N, 3) mm, their type, slice, weight and time frame."""

    path: str
    points: np.ndarray
    types: np.ndarray  # (N,) str
    slice_id: np.ndarray  # (N,) int
    weight: np.ndarray  # (N,) float
    time_frame: np.ndarray  # (N,) int
    line: np.ndarray  # (N,) int, 1-based line number of each row in the file

    def frames(self) -> list[int]:
        """The frames the file holds. A slice contoured at two time frames means two frames; a slice
        whose time frame merely differs from the others' (biv-me labels one long-axis slice `1.0` in
        every file) does not, and its rows belong to the file's one frame."""
        per_slice = {int(s): set(self.time_frame[self.slice_id == s].tolist()) for s in np.unique(self.slice_id)}
        if all(len(t) == 1 for t in per_slice.values()):
            values, counts = np.unique([next(iter(t)) for t in per_slice.values()], return_counts=True)
            return [int(values[np.argmax(counts)])]
        return sorted({int(t) for t in self.time_frame})

    def frame(self, time_frame: int | None = None) -> ContourFile:
        """The rows of one frame: all rows when the file holds one frame (and `time_frame` is None or
        that frame), otherwise the rows whose time-frame column is `time_frame`."""
        frames = self.frames()
        if len(frames) == 1 and time_frame in (None, frames[0]):
            return self
        if time_frame is None:
            raise _fail(self.path, None, f"holds {len(frames)} frames ({', '.join(map(str, frames))}); "
                                         "choose one with time_frame=")
        keep = self.time_frame == int(time_frame)
        if not keep.any():
            raise _fail(self.path, None, f"holds no rows of time frame {time_frame}; it holds "
                                         f"{', '.join(map(str, frames))}")
        return ContourFile(self.path, self.points[keep], self.types[keep], self.slice_id[keep], self.weight[keep],
                           self.time_frame[keep], self.line[keep])


def read_contours(path: str | os.PathLike) -> ContourFile:
    """Parse a biv-me contour file (`GPFile_*.txt`)."""
    lines = _lines(path)
    first = 1 if lines and lines[0].lower().startswith("x") else 0  # the header line is optional
    known = set(CONTOUR_TYPES) | set(LANDMARK_TYPES)
    pts, types, slices, weights, times, where = [], [], [], [], [], []
    for i, text in enumerate(lines[first:], start=first + 1):
        if not text.strip():
            continue
        cols = text.strip().split("\t")
        if len(cols) != 7:
            raise _fail(path, i, f"has {len(cols)} tab-separated columns, expected 7 "
                                 "(x, y, z, contour type, slice, weight, time frame)")
        xyz = [_number(path, i, c, name) for c, name in zip(cols[:3], "xyz")]
        if cols[3] not in known:
            raise _fail(path, i, f"unknown contour type {cols[3]!r}; known: {', '.join(sorted(known))}")
        pts.append(xyz)
        types.append(cols[3])
        slices.append(_integer(path, i, cols[4], "slice"))
        weights.append(_number(path, i, cols[5], "weight"))
        times.append(_integer(path, i, cols[6], "time frame"))
        where.append(i)
    if not pts:
        raise _fail(path, None, "holds no contour points")
    return ContourFile(os.fspath(path), np.array(pts, dtype=np.float64), np.array(types), np.array(slices),
                       np.array(weights), np.array(times), np.array(where))


@dataclass(frozen=True)
class SliceGeometry:
    """One image slice: DICOM position (mm) of its first pixel, row and column directions, pixel size."""

    slice_id: int
    position: np.ndarray
    row: np.ndarray
    column: np.ndarray
    pixel_mm: tuple[float, float]

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.row, self.column)
        return n / np.linalg.norm(n)


def read_slice_info(path: str | os.PathLike) -> dict[int, SliceGeometry]:
    """Parse a biv-me `SliceInfoFile.txt`: slice id -> SliceGeometry."""
    out: dict[int, SliceGeometry] = {}
    for i, text in enumerate(_lines(path), start=1):
        if not text.strip():
            continue
        tok = text.split()
        try:
            k = next(j for j, t in enumerate(tok) if t in ("sliceID:", "frameID:"))
            p = tok.index("ImagePositionPatient")
            o = tok.index("ImageOrientationPatient")
            s = tok.index("PixelSpacing")
        except (StopIteration, ValueError):
            raise _fail(path, i, "needs the fields sliceID: (or frameID:), ImagePositionPatient, "
                                 "ImageOrientationPatient and PixelSpacing") from None
        if len(tok) < s + 3 or o != p + 4 or s != o + 7:
            raise _fail(path, i, "needs 3 position, 6 orientation and 2 pixel-spacing numbers")
        sid = _integer(path, i, tok[k + 1], "slice id")
        pos = np.array([_number(path, i, t, "position") for t in tok[p + 1:p + 4]])
        ori = np.array([_number(path, i, t, "orientation") for t in tok[o + 1:o + 7]])
        pix = tuple(_number(path, i, t, "pixel spacing") for t in tok[s + 1:s + 3])
        row, col = ori[:3], ori[3:]
        if abs(np.linalg.norm(row) - 1) > 1e-2 or abs(np.linalg.norm(col) - 1) > 1e-2 or abs(row @ col) > 1e-2:
            raise _fail(path, i, "ImageOrientationPatient must be two orthogonal unit vectors")
        geo = SliceGeometry(sid, pos, row / np.linalg.norm(row), col / np.linalg.norm(col), pix)  # type: ignore[arg-type]
        if sid in out:
            old = out[sid]
            if not (np.allclose(old.position, pos) and np.allclose(old.row, geo.row) and np.allclose(old.column, geo.column)):
                raise _fail(path, i, f"slice {sid} is listed again with a different geometry; keep one")
            continue
        out[sid] = geo
    if not out:
        raise _fail(path, None, "lists no slices")
    return out


def read_control_points(path: str | os.PathLike) -> np.ndarray:
    """Parse a fitted model's control points (`x,y,z,Frame`): (388, 3) mm."""
    lines = [t for t in _lines(path)]
    if not lines or lines[0].replace(" ", "").lower() != "x,y,z,frame":
        raise _fail(path, 1, "the first line must be the header `x,y,z,Frame`")
    rows = []
    for i, text in enumerate(lines[1:], start=2):
        if not text.strip():
            continue
        cols = text.split(",")
        if len(cols) != 4:
            raise _fail(path, i, f"has {len(cols)} comma-separated columns, expected 4 (x, y, z, Frame)")
        rows.append([_number(path, i, c, name) for c, name in zip(cols[:3], "xyz")])
    if len(rows) != N_CONTROL_POINTS:
        raise _fail(path, None, f"holds {len(rows)} control points, the biv-me model has {N_CONTROL_POINTS}")
    return np.array(rows)


@dataclass
class BivModel:
    """The biv-me subdivision model: S (V x 388), faces (F, 3) 0-based and each face's material."""

    subdivision: object  # scipy.sparse matrix
    faces: np.ndarray
    materials: np.ndarray  # (F,) str

    def vertices(self, control_points: np.ndarray) -> np.ndarray:
        """Mesh vertices (V, 3) mm of one fit."""
        return np.asarray(self.subdivision @ control_points)

    def faces_of(self, *materials: str) -> np.ndarray:
        """The faces whose material is one of `materials`."""
        missing = [m for m in materials if m not in set(self.materials.tolist())]
        if missing:
            raise ValueError(f"the model has no faces of material(s) {', '.join(missing)}")
        return self.faces[np.isin(self.materials, materials)]


def read_model(folder: str | os.PathLike) -> BivModel:
    """Read `subdivision_matrix_sparse.mat`, `ETIndicesSorted.txt` (1-based faces) and
    `ETIndicesMaterials.txt` from a folder and check that they agree."""
    import scipy.io

    folder = Path(folder)
    mat = folder / "subdivision_matrix_sparse.mat"
    try:
        subdivision = scipy.io.loadmat(mat)["S"]
    except (OSError, ValueError, KeyError) as exc:
        raise _fail(mat, None, f"is not the biv-me subdivision matrix (a MATLAB file with a sparse 'S'): {exc}") from None
    n_vertices, n_controls = subdivision.shape
    if n_controls != N_CONTROL_POINTS:
        raise _fail(mat, None, f"S has {n_controls} columns, the model has {N_CONTROL_POINTS} control points")
    face_path = folder / "ETIndicesSorted.txt"
    faces = []
    for i, cols in _columns(face_path):
        if len(cols) != 3:
            raise _fail(face_path, i, f"has {len(cols)} vertex indices, a triangle needs 3")
        idx = [_integer(face_path, i, c, "vertex index") for c in cols]
        if min(idx) < 1 or max(idx) > n_vertices:
            raise _fail(face_path, i, f"vertex index outside 1..{n_vertices} (the file is 1-based)")
        faces.append(idx)
    mat_path = folder / "ETIndicesMaterials.txt"
    materials = []
    for i, cols in _columns(mat_path):
        if len(cols) != 2 or _integer(mat_path, i, cols[0], "face index") != len(materials):
            raise _fail(mat_path, i, f"must be `<face index {len(materials)}> <material>`")
        materials.append(cols[1])
    if len(materials) != len(faces):
        raise _fail(mat_path, None, f"names {len(materials)} materials for the {len(faces)} faces of {face_path.name}")
    return BivModel(subdivision, np.array(faces, dtype=np.int64) - 1, np.array(materials))
