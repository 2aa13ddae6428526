"""Real hearts: the biv-me CMR contours of two people, their fitted reference surfaces, aligned to
the atlas frame (dataset `real`; `contour_observation` gives a frame's contours as a SliceObservation).

Shipped under `datasets/data/biv-me/` (Apache-2.0, see its SOURCE.md): person 1's fitted model
for all 25 frames of a cycle and the contours of its end-diastole and end-systole, person 2's two
frames. End-diastole is the fitted frame of largest LV cavity volume, end-systole of the least
(found, not assumed: frame 0 need not be end-diastole).

Reference surfaces of a frame, from the fitted model (vertices = S @ control points):
lv_endo = LV endocardium + mitral and aortic caps; rv_endo = RV septum + RV free wall + tricuspid
and pulmonary caps; lv_epi = LV epicardium + mitral and aortic rings and caps + the RV septum +
a strip (`closing.bridge`) from the LV/RV epicardial junction to the septum's border (the model's
LV epicardium meets the RV epicardium, not the septum); rv_epi = RV epicardium + tricuspid and
pulmonary rings and caps + the same strip + the septum, so that, as in the cohort, the RV
surfaces' septal side lies on the LV epicardium. Each is checked watertight. They are a reference,
not a ground truth: they are fits to the same contours.

Contour types map to surfaces by `bivme.SURFACE_OF_CONTOUR` (RV free wall + septum = RV
endocardium); a surface without contours is unobserved. Each frame is moved into the atlas frame
by `alignment.to_atlas_frame` from its landmarks (apex, mitral valve, RV inserts), then across
the long axis onto the mean centroid of its short-axis LV-endocardial contours (the apex-to-mitral
line runs 5-10 mm off the cavity's centre line, the cohort's LV cavity is centred on the axis);
`alignment_residual_mm` is the RMS distance of those centroids from the aligned axis (breath-hold
offsets and a tilt between the axis and the cavity show in it).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from shapeuq.core.registry import dataset
from shapeuq.core.types import SURFACES, surface_index
from shapeuq.datasets import bivme, closing, meshcheck
from shapeuq.datasets.alignment import Landmarks, RigidTransform, to_atlas_frame
from shapeuq.datasets.normals import estimate_normals
from shapeuq.datasets.shape import Shape
from shapeuq.datasets.slice_observation import SliceObservation

DATA_DIR = Path(__file__).resolve().parent / "data" / "biv-me"
PEOPLE = ("patient1", "patient2")
PHASES = ("ed", "es")
DATASET_VERSION = "biv-me-1"
_ID_RE = re.compile(r"^(patient\d+)-(ed|es)$")
_FRAME_FILE = re.compile(r"_frame_(\d+)\.txt$")

_LV_ENDO = ("LV_ENDOCARDIAL", "MITRAL_VALVE", "AORTA_VALVE")
_RV_ENDO = ("RV_SEPTUM", "RV_FREEWALL", "TRICUSPID_VALVE", "PULMONARY_VALVE")
_LV_EPI = ("LV_EPICARDIAL", "MITRAL_VALVE_CUT", "AORTA_VALVE_CUT", "MITRAL_VALVE", "AORTA_VALVE", "RV_SEPTUM")
_RV_EPI = ("RV_EPICARDIAL", "TRICUSPID_VALVE_CUT", "PULMONARY_VALVE__CUT", "TRICUSPID_VALVE", "PULMONARY_VALVE",
           "RV_SEPTUM")


@lru_cache(maxsize=1)
def model() -> bivme.BivModel:
    """The shipped biv-me model (subdivision matrix, faces, materials)."""
    return bivme.read_model(DATA_DIR / "model")


def reference_surfaces(biv: bivme.BivModel, control_points: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four closed reference surfaces (lv_endo, lv_epi, rv_endo, rv_epi) of one fit, in its
    coordinates (see the module docstring)."""
    v = biv.vertices(control_points)
    rv_epi_vertices = set(np.unique(biv.faces_of("RV_EPICARDIAL")).tolist())
    junction = [lp for lp in meshcheck.boundary_loops(biv.faces_of("LV_EPICARDIAL")) if set(lp) & rv_epi_vertices]
    septum = meshcheck.boundary_loops(biv.faces_of("RV_SEPTUM"))
    if len(junction) != 1 or len(septum) != 1:
        raise ValueError(f"the model's LV epicardium meets its RV epicardium in {len(junction)} loops and its "
                         f"septum has {len(septum)} border loops; one of each is needed to close the epicardia")
    strip = closing.bridge(v, junction[0], septum[0])
    parts = [biv.faces_of(*_LV_ENDO), np.vstack([biv.faces_of(*_LV_EPI), strip]), biv.faces_of(*_RV_ENDO),
             np.vstack([biv.faces_of(*_RV_EPI), strip])]
    return [closing.closed_surface(v, f, name) for f, name in zip(parts, SURFACES)]


def _frame_of(path: Path) -> int:
    m = _FRAME_FILE.search(path.name)
    if not m:
        raise bivme.RealDataError(f"{path}: a control-point file must be named *_frame_NNN.txt")
    return int(m.group(1))


@dataclass(frozen=True)
class Person:
    """One person's shipped files: fitted control points and contour files by frame, slice geometry."""

    name: str
    fits: dict[int, Path]
    contours: dict[int, Path]
    slice_info: Path


@lru_cache(maxsize=None)
def person(name: str) -> Person:
    """The shipped files of `name` (patient1 or patient2); contour files are matched to fits by the
    frame they hold."""
    if name not in PEOPLE:
        raise ValueError(f"unknown person {name!r}; the real dataset holds {', '.join(PEOPLE)}")
    root = DATA_DIR / name
    fits = {_frame_of(p): p for p in sorted((root / "fitted-control-points").glob("*.txt"))}
    contours = {}
    for path in sorted((root / "guidepoints").glob("GPFile_*.txt")):
        frames = bivme.read_contours(path).frames()
        if len(frames) != 1:
            raise bivme.RealDataError(f"{path}: holds frames {frames}; ship one frame per contour file")
        contours[frames[0]] = path
    missing = sorted(set(contours) - set(fits))
    if missing:
        raise bivme.RealDataError(f"{root}: contours of frame(s) {missing} have no fitted model")
    return Person(name, fits, contours, root / "guidepoints" / "SliceInfoFile.txt")


@lru_cache(maxsize=None)
def cavity_volumes(name: str, frame: int) -> tuple[float, float]:
    """(LV, RV) cavity volumes (mL) of one fitted frame of a person."""
    surfaces = reference_surfaces(model(), bivme.read_control_points(person(name).fits[frame]))
    shape = Shape(f"{name}-{frame}", [v for v, _ in surfaces], [f for _, f in surfaces])
    return shape.volume(0), shape.volume(2)


@lru_cache(maxsize=None)
def lv_volumes(name: str) -> dict[int, float]:
    """LV cavity volume (mL) of every fitted frame of a person (its closed LV endocardium only)."""
    biv = model()
    faces = biv.faces_of(*_LV_ENDO)
    out = {}
    for frame, path in person(name).fits.items():
        v, f = closing.closed_surface(biv.vertices(bivme.read_control_points(path)), faces, f"{name} frame {frame}")
        out[frame] = Shape(f"{name}-{frame}", [v] * 4, [f] * 4).volume(0)
    return out


def phase_frames(name: str) -> dict[str, int]:
    """{"ed": frame of largest LV volume, "es": frame of smallest}, among the fitted frames."""
    vols = lv_volumes(name)
    frames = {"ed": max(vols, key=vols.get), "es": min(vols, key=vols.get)}
    absent = [f"{ph} (frame {fr})" for ph, fr in frames.items() if fr not in person(name).contours]
    if absent:
        raise bivme.RealDataError(f"{DATA_DIR / name}: no contour file of {', '.join(absent)}")
    return frames


def landmarks(contours: bivme.ContourFile) -> Landmarks:
    """Apex, mitral-valve and RV-insert points of a frame's contour file."""
    def of(kind):
        return contours.points[contours.types == kind]
    apex, mitral, inserts = of("APEX_POINT"), of("MITRAL_VALVE"), of("RV_INSERT")
    absent = [k for k, p in (("APEX_POINT", apex), ("MITRAL_VALVE", mitral), ("RV_INSERT", inserts)) if not len(p)]
    if absent:
        raise bivme.RealDataError(f"{contours.path}: no {', '.join(absent)} landmark; the alignment to the atlas "
                                  "frame needs the apex, the mitral valve and the RV inserts")
    return Landmarks(apex.mean(axis=0), mitral, inserts)


def contour_points(contours: bivme.ContourFile) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, str]]:
    """(points (K, 3), surface (K,), slice id (K,), view of each slice) of a frame's contours."""
    keep = np.array([t.split("_", 1)[0] in ("SAX", "LAX") for t in contours.types])
    types = contours.types[keep]
    surface = np.array([bivme.SURFACE_OF_CONTOUR[t.split("_", 1)[1]] for t in types], dtype=np.int64)
    slice_id = contours.slice_id[keep]
    views: dict[int, str] = {}
    for s, t, line in zip(slice_id.tolist(), types, contours.line[keep].tolist()):
        view = t[:3].lower()
        if views.setdefault(s, view) != view:
            raise bivme.RealDataError(f"{contours.path}:{line}: slice {s} holds both short- and long-axis contours")
    return contours.points[keep], surface, slice_id, views


@dataclass
class RealFrame:
    """One real frame: its contours, landmarks, map into the atlas frame and reference Shape there."""

    id: str
    person: str
    phase: str
    frame: int
    contours: bivme.ContourFile
    to_atlas: RigidTransform
    shape: Shape

    def observation(self) -> SliceObservation:
        """The frame's contour points in the atlas frame, one surface label and slice id per point."""
        pts, surface, slice_id, views = contour_points(self.contours)
        return SliceObservation(points=self.to_atlas.apply(pts), surface=surface, sdf=np.zeros(len(pts)),
                                shape_id=self.id, scenario="real_contours", slice_id=slice_id, slice_view=views)


def sax_cavity_centres(points: np.ndarray, surface: np.ndarray, slice_id: np.ndarray,
                       views: dict[int, str]) -> np.ndarray:
    """(C, 3) centroids of the LV-endocardial contour of each short-axis slice that has one."""
    centres = [points[(slice_id == s) & (surface == 0)].mean(axis=0) for s, v in sorted(views.items())
               if v == "sax" and ((slice_id == s) & (surface == 0)).any()]
    return np.array(centres).reshape(-1, 3)


def _axis_residual(points: np.ndarray, surface: np.ndarray, slice_id: np.ndarray, views: dict[int, str]) -> float:
    c = sax_cavity_centres(points, surface, slice_id, views)
    return float(np.sqrt(np.mean(c[:, 0] ** 2 + c[:, 2] ** 2))) if len(c) else float("nan")


@lru_cache(maxsize=None)
def load_frame(shape_id: str) -> RealFrame:
    """The real frame `shape_id` (patient1-ed, patient1-es, patient2-ed, patient2-es)."""
    m = _ID_RE.match(shape_id)
    if not m or m.group(1) not in PEOPLE:
        raise ValueError(f"unknown real frame {shape_id!r}; ids are {', '.join(shape_ids())}")
    name, phase = m.group(1), m.group(2)
    frames = phase_frames(name)
    frame = frames[phase]
    who = person(name)
    contours = bivme.read_contours(who.contours[frame]).frame(frame)
    pts, surface, slice_id, views = contour_points(contours)
    transform = to_atlas_frame(landmarks(contours), sax_cavity_centres(pts, surface, slice_id, views))
    surfaces = reference_surfaces(model(), bivme.read_control_points(who.fits[frame]))
    verts = [transform.apply(v) for v, _ in surfaces]
    faces = [f for _, f in surfaces]
    vols = {ph: cavity_volumes(name, fr) for ph, fr in frames.items()}
    residual = _axis_residual(transform.apply(pts), surface, slice_id, views)
    params = {
        "person": name, "phase": phase, "frame": frame, "source": str(who.contours[frame].relative_to(DATA_DIR)),
        "lv_volume_ml": vols[phase][0], "rv_volume_ml": vols[phase][1],
        "lv_ef": (vols["ed"][0] - vols["es"][0]) / vols["ed"][0], "rv_ef": (vols["ed"][1] - vols["es"][1]) / vols["ed"][1],
        "alignment_residual_mm": residual,
        "rv_epi_self_intersections": int(len(meshcheck.self_intersections(verts[3], faces[3]))),
        "dataset_version": DATASET_VERSION,
    }
    return RealFrame(shape_id, name, phase, frame, contours, transform, Shape(shape_id, verts, faces, params))


def shape_ids(split: str = "all") -> list[str]:
    """Ids of a split: "all", "ed", "es" or a person's name."""
    ids = [f"{p}-{ph}" for p in PEOPLE for ph in PHASES]
    if split == "all":
        return ids
    if split in PHASES:
        return [i for i in ids if i.endswith(f"-{split}")]
    if split in PEOPLE:
        return [i for i in ids if i.startswith(f"{split}-")]
    raise ValueError(f"unknown split {split!r} of the real dataset; choose one of {', '.join(RealDataset.split_names)}")


class RealDataset:
    """The shipped real frames as a registered dataset: `ids(split)`, `load(shape_id)`, `description`."""

    split_names = ("all", *PHASES, *PEOPLE)
    version = DATASET_VERSION

    def ids(self, split: str = "all") -> list[str]:
        return shape_ids(split)

    def load(self, shape_id: str) -> Shape:
        return load_frame(shape_id).shape

    @property
    def description(self) -> str:
        return ("real hearts: biv-me cine-MRI contours and fitted reference surfaces of two people, end-diastole "
                "and end-systole, in the atlas frame (Apache-2.0; datasets/data/biv-me/SOURCE.md); their contours: "
                "datasets.real.contour_observation")


REAL = dataset("real")(RealDataset())


def contour_observation(shape: Shape, surfaces: list = [0, 1, 2, 3],  # noqa: B006
                        normals: str = "none", hold_out: str = "none") -> SliceObservation:
    """The real frame's contour points on the chosen surfaces (those without contours stay
    unobserved), in the atlas frame; normals "estimated" by PCA of each surface's points;
    `hold_out` as `SliceObservation.split` (the held-out slices' points in `held_out`).

    Not a registered scenario: a scenario draws a random observation of any heart, while these
    contours are one fixed observation of one real frame."""
    if shape.params.get("dataset_version") != DATASET_VERSION:
        raise ValueError(f"contour_observation observes the frames of the real dataset, not {shape.id!r}; "
                         f"use dataset 'real' ({', '.join(shape_ids())})")
    if normals not in ("none", "estimated"):
        raise ValueError(f"normals must be 'none' or 'estimated' for real contours (there are no true "
                         f"normals), got {normals!r}")
    obs = load_frame(shape.id).observation()
    idx = sorted({surface_index(s) for s in surfaces})
    keep = np.isin(obs.surface, idx)
    views = {s: v for s, v in obs.slice_view.items() if s in set(obs.slice_id[keep].tolist())}
    given = None
    if normals == "estimated":
        given = np.zeros((int(keep.sum()), 3))
        for s in np.unique(obs.surface[keep]):
            on = obs.surface[keep] == s
            given[on] = estimate_normals(obs.points[keep][on])
    return SliceObservation(points=obs.points[keep], surface=obs.surface[keep], sdf=np.zeros(int(keep.sum())),
                            shape_id=shape.id, scenario="real_contours", params=dict(surfaces=idx, normals=normals, hold_out=hold_out),
                            normals=given, normals_source=normals, slice_id=obs.slice_id[keep],
                            slice_view=views).split(hold_out)
