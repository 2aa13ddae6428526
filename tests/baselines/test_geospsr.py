"""GeoSPSR against a dense Gaussian-process posterior built from the explicit Fourier features."""

import numpy as np
import pytest

from shapeuq.core.types import Context, Observation, ObservationError
from shapeuq.methods.baselines.geospsr import GeoSPSR, TorusGP, fit_surface, mean_on_grid, posterior
from shapeuq.methods.baselines.grid import fit_grid


def dense_posterior(gp: TorusGP, x_data, normals, x_query, sigma_n):
    """Posterior mean (shifted to mean 0 over the data) and variance of f from explicit features.

    v_j(x) = sum_n sqrt(S(n)) (a_jn cos(n.x) + b_jn sin(n.x)) with a, b ~ N(0, 1), and f the
    mode-wise solution of Laplace f = div v, f = sum_n sqrt(S(n)) ((n.a) sin(n.x) - (n.b) cos(n.x)) / |n|^2;
    the joint covariance is the features' Gram matrix and the posterior a dense solve (no kernel formula).
    """
    n1 = gp.n
    lattice = np.stack(np.meshgrid(n1, n1, n1, indexing="ij"), -1).reshape(-1, 3)
    s = gp.s[:, None, None] * gp.s[None, :, None] * gp.s[None, None, :]
    amp = np.sqrt(s.reshape(-1))
    sq = np.sum(lattice ** 2, axis=1)
    inv = np.where(sq > 0, 1.0 / np.where(sq > 0, sq, 1), 0.0)
    m = len(lattice)

    def v_features(x):  # rows (component j, point i); columns (j', a/b, mode)
        ph = x @ lattice.T
        cos, sin = np.cos(ph) * amp, np.sin(ph) * amp
        out = np.zeros((3, len(x), 3, 2, m))
        for j in range(3):
            out[j, :, j, 0], out[j, :, j, 1] = cos, sin
        return out.reshape(3 * len(x), -1)

    def f_features(x):
        ph = x @ lattice.T
        cos, sin = np.cos(ph) * amp * inv, np.sin(ph) * amp * inv
        out = np.zeros((len(x), 3, 2, m))
        for j in range(3):
            out[:, j, 0] = sin * lattice[:, j]
            out[:, j, 1] = -cos * lattice[:, j]
        return out.reshape(len(x), -1)

    phi_v = v_features(x_data)
    k = phi_v @ phi_v.T + sigma_n ** 2 * np.eye(len(phi_v))
    y = np.asarray(normals).T.reshape(-1)
    both = np.concatenate([x_query, x_data])
    phi_f = f_features(both)
    cross = phi_f @ phi_v.T
    mean = cross @ np.linalg.solve(k, y)
    var = np.sum(phi_f ** 2, axis=1) - np.sum(cross * np.linalg.solve(k, cross.T).T, axis=1)
    nq = len(x_query)
    return mean[:nq] - mean[nq:].mean(), var[:nq]


@pytest.mark.parametrize("n_points", [40, 300])
def test_matches_dense_gp_posterior(sphere_cloud, n_points):
    pts, nrm = sphere_cloud(n_points, radius=20.0, seed=4)
    gp = TorusGP.make(5, 0.08, 1.3)
    surf = fit_surface(gp, pts, nrm, sigma_n=0.2, fill=0.5)
    rng = np.random.default_rng(0)
    q = rng.uniform(-30, 30, (60, 3))
    mean, var = posterior(gp, surf, q)
    ref_mean, ref_var = dense_posterior(gp, surf.points, nrm, (q - surf.centre) * surf.scale, 0.2)
    np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=1e-6 * np.abs(ref_mean).max())
    np.testing.assert_allclose(var, ref_var, rtol=1e-6)
    assert surf.f_var == pytest.approx(dense_posterior(gp, surf.points[:1], nrm[:1], surf.points[:1], 1e6)[1][0],
                                       rel=1e-6)


def test_grid_mean_equals_pointwise_mean(sphere_cloud):
    pts, nrm = sphere_cloud(50, radius=15.0)
    gp = TorusGP.make(8, 0.05, 1.0)
    surf = fit_surface(gp, pts, nrm, sigma_n=0.1, fill=0.5)
    grid = fit_grid(pts, 9, 0.2)
    on_grid = mean_on_grid(gp, surf, grid).reshape(-1)
    pointwise = posterior(gp, surf, grid.nodes(), variance=False)[0]
    np.testing.assert_allclose(on_grid, pointwise, atol=1e-12 * np.abs(pointwise).max())


@pytest.fixture(scope="module")
def sphere_rec():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=4, radius=30.0)
    pts, face = trimesh.sample.sample_surface(mesh, 200, seed=1)
    obs = Observation(points=np.asarray(pts), surface=np.zeros(200, int), sdf=np.zeros(200),
                      normals=np.asarray(mesh.face_normals[face]), normals_source="oracle")
    return GeoSPSR(GeoSPSR.make_params({"grid": 40})).run(obs, Context())


def test_sphere_mesh_and_sign(sphere_rec):
    import trimesh

    v, f = sphere_rec.mesh(0)
    assert len(trimesh.Trimesh(v, f, process=False).split(only_watertight=False)) == 1
    assert np.abs(np.linalg.norm(v, axis=1) - 30.0).max() < 1.5
    pred = sphere_rec.predictive(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 45.0], [0.0, 0.0, 30.0]]), 0)
    assert pred.mean[0] < 0 < pred.mean[1]
    # the posterior is tightest on the data, wider away from it
    assert pred.std[2] < pred.std[0] and pred.std[2] < pred.std[1]


def test_refuses_missing_normals_and_bad_params(sphere_obs):
    bare = Observation(points=sphere_obs.points, surface=sphere_obs.surface, sdf=sphere_obs.sdf)
    with pytest.raises(ObservationError, match="normals"):
        GeoSPSR().run(bare, Context())
    with pytest.raises(ValueError, match="fill"):
        GeoSPSR.make_params({"fill": 1.0})
    rec = GeoSPSR(GeoSPSR.make_params({"modes": 6, "grid": 12})).run(sphere_obs, Context())
    assert rec.covers == (0, 1)
    with pytest.raises(ObservationError, match="does not cover"):
        rec.predictive(np.zeros((1, 3)), "rv_endo")
