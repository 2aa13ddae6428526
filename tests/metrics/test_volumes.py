"""Volumes from SDF grids against closed forms, and the `volumes` metric's statistics."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from shapeuq.core.types import ObservationError, Predictive, Reconstruction
from shapeuq.datasets.shape import Shape
from shapeuq.metrics.calibration import crps_gaussian
from shapeuq.metrics.volumes import (LV_ENDO, cube_fraction, grid_volume, volume_scores, volume_with_bound,
                                     volumes)
from shapeuq.methods.references import ReferenceReconstruction


def _grid(half: float, h: float) -> np.ndarray:
    ax = np.arange(-half, half + h / 2, h)
    return np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1)


def test_cube_fraction_is_the_exact_part_of_the_cube_below_a_plane():
    # axis-aligned planes: the fraction is offset + 1/2; the diagonal plane through the centre: 1/2
    assert np.allclose(cube_fraction(np.array([[0, 0, 1.0]] * 3), np.array([-0.5, 0.1, 0.5])), [0, 0.6, 1], atol=1e-3)
    assert cube_fraction(np.array([[1.0, 1, 1]]), np.array([0.0]))[0] == pytest.approx(0.5, abs=1e-12)
    # the corner tetrahedron of the diagonal plane: x + y + z <= t on [0,1]^3 has volume t^3 / 6
    t = 0.7
    got = cube_fraction(np.array([[1.0, 1, 1]]) / np.sqrt(3), np.array([(t - 1.5) / np.sqrt(3)]))[0]
    assert got == pytest.approx(t ** 3 / 6, rel=1e-9)
    # random planes against Monte Carlo (400k points: standard error < 8e-4)
    rng = np.random.default_rng(0)
    n, d = rng.normal(size=(6, 3)), rng.uniform(-0.6, 0.6, 6)
    u = rng.uniform(-0.5, 0.5, (400_000, 3))
    mc = [np.mean(u @ (ni / np.linalg.norm(ni)) <= di) for ni, di in zip(n, d)]
    assert np.allclose(cube_fraction(n, d), mc, atol=3e-3)


@pytest.mark.parametrize("h", [1.5, 2.5, 4.0])
def test_ellipsoid_volume_from_its_grid_is_within_the_bound(h):
    a = np.array([25.0, 30.0, 45.0])
    x = _grid(60.0, h)
    f = a.min() * (np.linalg.norm(x / a, axis=-1) - 1.0)  # zero set: the ellipsoid; |grad f| ~ 1
    vol, bound = volume_with_bound(f, h)
    exact = 4.0 / 3.0 * np.pi * a.prod()
    assert abs(vol - exact) <= bound
    assert bound < 0.02 * exact * (h / 2.5) ** 2  # second order: under 2 % of 141 mL at 2.5 mm


def test_spherical_shell_volume_from_exact_sdfs_and_second_order_convergence():
    exact = 4.0 / 3.0 * np.pi * (40.0 ** 3 - 32.0 ** 3)
    errors = []
    for h in (2.0, 4.0):
        r = np.linalg.norm(_grid(50.0, h), axis=-1)
        (vo, bo), (vi, bi) = volume_with_bound(r - 40.0, h), volume_with_bound(r - 32.0, h)
        assert abs((vo - vi) - exact) <= bo + bi
        errors.append(abs((vo - vi) - exact))
    assert errors[1] > 2.5 * errors[0]  # halving h divides the error by about 4


def test_only_the_largest_interior_counts_and_an_open_interior_is_refused():
    x = _grid(40.0, 2.0)
    big = np.linalg.norm(x - [-10, 0, 0], axis=-1) - 15.0
    small = np.linalg.norm(x - [22, 0, 0], axis=-1) - 5.0
    both = np.minimum(big, small)
    assert grid_volume(both, 2.0) == pytest.approx(grid_volume(big, 2.0), rel=1e-9)
    with pytest.raises(ValueError, match="boundary"):
        grid_volume(x[..., 0] - 10.0, 2.0)  # a half-space reaches the box


def test_volume_scores_gaussian_draws_match_the_closed_form_crps():
    rng = np.random.default_rng(1)
    mu, sd, truth = 140.0, 6.0, 131.0
    draws = mu + sd * rng.standard_normal(40_000)
    got = volume_scores(draws, truth)
    assert got["crps"] == pytest.approx(crps_gaussian(np.array([mu]), np.array([sd]), np.array([truth]))[0], rel=0.02)
    assert got["std"] == pytest.approx(sd, rel=0.02)
    assert got["width90"] == pytest.approx(2 * 1.6449 * sd, rel=0.03)
    assert got["cover90"] == 1.0 and got["err"] == pytest.approx(mu - truth, abs=0.2)
    point = volume_scores(np.array([150.0]), truth)
    assert set(point) == {"mean", "err", "abs_err"} and point["err"] == 19.0


def _sphere_shape(r_endo=20.0, r_epi=27.0, r_rv=18.0) -> Shape:
    def ico(r, c=(0.0, 0.0, 0.0)):
        m = trimesh.creation.icosphere(subdivisions=4, radius=r)
        return np.asarray(m.vertices) + np.asarray(c), np.asarray(m.faces)

    meshes = [ico(r_endo), ico(r_epi), ico(r_rv, (50.0, 0, 0)), ico(r_rv + 3, (50.0, 0, 0))]
    return Shape("balls", [v for v, _ in meshes], [f for _, f in meshes])


class BallDraws(Reconstruction):
    """Shape draws: concentric balls of given radii (each surface scaled by the draw's factor)."""

    def __init__(self, factors):
        super().__init__(covers=(0, 1, 2, 3))
        self.factors = np.asarray(factors, dtype=np.float64)
        self.spec = {0: ((0, 0, 0), 20.0), 1: ((0, 0, 0), 27.0), 2: ((50.0, 0, 0), 18.0), 3: ((50.0, 0, 0), 21.0)}

    def field_draws(self, points, surfaces, n):
        out = [[np.linalg.norm(points - self.spec[s][0], axis=1) - k * self.spec[s][1] for s in surfaces]
               for k in self.factors[:n]]
        return np.transpose(np.array(out), (0, 2, 1))

    def _predictive(self, points, surface):
        return Predictive(samples=self.field_draws(points, (surface,), len(self.factors))[..., 0])

    def _mesh(self, surface, resolution):
        raise NotImplementedError


def test_volumes_metric_gives_each_draws_own_volume_and_its_statistics():
    shape = _sphere_shape()
    factors = np.linspace(0.95, 1.06, 12)
    out = volumes(shape, None, BallDraws(factors), n_draws=12, spacing_mm=1.5)
    ball = lambda r: 4 / 3 * np.pi * r ** 3 / 1000  # noqa: E731
    exact = {"lv_cavity": ball(20 * factors), "rv_cavity": ball(18 * factors),
             "lv_myo": ball(27 * factors) - ball(20 * factors)}
    for q, draws in exact.items():
        got = out[f"vol_{q}_draws"].astype(np.float64)
        assert np.all(np.abs(got - draws) <= out[f"vol_{q}_grid_err_ml"] + 1e-4)
        assert out[f"vol_{q}_true_ml"] == pytest.approx(shape.volume(0) if q == "lv_cavity" else
                                                        shape.volume(2) if q == "rv_cavity" else
                                                        shape.volume(1) - shape.volume(0), rel=1e-12)
        ref = volume_scores(got, out[f"vol_{q}_true_ml"])
        assert out[f"vol_{q}_ml"] == pytest.approx(ref["mean"]) and out[f"vol_{q}_crps_ml"] == pytest.approx(ref["crps"])
        assert out[f"vol_{q}_cover90"] == 1.0  # the factors bracket 1, the truth's meshes are inscribed balls
    # the mean of the draws' volumes, not the volume of the mean radius
    assert out["vol_lv_cavity_ml"] > ball(20 * factors.mean()) + 0.05
    assert out["vol_draws"] == 12.0


def test_a_point_estimate_reports_the_error_only_and_uncovered_quantities_are_missing(sphere_rec):
    shape = _sphere_shape()
    out = volumes(shape, None, sphere_rec(21.0, covers=(0,), std=1.0), spacing_mm=2.0)
    assert out["vol_draws"] == 1.0
    assert out["vol_lv_cavity_err_ml"] == pytest.approx(4 / 3 * np.pi * 21 ** 3 / 1000 - shape.volume(0), abs=0.3)
    assert "vol_lv_cavity_cover90" not in out and "vol_lv_cavity_std_ml" not in out
    assert not any(k.startswith(("vol_rv", "vol_lv_myo")) for k in out)
    with pytest.raises(ObservationError):
        volumes(shape, None, sphere_rec(21.0, covers=(3,)))


def test_a_draw_open_in_the_grid_leaves_its_quantity_missing():
    shape = _sphere_shape()
    out = volumes(shape, None, BallDraws([1.0, 3.0]), spacing_mm=3.0)  # the second LV ball leaves the box
    assert "vol_lv_cavity_ml" not in out and out["vol_lv_cavity_open_draws"].tolist() == [1]
    assert "vol_rv_cavity_ml" not in out  # the RV ball of the second draw swallows the box too


def test_reference_volume_draws_are_calibrated_for_the_oracle_and_not_for_overconfident():
    shape = _sphere_shape()
    point = np.array([[0.0, 0.0, 0.0]])
    covered = {1.0: [], 0.25: []}
    for seed in range(400):
        for factor in covered:
            rec = ReferenceReconstruction(shape, 0.5, factor, 200, seed)
            levels = shape.sdf(point, LV_ENDO)[0] - rec.field_draws(point, (LV_ENDO,), 40)[:, 0, 0]
            # a volume is monotone in the level: its interval covers the truth when the levels' covers 0
            lo, hi = np.quantile(levels, [0.05, 0.95])
            covered[factor].append(lo <= 0.0 <= hi)
    # 400 cells: binomial sd of the coverage at p = 0.9 is 0.015 (40 draws: expected 0.9 within 0.01)
    assert abs(np.mean(covered[1.0]) - 0.9) < 0.06
    assert abs(np.mean(covered[0.25]) - 0.32) < 0.08  # 2 Phi(1.645 / 4) - 1
    # end to end: the spread of the oracle's LV volume is sigma times the area (a parallel surface)
    out = volumes(shape, None, ReferenceReconstruction(shape, 0.5, 1.0, 500, 3), n_draws=48, spacing_mm=3.0)
    assert out["vol_lv_cavity_std_ml"] == pytest.approx(0.5 * shape.area(LV_ENDO) / 1000, rel=0.35)


def test_gaussian_volume_draws_through_the_grid_have_the_closed_form_crps():
    # draws whose LV cavity volumes are the quantiles of N(mu, sd^2): radii r_i = (3 V_i / 4 pi)^(1/3)
    from scipy.stats import norm

    shape = _sphere_shape()
    mu, sd, s = 34.0, 2.0, 40
    vols = mu + sd * norm.ppf((np.arange(s) + 0.5) / s)
    factors = (3 * vols * 1000 / (4 * np.pi)) ** (1 / 3) / 20.0
    out = volumes(shape, None, BallDraws(factors), n_draws=s, spacing_mm=2.0)
    truth = out["vol_lv_cavity_true_ml"]
    closed = crps_gaussian(np.array([mu]), np.array([sd]), np.array([truth]))[0]
    assert out["vol_lv_cavity_crps_ml"] == pytest.approx(closed, rel=0.05)
    assert out["vol_lv_cavity_std_ml"] == pytest.approx(sd, rel=0.05)
