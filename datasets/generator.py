"""Parametric biventricular heart generator: four watertight surfaces in mm.

Each surface is the zero set of a smooth implicit function (negative inside):

* LV endocardium: a prolate superellipsoid (`lv_radius`, `lv_half_length`, bluntness `lv_shape`),
  plus low-frequency random perturbations, capped by a tilted basal plane;
* LV epicardium: the same form with axes grown by the basal and apical wall thicknesses;
* RV endocardium: an ellipsoidal blob on the septal side, minus the LV epicardium (so its septal
  side lies exactly on the LV epicardium), capped by the same basal plane;
* RV epicardium: the blob dilated by the RV free-wall thickness, minus the LV epicardium.

Geometry frame: the LV long axis is y (apex at low y, base at high y), the LV equator is at
y = 0, the RV lies around the -x direction. Every surface is extracted by marching cubes on a
`GRID_MM` grid and simplified by quadric decimation until its two-sided error is below
`MAX_SIMPLIFY_ERROR_MM`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shapeuq.datasets import meshcheck

GENERATOR_VERSION = "bv-5"
GRID_MM = 0.9
MAX_SIMPLIFY_ERROR_MM = 0.05
KINDS = ("healthy", "dcm", "hcm", "rv-dilated")
SEXES = ("male", "female")

# Heart size relative to the pooled mean heart, per sex: (median, log-SD) of a log-normal.
# Every length scales with it (volumes with its cube), so size is the population's dominant mode.
# Tuned so that the measured cavity and myocardial volumes match UK Biobank (see docs/cohort.md).
SIZE_DISTRIBUTIONS: dict[str, tuple[float, float]] = {"male": (1.10, 0.054), "female": (0.99, 0.044)}

# Shape parameters of a heart of size 1: (mean, sd, low, high) of a clipped normal, in mm (lengths,
# multiplied by the heart's size), degrees, or unitless ratios.
PARAM_DISTRIBUTIONS: dict[str, tuple[float, float, float, float]] = {
    "lv_radius": (27.0, 0.8, 25.0, 29.0),        # LV cavity semi-axis across the long axis
    "lv_aspect": (1.0, 0.03, 0.94, 1.06),        # ratio of the two transverse cavity semi-axes
    "lv_half_length": (55.0, 2.5, 49.0, 61.0),   # equator-to-apex cavity semi-axis
    "lv_shape": (2.6, 0.2, 2.2, 3.0),            # superellipsoid exponent along the axis (2 = ellipsoid)
    "lv_wall_base": (6.6, 0.5, 5.6, 7.8),        # LV wall thickness at the base
    "lv_wall_apex": (4.2, 0.4, 3.4, 5.0),        # LV wall thickness at the apex (thinner)
    "base_height": (14.0, 1.5, 11.0, 17.0),      # basal plane height above the LV equator
    "base_tilt_deg": (10.0, 3.0, 3.0, 18.0),     # basal plane tilt from the short-axis plane
    "base_tilt_dir_deg": (0.0, 20.0, -40.0, 40.0),  # direction of the tilt around the long axis
    "rv_angle_deg": (0.0, 8.0, -15.0, 15.0),     # centre of the RV attachment around the LV
    "rv_overlap": (13.0, 1.0, 11.0, 15.0),       # how far the RV blob centre lies inside the LV epicardium
    "rv_width": (35.8, 1.2, 33.4, 38.2),         # RV blob radial semi-axis
    "rv_depth": (52.5, 1.8, 48.9, 56.1),         # RV blob circumferential semi-axis (wrap angle)
    "rv_length": (50.8, 1.6, 47.6, 54.0),        # RV blob long-axis semi-axis
    "rv_wall": (3.3, 0.5, 2.3, 4.5),             # RV free-wall thickness
    "perturbation": (0.9, 0.2, 0.5, 1.3),        # RMS amplitude of the random surface perturbations
}
_ANGLES_AND_RATIOS = ("lv_aspect", "lv_shape", "base_tilt_deg", "base_tilt_dir_deg", "rv_angle_deg")
# The RV grows a little faster than the LV with heart size (its men-to-women volume ratio is 1.40
# against the LV's 1.34 in UK Biobank): its semi-axes scale with size ** RV_SIZE_EXPONENT.
RV_SIZE_EXPONENT = 1.07
_RV_AXES = ("rv_width", "rv_depth", "rv_length")

# Pathological remodelling, applied to a heart drawn from the healthy population: parameter ->
# (low, high) of a uniform factor ("*") or of an absolute value in mm or a ratio ("=").
PATHOLOGIES: dict[str, dict[str, tuple[str, float, float]]] = {
    # dilated cardiomyopathy: a large, rounder LV cavity with a thin wall
    "dcm": {"lv_radius": ("*", 1.38, 1.44), "lv_half_length": ("*", 1.04, 1.10), "lv_shape": ("=", 2.0, 2.2),
            "lv_wall_base": ("=", 6.2, 6.8), "lv_wall_apex": ("=", 5.2, 5.8)},
    # hypertrophic cardiomyopathy: a thick LV wall around a normal or small cavity
    "hcm": {"lv_radius": ("*", 0.84, 0.90), "lv_wall_base": ("=", 17.0, 18.5), "lv_wall_apex": ("=", 13.0, 15.0)},
    # RV dilation: a large RV cavity beside a normal LV
    "rv-dilated": {"rv_width": ("*", 1.27, 1.32), "rv_depth": ("*", 1.21, 1.26), "rv_length": ("*", 1.12, 1.16)},
}

# Acceptance ranges (rejection sampling) checked on a coarse voxelisation before meshing: a safety
# net against implausible combinations, wide enough not to truncate the healthy size distribution.
ACCEPT = {"lv_volume_ml": (60.0, 420.0), "rv_volume_ml": (60.0, 480.0), "lv_length_mm": (65.0, 125.0)}

_MIN_LV_WALL = 3.0
_N_MODES = 10
_SMOOTH_CAP = 3.0
_SMOOTH_SEPTUM = 4.0
_CAP_DOME = 0.002


def size_factor(sex: str, quantile: float) -> float:
    """The size factor at `quantile` of the sex's log-normal size distribution."""
    from scipy.stats import norm

    median, log_sd = SIZE_DISTRIBUTIONS[sex]
    return float(median * math.exp(log_sd * norm.ppf(quantile)))


def sample_params(rng: np.random.Generator, kind: str = "healthy", sex: str | None = None,
                  size: float | None = None) -> dict[str, Any]:
    """Draw one heart's shape parameters (mm) and perturbation modes.

    `sex` and `size` are drawn when not given (the cohort stratifies them over each split);
    lengths are the size-1 parameters times `size`; a pathological `kind` then remodels the heart.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown heart kind {kind!r}; choose one of {', '.join(KINDS)}")
    sex = sex or SEXES[int(rng.integers(2))]
    if size is None:
        size = size_factor(sex, float(rng.uniform(0.001, 0.999)))
    p: dict[str, Any] = {"kind": kind, "sex": sex, "size": float(size)}
    for name, (mean, sd, lo, hi) in PARAM_DISTRIBUTIONS.items():
        value = float(np.clip(rng.normal(mean, sd), lo, hi))
        p[name] = value if name in _ANGLES_AND_RATIOS else value * size ** (RV_SIZE_EXPONENT if name in _RV_AXES else 1.0)
    for name, (op, lo, hi) in PATHOLOGIES.get(kind, {}).items():
        factor = float(rng.uniform(lo, hi))
        p[name] = p[name] * factor if op == "*" else factor
    p["rv_offset"] = p["lv_radius"] + p["lv_wall_base"] - p["rv_overlap"]
    modes = []
    for _ in range(4):  # lv_endo, lv_epi (extra), rv_blob, rv_epi (extra)
        d = rng.normal(size=(_N_MODES, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        wavelength = rng.uniform(50.0, 120.0, size=_N_MODES) * size
        k = d * (2 * math.pi / wavelength)[:, None]
        phase = rng.uniform(0, 2 * math.pi, size=_N_MODES)
        modes.append(np.concatenate([k, phase[:, None]], axis=1).tolist())
    p["modes"] = modes
    return p


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum (exact min where |a - b| >= k)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1 - h) + a * h - k * h * (1 - h)


def _smax(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    return -_smin(-a, -b, k)


def _superellipsoid(x, y, z, ax, c, az, power):
    """Approximate signed distance (mm) to {x²/ax² + z²/az² + |y/c|^power = 1} (Taubin, sqrt form)."""
    ay = np.abs(y)
    g = x * x / (ax * ax) + z * z / (az * az) + (ay / c) ** power
    gx = 2 * x / (ax * ax)
    gy = power * ay ** (power - 1) / c ** power
    gz = 2 * z / (az * az)
    grad = np.sqrt(gx * gx + gy * gy + gz * gz)
    sg = np.sqrt(g)
    return np.clip((sg - 1.0) * 2.0 * sg / np.maximum(grad, 1e-9), -200.0, 200.0)


def _perturbation(x, y, z, modes, amplitude):
    """Smooth random field with RMS `amplitude` mm: a sum of low-frequency cosine modes."""
    m = np.asarray(modes, dtype=np.float64)
    out = np.zeros_like(x)
    for kx, ky, kz, ph in m:
        out += np.cos(kx * x + ky * y + kz * z + ph)
    return out * (amplitude * math.sqrt(2.0 / len(m)))


def basal_plane(p: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(unit normal, point) of the tilted basal plane; the heart lies on its negative side."""
    t = math.radians(p["base_tilt_deg"])
    d = math.radians(p["base_tilt_dir_deg"] + 180.0 + p["rv_angle_deg"])
    normal = np.array([math.sin(t) * math.cos(d), math.cos(t), math.sin(t) * math.sin(d)])
    return normal, np.array([0.0, p["base_height"], 0.0])


def _rv_centre_y(p: dict[str, Any]) -> float:
    return p["base_height"] - 0.2 * p["rv_length"]


def implicit_fields(p: dict[str, Any], x, y, z) -> list[np.ndarray]:
    """The four implicit functions (lv_endo, lv_epi, rv_endo, rv_epi) at points x, y, z (mm)."""
    a, c, pw = p["lv_radius"], p["lv_half_length"], p["lv_shape"]
    az = a * p["lv_aspect"]
    amp = p["perturbation"]
    modes = p["modes"]
    shared = _perturbation(x, y, z, modes[0], amp)
    endo = _superellipsoid(x, y, z, a, c, az, pw) + shared
    epi = (_superellipsoid(x, y, z, a + p["lv_wall_base"], c + p["lv_wall_apex"], az + p["lv_wall_base"], pw)
           + shared + _perturbation(x, y, z, modes[1], 0.4 * amp))
    epi = np.minimum(epi, endo - _MIN_LV_WALL)  # keep the LV wall at least _MIN_LV_WALL mm thick
    n, q = basal_plane(p)
    plane = n[0] * (x - q[0]) + n[1] * (y - q[1]) + n[2] * (z - q[2])
    # dome the cap slightly (curvature radius 1 / (2 _CAP_DOME) mm): a flat cap would let the
    # decimation make long slivers and coplanar fold-overs
    plane = plane - _CAP_DOME * (x * x + z * z + y * y - (n[0] * x + n[1] * y + n[2] * z) ** 2)
    lv_endo = _smax(endo, plane, _SMOOTH_CAP)
    lv_epi = _smax(epi, plane, _SMOOTH_CAP)

    th = math.radians(p["rv_angle_deg"])
    # RV frame: u points from the LV axis towards the RV centre, v is circumferential.
    ux, uz = -math.cos(th), -math.sin(th)
    u = x * ux + z * uz - p["rv_offset"]
    v = -x * uz + z * ux
    yc = _rv_centre_y(p)
    blob = (_superellipsoid(u, y - yc, v, p["rv_width"], p["rv_length"], p["rv_depth"], 2.0)
            + 0.8 * _perturbation(x, y, z, modes[2], amp))
    blob_epi = np.minimum(blob - p["rv_wall"] + _perturbation(x, y, z, modes[3], 0.25 * amp), blob - 1.5)
    rv_endo = _smax(_smax(blob, plane, _SMOOTH_CAP), -lv_epi, _SMOOTH_SEPTUM)
    rv_epi = _smax(_smax(blob_epi, plane, _SMOOTH_CAP), -lv_epi, _SMOOTH_SEPTUM)
    return [lv_endo, lv_epi, rv_endo, rv_epi]


def _grid(p: dict[str, Any], spacing: float):
    pad = 6.0 + 4.0 * p["perturbation"]  # the perturbation field can reach about 4.5x its RMS
    r = max(p["lv_radius"] * 1.1 + p["lv_wall_base"],
            p["rv_offset"] + p["rv_width"] + p["rv_wall"],
            p["rv_depth"] + p["rv_wall"]) + pad
    y0 = min(-(p["lv_half_length"] + p["lv_wall_apex"]), _rv_centre_y(p) - p["rv_length"] - p["rv_wall"]) - pad
    y1 = p["base_height"] + math.tan(math.radians(p["base_tilt_deg"])) * r + pad
    xs = np.arange(-r, r + spacing, spacing)
    ys = np.arange(y0, y1 + spacing, spacing)
    return xs, ys, xs.copy()


def _fields_on_grid(p, spacing):
    xs, ys, zs = _grid(p, spacing)
    x, y, z = np.meshgrid(xs, ys, zs, indexing="ij")
    return (xs, ys, zs), implicit_fields(p, x, y, z)


def coarse_measures(p: dict[str, Any], spacing: float = 2.0) -> dict[str, float]:
    """Voxel estimates of cavity and LV myocardial volumes (mL) and LV length (mm)."""
    (xs, ys, zs), f = _fields_on_grid(p, spacing)
    vox = spacing ** 3 / 1000.0
    inside_epi = np.nonzero((f[1] < 0).any(axis=(0, 2)))[0]
    return {
        "lv_volume_ml": float((f[0] < 0).sum() * vox),
        "rv_volume_ml": float((f[2] < 0).sum() * vox),
        "lv_myocardium_ml": float(((f[1] < 0) & (f[0] >= 0)).sum() * vox),
        "lv_length_mm": float(ys[inside_epi[-1]] - ys[inside_epi[0]]) if len(inside_epi) else 0.0,
    }


def sample_accepted_params(rng: np.random.Generator, kind: str = "healthy", sex: str | None = None,
                           size: float | None = None, max_tries: int = 200) -> dict[str, Any]:
    """Draw parameters (see `sample_params`) until the coarse measures fall in the ranges `ACCEPT`."""
    for attempt in range(max_tries):
        p = sample_params(rng, kind, sex, size)
        m = coarse_measures(p)
        if all(lo <= m[k] <= hi for k, (lo, hi) in ACCEPT.items()):
            p["attempts"] = attempt + 1
            return p
    raise RuntimeError(f"no {kind} heart within the anatomical ranges {ACCEPT} after {max_tries} draws; "
                       "the parameter distributions in PARAM_DISTRIBUTIONS are inconsistent with them")


def _marching_cubes(field, axes, spacing):
    import trimesh
    from skimage.measure import marching_cubes

    for k, ax in enumerate((field[0], field[-1], field[:, 0], field[:, -1], field[:, :, 0], field[:, :, -1])):
        if (ax <= 0).any():
            raise RuntimeError(f"surface touches the grid boundary (face {k}); enlarge the grid in _grid()")
    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(spacing,) * 3,
                                        gradient_direction="ascent", allow_degenerate=False)
    verts += np.array([axes[0][0], axes[1][0], axes[2][0]])
    mesh = trimesh.Trimesh(verts, faces, process=True, validate=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def two_sided_error(v1, f1, v2, f2) -> float:
    """Max distance (mm) from the vertices and face centres of each mesh to the other mesh."""
    import open3d as o3d

    def one(va, fa, vb, fb):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(vb.astype(np.float32)), o3d.core.Tensor(fb.astype(np.uint32)))
        q = np.concatenate([va, va[fa].mean(axis=1)]).astype(np.float32)
        return float(scene.compute_distance(o3d.core.Tensor(q)).numpy().max())

    return max(one(v1, f1, v2, f2), one(v2, f2, v1, f1))


def simplify(mesh, max_error: float = MAX_SIMPLIFY_ERROR_MM):
    """Quadric decimation to the coarsest mesh that passes every check, and its error.

    A candidate must be closed and consistently wound, free of self-intersections and of
    fold-overs, and within `max_error` mm of the marching-cubes mesh (two-sided); otherwise a
    finer decimation is tried. Returns (vertices, faces, error_mm).
    """
    import open3d as o3d
    import trimesh

    src = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                    o3d.utility.Vector3iVector(mesh.faces))
    v0, f0 = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    for quadric in (0.1 * max_error ** 2, 0.02 * max_error ** 2, 0.004 * max_error ** 2, 0.0008 * max_error ** 2):
        out = src.simplify_quadric_decimation(target_number_of_triangles=len(f0) // 20, maximum_error=quadric)
        out.remove_degenerate_triangles()
        out.remove_unreferenced_vertices()
        tm = trimesh.Trimesh(np.asarray(out.vertices), np.asarray(out.triangles), process=True, validate=True)
        v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
        if not meshcheck.is_watertight(f) or tm.volume <= 0 or meshcheck.degenerate_faces(v, f, 1e-6).any():
            continue
        if meshcheck.flipped_faces(v, f, v0, f0).any() or len(meshcheck.self_intersections(v, f)):
            continue
        err = two_sided_error(v0, f0, v, f)
        if err < max_error:
            return v, f, err
    raise RuntimeError("quadric decimation found no valid simplification; the marching-cubes mesh is "
                       "kept out of the cohort rather than used unchecked")


def generate_heart(p: dict[str, Any], spacing: float = GRID_MM) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
    """Mesh one heart from its parameters: (vertices[4], faces[4], mesh info)."""
    axes, fields = _fields_on_grid(p, spacing)
    verts, faces, info = [], [], {"grid_mm": spacing, "simplify_error_mm": [], "mc_faces": []}
    for f in fields:
        mc = _marching_cubes(f, axes, spacing)
        if not mc.is_watertight:
            raise RuntimeError("marching cubes gave a non-watertight surface; the implicit field is "
                               "not closed inside the grid")
        v, fa, err = simplify(mc)
        verts.append(v)
        faces.append(fa)
        info["simplify_error_mm"].append(err)
        info["mc_faces"].append(int(len(mc.faces)))
    return verts, faces, info
