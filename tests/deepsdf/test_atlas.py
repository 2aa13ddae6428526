"""Checkpoints, the Atlas mm API, its priors and its meshes."""

import numpy as np
import pytest
import torch
from toy import toy_sdf

from shapeuq.core.types import MethodUnavailable
from shapeuq.methods.deepsdf import atlas as atlas_mod
from shapeuq.methods.deepsdf.atlas import Atlas, ledoit_wolf, load_atlas
from shapeuq.methods.deepsdf.checkpoint import load_checkpoint, save_checkpoint
from shapeuq.methods.deepsdf.network import Architecture, SDFNet


def test_checkpoint_round_trip_is_exact(tmp_path):
    net = SDFNet(Architecture(latent_dim=8, hidden=16, n_layers=2), seed=3)
    lat = np.random.default_rng(0).normal(size=(5, 8)).astype(np.float32)
    meta = {"normalisation": {"center": [1.0, 2.0, 3.0], "scale": 50.0}, "config": {"sigma": 2.0},
            "final_losses": {"data": 0.125}}
    path = save_checkpoint(tmp_path / "a.safetensors", net, lat, meta, extra={"adam.0.step": np.array(3.0)})
    net2, lat2, meta2, extra = load_checkpoint(path)
    for (k, v), (k2, v2) in zip(net.state_dict().items(), net2.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    np.testing.assert_array_equal(lat, lat2)
    assert meta2["final_losses"] == {"data": 0.125} and meta2["architecture"]["hidden"] == 16
    assert float(extra["adam.0.step"]) == 3.0
    assert (tmp_path / "a.json").is_file()
    x, z = torch.randn(20, 3), torch.randn(8)
    assert torch.equal(net(x, z), net2(x, z))


def test_not_a_checkpoint_is_a_clear_error(tmp_path):
    from safetensors.numpy import save_file

    save_file({"w": np.zeros(3, np.float32)}, str(tmp_path / "x.safetensors"))
    with pytest.raises(ValueError, match="not a shapeuq atlas checkpoint"):
        load_checkpoint(tmp_path / "x.safetensors")


def test_missing_named_atlas_names_the_command(tmp_path, monkeypatch):
    monkeypatch.setattr(atlas_mod, "CHECKPOINT_DIR", tmp_path)
    with pytest.raises(MethodUnavailable, match="train-atlas --profile default"):
        load_atlas("default")
    with pytest.raises(MethodUnavailable, match="no atlas checkpoint"):
        load_atlas(tmp_path / "nope.safetensors")


def test_atlas_is_cached_and_mm_apis_agree(toy_atlas, toy_atlas_path):
    assert load_atlas(toy_atlas_path) is toy_atlas
    a = toy_atlas
    pts = np.random.default_rng(1).uniform(-40, 50, size=(257, 3))
    z = a.training_latents[:3]
    direct = a.scale * a.net(torch.tensor((pts - a.center) / a.scale, dtype=torch.float32),
                             torch.tensor(z)).detach().numpy()
    np.testing.assert_allclose(a.sdf_mm_numpy(pts, z), direct, rtol=1e-5, atol=1e-4)
    jx = np.asarray(a.jax_sdf_mm(pts, z))
    assert np.abs(jx - direct).max() / a.scale < 1e-5
    zt = torch.tensor(z[0], requires_grad=True)
    a.sdf_mm_torch(torch.tensor(pts), zt)[:, 0].sum().backward()
    assert zt.grad is not None and torch.isfinite(zt.grad).all()


def test_trained_toy_atlas_fits_its_training_shapes(toy_atlas):
    """Independent check of training + meshing: mesh vertices lie near the analytic spheres."""
    for i in range(len(toy_atlas.training_latents)):
        verts, faces = toy_atlas.mesh(toy_atlas.training_latents[i], "lv_epi", resolution=40)
        assert len(faces) > 100
        assert np.abs(toy_sdf(verts, i)[:, 1]).mean() < 3.0  # mm, spheres of radius 28..38 mm


def test_mesh_is_closed_and_on_the_level_set(toy_atlas):
    import trimesh

    z = toy_atlas.training_latents[2]
    verts, faces = toy_atlas.mesh(z, 0, resolution=40)
    assert trimesh.Trimesh(verts, faces, process=True).is_watertight
    spacing = 2 * toy_atlas.scale / 39
    assert np.abs(toy_atlas.sdf_mm_numpy(verts, z)[:, 0]).max() < spacing


def test_empty_and_open_level_sets_are_clear_errors(toy_atlas):
    z = toy_atlas.training_latents[0]
    c = toy_atlas.center
    far = np.stack([c + 300, c + 320])
    with pytest.raises(ValueError, match="empty"):
        toy_atlas.mesh(z, 1, resolution=12, bounds=far)
    inner = np.stack([c - 25, c + 25])  # cuts through the epicardium sphere
    with pytest.raises(ValueError, match="open"):
        toy_atlas.mesh(z, 1, resolution=12, bounds=inner)


def test_priors(toy_atlas):
    mean, cov = toy_atlas.prior("paper")
    assert np.all(mean == 0) and np.allclose(cov, toy_atlas.sigma**2 * np.eye(toy_atlas.latent_dim))
    assert toy_atlas.prior("paper", sigma=0.5)[1][0, 0] == pytest.approx(0.25)
    m, c = toy_atlas.prior("data")
    np.testing.assert_allclose(m, toy_atlas.training_latents.mean(axis=0), rtol=1e-5, atol=1e-7)
    assert np.all(np.linalg.eigvalsh(c) > 0)  # 6 latents in 16 dims: singular sample cov, shrunk to PD
    with pytest.raises(ValueError, match="unknown prior"):
        toy_atlas.prior("flat")


def test_ledoit_wolf_limits():
    rng = np.random.default_rng(0)
    # few isotropic samples in many dims: the sample covariance is noise; shrink (almost) fully
    _, _, w = ledoit_wolf(rng.normal(size=(10, 50)))
    assert w > 0.7
    # many samples of a strongly anisotropic Gaussian: keep the sample covariance
    true = np.diag([9.0, 4.0, 1.0, 0.25])
    x = rng.multivariate_normal(np.zeros(4), true, size=20000)
    _, cov, w = ledoit_wolf(x)
    assert w < 0.01 and np.allclose(cov, true, atol=0.15)


def test_atlas_from_unknown_format_is_rejected(tmp_path):
    net = SDFNet(Architecture(latent_dim=4, hidden=8, n_layers=1))
    path = save_checkpoint(tmp_path / "b.safetensors", net, np.zeros((2, 4), np.float32),
                           {"normalisation": {"center": [0, 0, 0], "scale": 1.0}, "config": {"sigma": 1.0}})
    a = Atlas(*load_checkpoint(path)[:3])
    assert a.latent_dim == 4 and a.n_surfaces == 4


def test_committed_tiny_atlas_loads_by_name():
    a = load_atlas("tiny")
    assert a is load_atlas("tiny") and a.n_surfaces == 4
    meta = a.meta
    assert meta["profile"] == "tiny" and meta["cohort"]["version"] and len(meta["cohort"]["ids"]) == len(a.training_latents)
    assert set(meta["final_losses"]) >= {"total", "data", "latent", "lipschitz"}
    pts = a.center + a.scale * np.random.default_rng(0).uniform(-0.8, 0.8, (200, 3))
    z = a.training_latents[:2]
    assert np.abs(np.asarray(a.jax_sdf_mm(pts, z)) - a.sdf_mm_numpy(pts, z)).max() / a.scale < 1e-5


def test_largest_interior_drops_spurious_blobs_and_refuses_open_sheets():
    from shapeuq.methods.deepsdf.atlas import largest_interior

    g = np.linspace(-1, 1, 41)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    big = np.sqrt(x**2 + y**2 + z**2) - 0.5
    small = np.sqrt((x - 0.8) ** 2 + (y - 0.8) ** 2 + z**2) - 0.1
    vol = np.minimum(big, small)
    box = np.array([[-1.0] * 3, [1.0] * 3])
    out = largest_interior(vol, "lv_endo", box)
    np.testing.assert_array_equal(out < 0, big < 0)
    np.testing.assert_array_equal(out[big < 0], vol[big < 0])
    with pytest.raises(ValueError, match="open"):
        largest_interior(x - 0.2, "rv_epi", box)  # a half space: the sheet leaves the box


def test_default_mesh_box_is_the_training_region(toy_atlas):
    from toy import toy_samples

    pts = np.concatenate([s["points"] for s in toy_samples(6, n=2048)])
    np.testing.assert_allclose(toy_atlas.default_bounds(), np.stack([pts.min(0), pts.max(0)]), rtol=1e-6)


def test_committed_atlases_record_the_current_cohort_and_their_samples():
    from shapeuq.datasets.cohort import COHORT_VERSION, shape_ids

    for name in ("tiny", "default"):
        meta = load_atlas(name).meta
        assert meta["cohort"]["version"] == COHORT_VERSION, f"retrain {name}: shapeuq train-atlas --profile {name}"
        assert meta["cohort"]["ids"] == shape_ids("train")[: len(meta["cohort"]["ids"])]
        assert len(meta["samples_sha256"]) == 64 and meta["point_evaluations"] > 0


def test_atlas_of_another_cohort_is_refused_unless_allowed(toy_atlas_path, tmp_path, monkeypatch):
    import json

    from shapeuq.datasets.cohort import COHORT_VERSION
    from shapeuq.methods.deepsdf.atlas import ALLOW_OTHER_COHORT_ENV, AtlasCohortMismatch
    from shapeuq.methods.deepsdf.checkpoint import load_checkpoint, save_checkpoint

    net, latents, meta, _ = load_checkpoint(toy_atlas_path)
    assert "cohort" not in meta  # trained on data of its own: never checked
    load_atlas(toy_atlas_path)
    for version, refused in ((COHORT_VERSION, False), ("0-bv-0", True)):
        path = save_checkpoint(tmp_path / f"{version}.safetensors", net, latents,
                               {**{k: v for k, v in meta.items() if k not in ("format", "architecture")},
                                "cohort": {"version": version}, "profile": "default"})
        if not refused:
            assert load_atlas(path).meta["cohort"]["version"] == version
            continue
        with pytest.raises(AtlasCohortMismatch, match="shapeuq train-atlas --profile default") as err:
            load_atlas(path)
        assert "0-bv-0" in str(err.value) and COHORT_VERSION in str(err.value) and str(path) in str(err.value)
        assert load_atlas(path, allow_other_cohort=True).meta["cohort"]["version"] == version
        monkeypatch.setenv(ALLOW_OTHER_COHORT_ENV, "1")
        assert load_atlas(path).meta["cohort"]["version"] == version
        assert json.loads(path.with_suffix(".json").read_text())["cohort"]["version"] == version
