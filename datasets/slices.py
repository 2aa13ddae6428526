"""Cine-MRI slice observations: contour points on image planes, and the `cmr_slices` scenario.

A CMR study images a stack of short-axis (SAX) planes from the base to the apex (8 mm slices with
a 2 mm gap) and two or three long-axis (LAX) planes through the LV axis; each slice's contours
are traced in its plane, densely (about one point per 2 mm), and each slice is shifted in its
plane by its own breath-hold (1.5-2 mm SD). `cmr_slices` draws that from a heart of the atlas
frame (LV axis +y, RV towards -x):

- SAX planes y = const, `slice_thickness_mm + slice_gap_mm` apart, the first at a uniformly random
  phase below the top of the LV cavity, down to the epicardial apex;
- LAX planes through the y axis at `long_axis_deg` around it from the plane that holds the RV
  centre (-x): 0, 60 and 120 degrees are the 4-, 2- and 3-chamber views of the 17-segment model,
  whose three views lie 60 degrees apart;
- each surface's plane section (closed polylines) resampled every `point_spacing_mm` of arc
  length from a random phase; the points on the basal cap (within `CAP_MARGIN_MM` of the
  generator's basal plane: the valve openings, which are not contoured) and the LV- and
  RV-epicardial points on the septum (contoured once, as RV endocardium, as in biv-me's
  contours) are dropped;
- one in-plane shift per slice, N(0, shift_sd_mm^2) along each in-plane axis, and per-point
  in-plane noise N(0, sigma^2) along each in-plane axis (1 pixel = 1.4 mm).

Points keep their slice id (`SliceObservation.slice_id`), so that a held-out-slice split is one
`select` away (`hold_out="alternate"` returns every other SAX slice and two LAX views, with the
rest in `held_out`); `true_points` are the positions before shift and noise. `contours="recorded"`
observes a real frame (dataset `real`) by its own contours instead, through the same scenario.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from shapeuq.core.params import Rule, constraints
from shapeuq.core.registry import scenario
from shapeuq.core.types import NORMALS_SOURCES, SURFACES, surface_index
from shapeuq.datasets.normals import angular_error_deg, estimate_normals, perturb_normals
from shapeuq.datasets.shape import Shape
from shapeuq.datasets.slice_observation import HOLD_OUT, SliceObservation

CONTOUR_SOURCES = ("simulated", "recorded")
CAP_MARGIN_MM = 2.0  # points this close below the basal plane (or above it) belong to the valve openings
SEPTUM_TOL_MM = 0.5  # an epicardial point this close to its septal twin surface lies on the septum
# the septum is contoured once, as RV endocardium: the LV- and RV-epicardial points lying on it
# (on the RV endocardium, on the LV epicardium) are not contoured
_SEPTAL_TWIN = {1: 2, 3: 1}


def plane_section(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> list[np.ndarray]:
    """The closed polylines (each (P, 3), mm) where the plane through `origin` with `normal` cuts a
    closed triangle mesh. A vertex on the plane counts as above it, so every crossed triangle has
    exactly two crossed edges and the segments chain into loops."""
    d = (np.asarray(vertices, dtype=np.float64) - origin) @ (normal / np.linalg.norm(normal))
    above = d >= 0
    edges = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1)  # (F, 3, 2)
    crossed = above[edges[..., 0]] != above[edges[..., 1]]
    hit = crossed.any(axis=1)
    if not hit.any():
        return []
    keys = np.sort(edges[hit], axis=2)  # (H, 3, 2)
    mask = crossed[hit]
    pairs = keys[mask].reshape(-1, 2, 2)  # the two crossed edges of each crossed face
    uniq, inv = np.unique(pairs.reshape(-1, 2), axis=0, return_inverse=True)
    seg = inv.reshape(-1, 2)  # (H, 2) edge ids joined by each face
    a, b = uniq[:, 0], uniq[:, 1]
    t = d[a] / (d[a] - d[b])
    points = vertices[a] + t[:, None] * (vertices[b] - vertices[a])
    neighbours: dict[int, list[int]] = {}
    for e0, e1 in seg.tolist():
        neighbours.setdefault(e0, []).append(e1)
        neighbours.setdefault(e1, []).append(e0)
    loops, seen = [], set()
    for start in neighbours:
        if start in seen:
            continue
        loop, prev, cur = [start], None, start
        seen.add(start)
        while True:
            nxt = [e for e in neighbours[cur] if e != prev]
            if not nxt or nxt[0] == start:
                break
            prev, cur = cur, nxt[0]
            if cur in seen:
                break
            seen.add(cur)
            loop.append(cur)
        if len(loop) >= 3:
            loops.append(points[loop])
    return loops


def resample_loop(loop: np.ndarray, spacing: float, phase: float) -> np.ndarray:
    """Points every `spacing` mm of arc length along a closed polyline, the first at `phase` mm."""
    closed = np.vstack([loop, loop[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.arange(phase % spacing, s[-1], spacing)
    return np.stack([np.interp(at, s, closed[:, k]) for k in range(3)], axis=1)


def in_plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal directions spanning the plane with unit `normal`."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def misregister(points: np.ndarray, slice_id: np.ndarray, normals: list[np.ndarray], shift_sd: float, sigma: float,
                rng: np.random.Generator) -> np.ndarray:
    """Points moved within their slice's plane (slice k has unit normal `normals[k]`): one shift per
    slice, N(0, shift_sd^2) along each of two in-plane axes, plus per-point N(0, sigma^2) likewise."""
    out = np.array(points, dtype=np.float64)
    for k, normal in enumerate(normals):
        on = slice_id == k
        e1, e2 = in_plane_axes(np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal))
        shift = rng.normal(scale=shift_sd, size=2) if shift_sd > 0 else np.zeros(2)
        noise = rng.normal(scale=sigma, size=(int(on.sum()), 2)) if sigma > 0 else np.zeros((int(on.sum()), 2))
        out[on] += (shift[0] + noise[:, :1]) * e1 + (shift[1] + noise[:, 1:]) * e2
    return out


def cmr_planes(shape: Shape, spacing: float, long_axis_deg, rng: np.random.Generator) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(view, origin, unit normal) of the SAX stack from base to apex and of the LAX planes."""
    top = float(shape.vertices[0][:, 1].max())
    bottom = float(shape.vertices[1][:, 1].min())
    planes = []
    y = top - rng.uniform(0.0, spacing)
    while y > bottom:
        planes.append(("sax", np.array([0.0, y, 0.0]), np.array([0.0, 1.0, 0.0])))
        y -= spacing
    for deg in long_axis_deg:
        th = np.radians(deg)
        towards_rv = np.array([-np.cos(th), 0.0, -np.sin(th)])
        planes.append(("lax", np.zeros(3), np.cross(towards_rv, [0.0, 1.0, 0.0])))
    return planes


def _cap_mask(shape: Shape, points: np.ndarray) -> np.ndarray:
    """Points on the basal cap (the valve openings) of a generated heart; none for other shapes."""
    from shapeuq.datasets.generator import basal_plane

    if "base_tilt_deg" not in shape.params:
        return np.zeros(len(points), dtype=bool)
    n, q = basal_plane(shape.params)
    return (points - q) @ n > -CAP_MARGIN_MM


def _recorded(shape: Shape, rng: np.random.Generator, surfaces: list[int], max_points: int | None, normals: str,
              hold_out: str) -> SliceObservation:
    """A real frame's recorded contours on `surfaces`, at most `max_points` of them (a random subset)."""
    from shapeuq.datasets import real

    obs = real.contour_observation(shape, surfaces=surfaces)
    if max_points is not None and len(obs) > max_points:
        keep = np.sort(rng.choice(len(obs), size=int(max_points), replace=False))
        obs = replace(obs, points=obs.points[keep], surface=obs.surface[keep], sdf=obs.sdf[keep],
                      slice_id=obs.slice_id[keep], slice_view={k: v for k, v in obs.slice_view.items()
                                                               if k in set(obs.slice_id[keep].tolist())})
    if normals == "oracle":
        raise ValueError("recorded contours have no true normals; use normals='estimated' or 'none'")
    given = None
    if normals == "estimated":
        given = np.zeros_like(obs.points)
        for s in np.unique(obs.surface):
            on = obs.surface == s
            given[on] = estimate_normals(obs.points[on])
    params = dict(contours="recorded", surfaces=surfaces, max_points=max_points, normals=normals, hold_out=hold_out)
    return replace(obs, scenario="cmr_slices", params=params, normals=given, normals_source=normals).split(hold_out)


def _true_normals(shape: Shape, points: np.ndarray, s: int) -> np.ndarray:
    from shapeuq.datasets.triangles import face_normals

    _, tri = shape.closest_points(points, s)
    v, f = shape.mesh(s)
    return face_normals(v, f)[tri]


@scenario("cmr_slices")
@constraints(slice_thickness_mm=Rule(above=0.0, doc="SAX slice thickness; with the gap, the distance between planes"),
             slice_gap_mm=Rule(minimum=0.0),
             point_spacing_mm=Rule(above=0.0, doc="arc length between contour points within a slice"),
             shift_sd_mm=Rule(minimum=0.0, doc="SD of each slice's in-plane shift (breath-hold misregistration)"),
             sigma=Rule(minimum=0.0, doc="SD of each point's in-plane contour noise"),
             surfaces=Rule(choices=(*range(len(SURFACES)), *SURFACES)), max_points=Rule(minimum=1),
             normals=Rule(choices=NORMALS_SOURCES), normal_noise_deg=Rule(minimum=0.0),
             hold_out=Rule(choices=HOLD_OUT, doc="slices kept out of the observation for a held-out score"),
             contours=Rule(choices=CONTOUR_SOURCES, doc="simulated planes, or a real frame's recorded contours"))
def cmr_slices(shape: Shape, rng: np.random.Generator, slice_thickness_mm: float = 8.0, slice_gap_mm: float = 2.0,
               long_axis_deg: list = [0.0, 60.0, 120.0], point_spacing_mm: float = 2.0,  # noqa: B006
               shift_sd_mm: float = 1.75, sigma: float = 1.4, surfaces: list = [0, 1, 2, 3],  # noqa: B006
               max_points: int | None = None, normals: str = "none",
               normal_noise_deg: float = 0.0, hold_out: str = "none", contours: str = "simulated") -> SliceObservation:
    """Contour points on short- and long-axis image planes, each slice shifted in its plane, each point
    noisy in-plane: a cine-MRI study of the heart (see the module docstring). With
    contours="recorded", a real frame's own contours instead (dataset `real`; the plane, shift and
    noise parameters do not apply, `surfaces`, `max_points`, `normals` and `hold_out` do)."""
    idx = sorted({surface_index(s) for s in surfaces})
    if not idx:
        raise ValueError(f"surfaces must name at least one of {', '.join(SURFACES)}")
    if contours not in CONTOUR_SOURCES:
        raise ValueError(f"contours must be one of {', '.join(CONTOUR_SOURCES)}, got {contours!r}")
    if contours == "recorded":
        return _recorded(shape, rng, idx, max_points, normals, hold_out)
    bad = [a for a in long_axis_deg if not 0.0 <= float(a) < 180.0]
    if bad:
        raise ValueError(f"long_axis_deg must list angles in [0, 180) (a plane through the axis repeats every "
                         f"180 degrees), got {bad[0]!r}")
    spacing = float(slice_thickness_mm) + float(slice_gap_mm)
    planes = cmr_planes(shape, spacing, long_axis_deg, rng)
    pts, lab, sid = [], [], []
    for k, (_, origin, normal) in enumerate(planes):
        for s in idx:
            for loop in plane_section(*shape.mesh(s), origin, normal):
                p = resample_loop(loop, point_spacing_mm, rng.uniform(0.0, point_spacing_mm))
                keep = ~_cap_mask(shape, p)
                if s in _SEPTAL_TWIN and keep.any():
                    keep &= np.abs(shape.sdf(p, _SEPTAL_TWIN[s])) > SEPTUM_TOL_MM
                pts.append(p[keep])
                lab.append(np.full(int(keep.sum()), s))
                sid.append(np.full(int(keep.sum()), k))
    true = np.concatenate(pts) if pts else np.zeros((0, 3))
    labels = np.concatenate(lab).astype(np.int64) if lab else np.zeros(0, dtype=np.int64)
    slice_id = np.concatenate(sid).astype(np.int64) if sid else np.zeros(0, dtype=np.int64)
    if not len(true):
        raise ValueError(f"{shape.id}: the CMR planes cut none of the surfaces {idx}")
    if max_points is not None and len(true) > max_points:
        keep = np.sort(rng.choice(len(true), size=int(max_points), replace=False))
        true, labels, slice_id = true[keep], labels[keep], slice_id[keep]
    observed = misregister(true, slice_id, [normal for _, _, normal in planes], shift_sd_mm, sigma, rng)
    given, err = None, None
    if normals != "none":
        true_n = np.zeros_like(true)
        for s in idx:
            on = labels == s
            if on.any():
                true_n[on] = _true_normals(shape, true[on], s)
        if normals == "oracle":
            given = perturb_normals(true_n, normal_noise_deg, rng)
        else:
            given = np.zeros_like(observed)
            for s in np.unique(labels):
                on = labels == s
                given[on] = estimate_normals(observed[on])
        err = float(angular_error_deg(given, true_n).mean())
    params = dict(slice_thickness_mm=float(slice_thickness_mm), slice_gap_mm=float(slice_gap_mm),
                  long_axis_deg=[float(a) for a in long_axis_deg], point_spacing_mm=float(point_spacing_mm),
                  shift_sd_mm=float(shift_sd_mm), sigma=float(sigma), surfaces=idx, max_points=max_points,
                  normals=normals, normal_noise_deg=float(normal_noise_deg), hold_out=hold_out, contours=contours)
    return SliceObservation(points=observed, surface=labels, sdf=np.zeros(len(observed)), shape_id=shape.id,
                            scenario="cmr_slices", params=params, normals=given, normals_source=normals,
                            normal_error_deg=err, true_points=true, slice_id=slice_id,
                            slice_view={k: planes[k][0] for k in range(len(planes))}).split(hold_out)
