"""The misfit model: likelihood gradient, recovery of known parameters, storage, and the predictive."""

import json

import numpy as np
import pytest

from shapeuq.core.types import MethodUnavailable, Observation
from shapeuq.methods.deepsdf import misfit_model as mf


def _synthetic(theta, n=30000, seed=0):
    rng = np.random.default_rng(seed)
    dist = rng.exponential(15.0, size=n)
    std = rng.uniform(0.05, 2.0, size=n)
    surface = rng.integers(0, 4, size=n)
    position = rng.uniform(-0.6, 0.6, size=(n, 3))
    fit_rms = np.repeat(rng.uniform(0.2, 2.0, size=n // 100 + 1), 100)[:n]  # one value per "fit" of 100 points
    v = np.exp(mf.features(dist, std, surface, position, fit_rms) @ theta)
    residual = rng.normal(size=n) * np.sqrt(std**2 + v)
    return residual, std, dist, surface, position, fit_rms


THETA = np.array([0.2, -0.5, 0.6, 0.1, 1.2, -0.3, 0.5, -0.8, 0.3, 1.0, -1.0, 0.5, 0.7])


def test_features_closed_form():
    x = mf.features([0.0, 10.0], [0.0, 1.0], [2, 0], [[0.1, -0.2, 0.3], [0.0, 0.5, -1.0]], 0.95)
    assert x[0, :4].tolist() == [0, 0, 1, 0] and x[1, :4].tolist() == [1, 0, 0, 0]
    assert x[:, 4] == pytest.approx([0.0, np.log(2.0)])
    assert x[:, 5] == pytest.approx([np.log(mf.S0_MM), np.log(1.0 + mf.S0_MM)])
    assert x[0, 6:] == pytest.approx([0.1, -0.2, 0.3, 0.01, 0.04, 0.09, np.log(1.0)])
    assert x[1, 6:] == pytest.approx([0.0, 0.5, -1.0, 0.0, 0.25, 1.0, np.log(1.0)])


def test_gradient_matches_finite_differences():
    theta = THETA * 0.7
    r, s, d, j, u, rho = _synthetic(theta, n=500)
    x = mf.features(d, s, j, u, rho)
    f0, g = mf.negative_log_likelihood(theta, x, r, s)
    eps = 1e-6
    fd = [(mf.negative_log_likelihood(theta + eps * e, x, r, s)[0]
           - mf.negative_log_likelihood(theta - eps * e, x, r, s)[0]) / (2 * eps) for e in np.eye(mf.N_THETA)]
    assert g == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_fit_recovers_known_parameters():
    model = mf.fit_misfit(*_synthetic(THETA))
    assert model.theta == pytest.approx(THETA, abs=0.15)
    assert model.provenance["points"] == 30000 and model.provenance["converged"]


def test_fit_refuses_too_few_or_nonfinite_points():
    with pytest.raises(ValueError, match="at least"):
        mf.fit_misfit(np.zeros(5), np.ones(5), np.ones(5), np.zeros(5, int), np.zeros((5, 3)), np.ones(5))
    r, s, d, j, u, rho = _synthetic(np.zeros(mf.N_THETA), n=100)
    r[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        mf.fit_misfit(r, s, d, j, u, rho)


class _Params:
    likelihood, prior, infer_noise = "mean", "data", False


def test_storage_round_trip_and_clear_errors(tmp_path, tiny_atlas_copy):
    atlas, ckpt = tiny_atlas_copy
    key = mf.model_key("laplace", _Params())
    with pytest.raises(MethodUnavailable, match="fit-misfit"):
        mf.load_model(atlas, key)
    model = mf.MisfitModel(np.arange(mf.N_THETA, dtype=float) / 10, {"method": "laplace"})
    out = mf.save_models(ckpt, {key: model})
    assert out == mf.misfit_path(ckpt) and out.is_file()
    back = mf.load_model(atlas, key)
    assert back.theta == pytest.approx(model.theta) and back.provenance["method"] == "laplace"
    with pytest.raises(MethodUnavailable, match="no misfit model for nuts"):
        mf.load_model(atlas, mf.model_key("nuts-numpyro", _Params()))
    data = json.loads(out.read_text())
    data["models"][key]["atlas_sha256"] = "0" * 64
    out.write_text(json.dumps(data))
    with pytest.raises(MethodUnavailable, match="another version"):
        mf.load_model(atlas, key)


def test_predictive_adds_the_field_variance(tiny_atlas_copy):
    from shapeuq.datasets.shape import nearest_distance
    from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction

    atlas, _ = tiny_atlas_copy
    rng = np.random.default_rng(0)
    mean, cov = atlas.prior("data")
    z = rng.multivariate_normal(mean, cov * 0.01, size=4000).astype(np.float32)
    observed = atlas.center + rng.normal(scale=20.0, size=(30, 3))
    pts = atlas.center + rng.normal(scale=30.0, size=(25, 3))
    model = mf.MisfitModel(np.array([0.5, 0.0, 0.0, 0.0, 1.0, -0.2, 0.3, 0.0, 0.0, 0.5, 0.0, 0.0, 0.4]))
    plain = LatentReconstruction(atlas, z).predictive(pts, 0)
    obs = Observation(points=observed, surface=np.zeros(len(observed), int), sdf=np.zeros(len(observed)))
    rec = LatentReconstruction(atlas, z, misfit=(model, obs))
    pred = rec.predictive(pts, 0)
    rho = mf.fit_residual_rms(atlas.sdf_mm_numpy(observed, z).mean(0)[:, 0], obs.sdf)
    v = model.variance(nearest_distance(pts, observed), plain.std, 0, mf.normalised(atlas, pts), rho)
    assert pred.std**2 == pytest.approx(plain.std**2 + v, rel=0.08)
    assert pred.mean == pytest.approx(plain.mean, abs=4 * np.sqrt((plain.std**2 + v) / len(z)).max())
    assert np.array_equal(rec.predictive(pts, 0).samples, pred.samples)  # seeded by the points
    with pytest.raises(ValueError, match="posterior samples"):
        LatentReconstruction(atlas, z[0], misfit=(model, obs))


def test_cell_keys_follow_the_misfit_file(tiny_atlas_copy, cell_keys):
    _, ckpt = tiny_atlas_copy

    def keys():
        return cell_keys('method = "laplace"\nparams = { prior = "data", likelihood = "sum", predictive = "misfit" }',
                         'method = "laplace"\nlabel = "plain"\nparams = { prior = "data", likelihood = "sum" }')

    before = keys()
    assert before["laplace"][1]["misfit_sha256"] == "missing" and "misfit_sha256" not in before["plain"][1]
    mf.save_models(ckpt, {mf.model_key("laplace", _Params()): mf.MisfitModel(np.zeros(mf.N_THETA))})
    after = keys()
    assert after["laplace"][0] != before["laplace"][0] and after["plain"][0] == before["plain"][0]
