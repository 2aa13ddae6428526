"""Clinical volumes (LV cavity, RV cavity, LV myocardium, mL) per shape draw, against the truth.

Math: `cube_fraction` (the part of a cube below a plane, closed form), `grid_volume` (the volume
of {f < 0} from an SDF sampled on a regular grid: whole voxels away from the zero level set, the
plane cut of each voxel it crosses, from the value and central-difference gradient at the voxel's
centre, so a planar surface is exact and a curved one second order in the spacing; only the
largest interior region counts, as in the atlas's meshes), `volume_with_bound` (that volume and
its discretisation bound |V_h - V_2h|, the same grid read at every second node) and
`volume_scores` (posterior mean, std, central 90 % interval, error, coverage, sample CRPS, width).
The registered metric `volumes` evaluates a reconstruction's joint shape draws
(`Reconstruction.field_draws`) on a grid around the true heart; a reconstruction without draws is
a point estimate (its predictive mean) and reports the error only. Definitions: docs/metrics.md.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import SURFACES, ObservationError, Reconstruction
from shapeuq.metrics.calibration import crps_samples

LV_ENDO, LV_EPI, RV_ENDO = (SURFACES.index(s) for s in ("lv_endo", "lv_epi", "rv_endo"))
#: quantity -> (surface whose inside is added, surface whose inside is subtracted or None)
QUANTITIES = {"lv_cavity": (LV_ENDO, None), "rv_cavity": (RV_ENDO, None), "lv_myo": (LV_EPI, LV_ENDO)}
INTERVAL = 0.9
_MIN_COMPONENT = 1e-4  # a plane-normal component below this is treated as this (the closed form divides by it)


class OpenLevelSet(ValueError):
    """The interior reaches the grid's boundary: its volume is not enclosed by the grid."""


def cube_fraction(normal: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Fraction of the unit cube [-1/2, 1/2]^3 where normal . u <= offset, per row (M,).

    Reflecting the cube makes the normal's components a, b, c >= 0; on [0, 1]^3 the half-space is
    n . y <= t with t = offset + (a + b + c)/2, whose volume is the inclusion-exclusion sum
    (1 / 6abc) sum over the corners v of (-1)^{|v|} max(0, t - n . v)^3.
    """
    n = np.abs(np.asarray(normal, dtype=np.float64))
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    n = np.maximum(n, _MIN_COMPONENT)
    t = np.asarray(offset, dtype=np.float64) + 0.5 * n.sum(axis=1)
    total = np.zeros(len(t))
    for corner in np.ndindex(2, 2, 2):
        v = np.asarray(corner, dtype=np.float64)
        total += (-1.0) ** v.sum() * np.maximum(0.0, t - n @ v) ** 3
    return np.clip(total / (6.0 * n.prod(axis=1)), 0.0, 1.0)


def _largest_interior(values: np.ndarray) -> np.ndarray:
    """Mask of the largest interior region of f < 0 (the atlas's `largest_interior` rule, so
    volumes match the meshes); OpenLevelSet if it reaches the boundary of the grid."""
    labels, n = ndimage.label(values < 0)
    if n == 0:
        return np.zeros(values.shape, dtype=bool)
    inside = labels == int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
    if any(face.any() for face in (inside[0], inside[-1], inside[:, 0], inside[:, -1], inside[:, :, 0],
                                   inside[:, :, -1])):
        raise OpenLevelSet("the interior reaches the boundary of the volume grid; enlarge margin_mm")
    return inside


def grid_volume(values: np.ndarray, spacing: float) -> float:
    """Volume (mm^3) of {f < 0} from f on a regular grid (n0, n1, n2) of `spacing` mm.

    Each node stands for the cube of side h centred on it. A cube the zero level set may cross
    (|f| <= sqrt(3)/2 h |grad f|) contributes the part below the plane f + grad f . (x - centre),
    gradient by central differences; the others count whole (inside) or not at all.
    """
    f = np.asarray(values, dtype=np.float64)
    h = float(spacing)
    inside = _largest_interior(f)
    frac = inside.astype(np.float64)
    # the cubes the level set may cross lie within two nodes of the largest interior's boundary
    # (a crossed cube's centre is within sqrt(3)/2 h of the surface); other regions count as outside
    cube = np.ones((3, 3, 3), dtype=bool)
    band = ndimage.binary_dilation(inside, cube, iterations=2) & ~ndimage.binary_erosion(inside, cube, iterations=2)
    idx = np.nonzero(band)
    grad = np.stack([_central_difference(f, idx, axis) / h for axis in range(3)], axis=-1)
    gnorm = np.linalg.norm(grad, axis=-1)
    fb = f[idx]
    near = (np.abs(fb) <= 0.5 * np.sqrt(3.0) * h * gnorm) & (gnorm > 0)
    sel = tuple(i[near] for i in idx)
    frac[sel] = cube_fraction(grad[near], -fb[near] / (h * gnorm[near]))
    return float(frac.sum() * h ** 3)


def _central_difference(f: np.ndarray, idx: tuple[np.ndarray, ...], axis: int) -> np.ndarray:
    """(f[i+1] - f[i-1]) / 2 along `axis` at the nodes idx, one-sided at the grid's faces (node units)."""
    n = f.shape[axis]
    up, down = list(idx), list(idx)
    up[axis] = np.minimum(idx[axis] + 1, n - 1)
    down[axis] = np.maximum(idx[axis] - 1, 0)
    return (f[tuple(up)] - f[tuple(down)]) / (up[axis] - down[axis])


def volume_with_bound(values: np.ndarray, spacing: float) -> tuple[float, float]:
    """(V_h, |V_h - V_2h|) in mm^3: the volume and its discretisation bound from every second node.

    The estimator is second order, so the error of V_h is about |V_h - V_2h| / 3; the bound keeps
    the factor 3 as a margin (tests/metrics/test_volumes.py checks it on ellipsoids and shells).
    """
    fine = grid_volume(values, spacing)
    coarse = grid_volume(np.asarray(values)[::2, ::2, ::2], 2.0 * spacing)
    return fine, abs(fine - coarse)


def volume_scores(draws: np.ndarray, truth: float, q: float = INTERVAL) -> dict[str, float]:
    """Summary of volume draws (S,) against the true volume: mean, std (ddof 1), central q-interval
    (numpy quantiles, linear), signed error of the mean, coverage (closed interval, 0/1), the
    unbiased sample CRPS and the interval width. One draw (a point estimate): mean and error only."""
    x = np.asarray(draws, dtype=np.float64).reshape(-1)
    if len(x) == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"volume draws must be a non-empty finite array, got {x!r}")
    out = {"mean": float(x.mean()), "err": float(x.mean() - truth), "abs_err": float(abs(x.mean() - truth))}
    if len(x) < 2:
        return out
    lo, hi = np.quantile(x, [0.5 - q / 2, 0.5 + q / 2])
    out.update(std=float(x.std(ddof=1)), lo90=float(lo), hi90=float(hi), width90=float(hi - lo),
               cover90=float(lo <= truth <= hi), crps=float(crps_samples(x[:, None], np.array([truth]))[0]))
    return out


def volume_grid(shape, margin_mm: float, spacing_mm: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Grid nodes (P, 3) over the true heart's LV epicardium and RV endocardium plus a margin."""
    v = np.concatenate([shape.vertices[LV_EPI], shape.vertices[RV_ENDO], shape.vertices[LV_ENDO]])
    lo, hi = v.min(axis=0) - margin_mm, v.max(axis=0) + margin_mm
    n = np.ceil((hi - lo) / spacing_mm).astype(int) + 1
    axes = [lo[d] + spacing_mm * np.arange(n[d]) for d in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), tuple(int(k) for k in n)


def true_volumes(shape) -> dict[str, float]:
    """Exact volumes (mL) of the truth's closed meshes (divergence theorem, `Shape.volume`)."""
    out = {}
    for name, (plus, minus) in QUANTITIES.items():
        out[name] = shape.volume(plus) - (shape.volume(minus) if minus is not None else 0.0)
    return out


def shape_draws(reconstruction: Reconstruction, points: np.ndarray, surfaces: tuple[int, ...],
                n_draws: int) -> np.ndarray:
    """SDF of each shape draw at the points, (S, P, len(surfaces)); a reconstruction without joint
    draws gives its predictive mean as the one draw of a point estimate."""
    draws = reconstruction.field_draws(points, surfaces, n_draws)
    if draws is None:
        draws = np.stack([reconstruction.predictive(points, s).mean for s in surfaces], axis=-1)[None]
    draws = np.asarray(draws, dtype=np.float64)
    if draws.ndim != 3 or draws.shape[1:] != (len(points), len(surfaces)) or not np.all(np.isfinite(draws)):
        raise ValueError(f"{type(reconstruction).__name__}: shape draws must be finite with shape (S, "
                         f"{len(points)}, {len(surfaces)}), got {draws.shape}; check its field_draws or predictive")
    return draws


def _columns() -> list[MetricSpec]:
    label = {"lv_cavity": "LV cavity", "rv_cavity": "RV cavity", "lv_myo": "LV myocardial"}
    cols = []
    for q, text in label.items():
        v = f"{text} volume"
        cols += [
            MetricSpec(f"vol_{q}_ml", "mL", "info", f"{v}: posterior mean over the shape draws (point: its volume)"),
            MetricSpec(f"vol_{q}_true_ml", "mL", "info", f"{v} of the ground truth (its closed meshes)"),
            MetricSpec(f"vol_{q}_err_ml", "mL", "target:0", f"{v}: mean minus truth"),
            MetricSpec(f"vol_{q}_abs_err_ml", "mL", "lower", f"{v}: |mean minus truth|"),
            MetricSpec(f"vol_{q}_std_ml", "mL", "info", f"{v}: std over the draws (ddof 1)"),
            MetricSpec(f"vol_{q}_lo90_ml", "mL", "info", f"{v}: 5 % quantile of the draws"),
            MetricSpec(f"vol_{q}_hi90_ml", "mL", "info", f"{v}: 95 % quantile of the draws"),
            MetricSpec(f"vol_{q}_cover90", "", "target:0.9", f"{v}: 1 if the central 90 % interval holds the truth"),
            MetricSpec(f"vol_{q}_crps_ml", "mL", "lower", f"{v}: sample CRPS (unbiased) against the truth"),
            MetricSpec(f"vol_{q}_width90_ml", "mL", "lower", f"{v}: width of the central 90 % interval"),
            MetricSpec(f"vol_{q}_grid_err_ml", "mL", "info", f"{v}: discretisation bound, max over the draws"),
        ]
    cols.append(MetricSpec("vol_draws", "", "info", "number of shape draws the volumes use (1: point estimate)"))
    return cols


@metric("volumes", columns=_columns())
def volumes(shape, observation, reconstruction, *, n_draws: int = 16, spacing_mm: float = 4.0,
            margin_mm: float = 12.0) -> dict:
    """LV cavity, RV cavity and LV myocardial volume (mL) of each shape draw, against the truth.

    Each draw's own volume (never the mean shape's), from at most `n_draws` draws on a grid of
    `spacing_mm` over the true heart's box plus `margin_mm`. A quantity whose surfaces are not all
    covered is missing; a draw whose interior reaches the grid's boundary leaves its quantity
    missing (the reason goes to `vol_<q>_open_draws`). Arrays `vol_<q>_draws` (mL) keep the draws.
    """
    del observation
    if n_draws < 1 or not spacing_mm > 0 or not margin_mm > 0:
        raise ValueError(f"volumes: need n_draws >= 1, spacing_mm > 0 and margin_mm > 0, got {n_draws}, "
                         f"{spacing_mm}, {margin_mm}")
    wanted = tuple(s for s in (LV_ENDO, LV_EPI, RV_ENDO) if s in reconstruction.covers)
    doable = {q: s for q, s in QUANTITIES.items() if all(x is None or x in wanted for x in s)}
    if not doable:
        raise ObservationError("volumes need the LV endocardium or the RV endocardium; neither is covered")
    points, dims = volume_grid(shape, margin_mm, spacing_mm)
    fields = shape_draws(reconstruction, points, wanted, n_draws)  # (S, P, C)
    per_surface: dict[int, list[tuple[float, float] | None]] = {}
    for c, s in enumerate(wanted):
        per_surface[s] = []
        for d in range(len(fields)):
            try:
                per_surface[s].append(volume_with_bound(fields[d, :, c].reshape(dims), spacing_mm))
            except OpenLevelSet:
                per_surface[s].append(None)
    truth = true_volumes(shape)
    out: dict = {"vol_draws": float(len(fields))}
    for q, (plus, minus) in doable.items():
        parts = [per_surface[plus]] + ([per_surface[minus]] if minus is not None else [])
        if any(p is None for part in parts for p in part):
            out[f"vol_{q}_open_draws"] = np.array([sum(p is None for p in part) for part in parts], dtype=np.int64)
            continue
        vol = np.array([sum((1 if i == 0 else -1) * part[d][0] for i, part in enumerate(parts))
                        for d in range(len(fields))]) / 1000.0
        bound = max(sum(part[d][1] for part in parts) for d in range(len(fields))) / 1000.0
        scores = volume_scores(vol, truth[q])
        out.update({f"vol_{q}_{k}_ml" if k not in ("cover90",) else f"vol_{q}_{k}": v for k, v in scores.items()})
        out[f"vol_{q}_ml"] = out.pop(f"vol_{q}_mean_ml")
        out[f"vol_{q}_true_ml"] = truth[q]
        out[f"vol_{q}_grid_err_ml"] = bound
        out[f"vol_{q}_draws"] = vol.astype(np.float32)
    return out
