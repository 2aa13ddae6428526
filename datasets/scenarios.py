"""Observation scenarios: how sparse, noisy point clouds are drawn from a heart.

Each scenario is `fn(shape, rng, **params) -> Observation`, registered with `@scenario(name)`;
its keyword defaults are its parameters. Points are area-uniform on the chosen surfaces, with
noise along the true outward normal, y = x + n(x) N(0, sigma^2) (the paper's eq. 4); the target
signed distance is 0 (the paper's s_k) and `true_points` holds the noise-free positions.

Normals: "none"; "oracle" = the true normals at the noise-free points, each rotated by an
angle ~ |N(0, normal_noise_deg^2)| about a random tangent axis; "estimated" = PCA normals of each
surface's observed points (`datasets.normals`).
`Observation.normal_error_deg` is the mean angle between the given and the true normals.

`@constraints(name=Rule(...))` declares each parameter's allowed values (`core.params`) on the
function, so that a suite is checked when it loads, before any shape is built.
"""

from __future__ import annotations

import numpy as np

from shapeuq.core.params import Rule, constraints
from shapeuq.core.registry import scenario
from shapeuq.core.types import NORMALS_SOURCES, SURFACES, Observation, surface_index
from shapeuq.datasets.normals import angular_error_deg, estimate_normals, perturb_normals
from shapeuq.datasets.shape import Shape



_NOISE = {"sigma": Rule(minimum=0.0), "normals": Rule(choices=NORMALS_SOURCES), "normal_noise_deg": Rule(minimum=0.0)}
_SURFACES = Rule(choices=(*range(len(SURFACES)), *SURFACES))


def allocate(n: int, weights: np.ndarray) -> np.ndarray:
    """Split n into integer counts proportional to weights (largest remainder; deterministic)."""
    w = np.asarray(weights, dtype=np.float64)
    raw = n * w / w.sum()
    counts = np.floor(raw).astype(int)
    counts[np.argsort(-(raw - counts), kind="stable")[: n - counts.sum()]] += 1
    return counts


def make_observation(shape: Shape, rng: np.random.Generator, true_points: np.ndarray, labels: np.ndarray,
                     true_normals: np.ndarray, sigma: float, normals: str, normal_noise_deg: float,
                     name: str, params: dict) -> Observation:
    """Add normal noise (eq. 4) and the requested normals to noise-free surface points."""
    if normals not in NORMALS_SOURCES:
        raise ValueError(f"normals must be one of {', '.join(NORMALS_SOURCES)}, got {normals!r}")
    if sigma < 0 or normal_noise_deg < 0:
        raise ValueError("sigma and normal_noise_deg must be non-negative")
    pts = true_points + true_normals * rng.normal(scale=sigma, size=(len(true_points), 1)) if sigma > 0 \
        else true_points.copy()
    given, err = None, None
    if normals == "oracle":
        given = perturb_normals(true_normals, normal_noise_deg, rng)
    elif normals == "estimated":
        given = np.zeros_like(pts)
        for s in np.unique(labels):
            on = labels == s
            given[on] = estimate_normals(pts[on])
    if given is not None:
        err = float(angular_error_deg(given, true_normals).mean())
    return Observation(points=pts, surface=labels, sdf=np.zeros(len(pts)), shape_id=shape.id, scenario=name,
                       params=dict(params), normals=given, normals_source=normals, normal_error_deg=err,
                       true_points=true_points)


def _sample(shape: Shape, rng: np.random.Generator, counts: dict[int, int]) -> tuple[np.ndarray, ...]:
    pts, nrm, lab = [], [], []
    for s, c in counts.items():
        if c > 0:
            p, n = shape.sample_surface(c, s, rng)
            pts.append(p)
            nrm.append(n)
            lab.append(np.full(c, s))
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(lab)


def _sample_by_area(shape: Shape, rng: np.random.Generator, n: int,
                    surfaces: list) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """n area-uniform points split over the named surfaces in proportion to their area:
    (surface indices, points, true normals, labels)."""
    idx = sorted({surface_index(s) for s in surfaces})
    if not idx:
        raise ValueError(f"surfaces must name at least one of {', '.join(SURFACES)}")
    counts = allocate(int(n), np.array([shape.area(s) for s in idx]))
    return (idx, *_sample(shape, rng, dict(zip(idx, counts.tolist()))))


@scenario("surface_points")
@constraints(n=Rule(minimum=1), surfaces=_SURFACES, **_NOISE)
def surface_points(shape: Shape, rng: np.random.Generator, n: int = 200, surfaces: list = [0, 1, 2, 3],  # noqa: B006
                   sigma: float = 0.0, normals: str = "none", normal_noise_deg: float = 0.0) -> Observation:
    """n area-uniform points on the chosen surfaces, split over them in proportion to their area."""
    if n < 1:
        raise ValueError(f"surface_points needs n >= 1, got {n}")
    idx, pts, nrm, lab = _sample_by_area(shape, rng, n, surfaces)
    params = dict(n=int(n), surfaces=idx, sigma=sigma, normals=normals, normal_noise_deg=normal_noise_deg)
    return make_observation(shape, rng, pts, lab, nrm, sigma, normals, normal_noise_deg, "surface_points", params)


@scenario("lv_only")
@constraints(n=Rule(minimum=1), **_NOISE)
def lv_only(shape: Shape, rng: np.random.Generator, n: int = 200, sigma: float = 0.0, normals: str = "none",
            normal_noise_deg: float = 0.0) -> Observation:
    """n points on the LV endo- and epicardium only (area-proportional), for cross-chamber inference."""
    obs = surface_points(shape, rng, n=n, surfaces=[0, 1], sigma=sigma, normals=normals,
                         normal_noise_deg=normal_noise_deg)
    obs.scenario = "lv_only"
    obs.params.pop("surfaces")
    return obs


def sparsity_cutoff(shape: Shape, level: int) -> float:
    """Upper y bound (mm) of sparsity level l: the lower l/5 of the LV surfaces' y-range."""
    y = np.concatenate([shape.vertices[0][:, 1], shape.vertices[1][:, 1]])
    return float(y.min() + (y.max() - y.min()) * level / 5.0)


@scenario("sparsity")
@constraints(level=Rule(minimum=1, maximum=5), **_NOISE)
def sparsity(shape: Shape, rng: np.random.Generator, level: int = 1, sigma: float = 0.0, normals: str = "none",
             normal_noise_deg: float = 0.0) -> Observation:
    """The paper's partial-data scenario: 20 * level points on the LV endo- and epicardium
    (area-uniform over both) whose noise-free y lies in the lower level/5 of the LV y-range."""
    level = int(level)
    if not 1 <= level <= 5:
        raise ValueError(f"sparsity level must be 1..5, got {level}")
    want = 20 * level
    cut = sparsity_cutoff(shape, level)
    areas = np.array([shape.area(0), shape.area(1)])
    pts, nrm, lab = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=int))
    pool = 4 * want * 5 // level + 64
    while len(pts) < want:
        c = rng.multinomial(pool, areas / areas.sum())
        p, n, lb = _sample(shape, rng, {0: int(c[0]), 1: int(c[1])})
        keep = p[:, 1] <= cut
        pts, nrm, lab = (np.concatenate([pts, p[keep]]), np.concatenate([nrm, n[keep]]),
                         np.concatenate([lab, lb[keep]]))
    order = rng.permutation(len(pts))[:want]
    params = dict(level=level, sigma=sigma, normals=normals, normal_noise_deg=normal_noise_deg, y_max=cut)
    return make_observation(shape, rng, pts[order], lab[order], nrm[order], sigma, normals, normal_noise_deg,
                            "sparsity", params)


@scenario("implicit_points")
@constraints(n=Rule(minimum=1), surfaces=_SURFACES, sigma=Rule(minimum=0.0))
def implicit_points(shape: Shape, rng: np.random.Generator, n: int = 100, surfaces: list = [0, 1, 2, 3],  # noqa: B006
                    sigma: float = 1.0) -> Observation:
    """n area-uniform points on the chosen surfaces whose targets carry the noise instead of the
    positions: s_k = SDF_true(x_k)_{j_k} + N(0, sigma^2), the paper's likelihood (eq. 7) taken
    literally. On a heart's meshes SDF_true(x_k) = 0; on an atlas's own shape (dataset `atlas-*`)
    it is S(x_k, z*), so that the observations come from the model the samplers assume."""
    if n < 1:
        raise ValueError(f"implicit_points needs n >= 1, got {n}")
    if sigma < 0:
        raise ValueError(f"sigma must be non-negative, got {sigma}")
    idx, pts, _, lab = _sample_by_area(shape, rng, n, surfaces)
    sdf = np.empty(len(pts))
    for s in idx:
        on = lab == s
        sdf[on] = shape.sdf(pts[on], s)
    sdf = sdf + rng.normal(scale=sigma, size=len(pts)) if sigma > 0 else sdf
    return Observation(points=pts, surface=lab, sdf=sdf, shape_id=shape.id, scenario="implicit_points",
                       params=dict(n=int(n), surfaces=idx, sigma=float(sigma)), true_points=pts.copy())


# The slice scenario (`cmr_slices`) and the real dataset (`real`) live in their own modules; importing
# them here registers them wherever the built-in scenarios are discovered.
from shapeuq.datasets import real, slices  # noqa: E402,F401
