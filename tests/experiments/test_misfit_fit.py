"""`shapeuq fit-misfit` end to end with the tiny atlas: validation runs, the fitted model beside the
atlas with its provenance, then a method with predictive="misfit" that uses it (or says it has none)."""

import json

import numpy as np
import pytest

from shapeuq.core.types import Context, MethodUnavailable


@pytest.fixture(scope="module")
def fitted(on_tiny_copy):
    from shapeuq.experiments import fit_misfit

    return on_tiny_copy(fit_misfit.main, "--methods", "laplace")


def test_model_is_written_beside_the_atlas_with_provenance(fitted):
    data = json.loads((fitted / "tiny.misfit.json").read_text())
    (key, entry), = data["models"].items()
    assert key == "laplace|likelihood=sum|prior=data|infer_noise=false"
    # the tiny atlas cannot close every mean mesh: those cells give no nodes and no data
    assert set(entry["shapes"]) <= {f"val-{i}" for i in range(8)} and entry["cells"] == len(entry["shapes"]) >= 4
    assert entry["points"] > 1000 and entry["converged"] and len(entry["theta"]) == 13
    assert len(entry["atlas_sha256"]) == 64 and entry["cohort"]


def test_misfit_predictive_widens_the_latent_one(fitted):
    from shapeuq.core.registry import METHODS, SCENARIOS
    from shapeuq.datasets.cohort import get_shape
    from shapeuq.methods.deepsdf.atlas import load_atlas
    from shapeuq.runners.discovery import discover

    discover()
    atlas = load_atlas(fitted / "tiny.safetensors")
    shape = get_shape("test-0")
    obs = SCENARIOS.get("surface_points")(shape, np.random.default_rng(0), n=60)
    cls = METHODS.get("laplace")
    base = dict(n_maps=2, map_steps=40, samples=60, n_predictive=40, prior="data", likelihood="sum")
    ctx = Context(seed=0, atlas=atlas)
    plain = cls(cls.make_params(base)).run(obs, ctx)
    method = cls(cls.make_params({**base, "predictive": "misfit"}))
    method.check(obs, ctx)
    wide = method.run(obs, ctx)
    from shapeuq.datasets.shape import nearest_distance
    from shapeuq.methods.deepsdf.misfit_model import fit_residual_rms, load_model, model_key, normalised

    pts = shape.vertices[2][::20]
    lat, mis = plain.predictive(pts, 2), wide.predictive(pts, 2)
    assert np.allclose(mis.mean, lat.mean, atol=1.0 * mis.std.max())
    on_data = np.concatenate([plain.predictive(obs.points[obs.surface == j], j).mean for j in range(4)])
    rho = fit_residual_rms(on_data, np.concatenate([obs.sdf[obs.surface == j] for j in range(4)]))
    v = load_model(atlas, model_key("laplace", method.params)).variance(
        nearest_distance(pts, obs.points), lat.std, 2, normalised(atlas, pts), rho)
    # 40 draws per point: the sample variance of the sum is within ~25 % of std^2 + v on average
    assert np.mean(mis.std**2) == pytest.approx(np.mean(lat.std**2 + v), rel=0.25)
    assert np.mean(mis.std) > np.mean(lat.std)
    other = METHODS.get("nuts-numpyro")
    with pytest.raises(MethodUnavailable, match="fit-misfit"):
        other(other.make_params({"predictive": "misfit", "prior": "data", "likelihood": "sum"})).check(obs, ctx)
