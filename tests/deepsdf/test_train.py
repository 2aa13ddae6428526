"""Training: the loss falls, the same seed gives the same weights, an interrupted run resumes exactly."""

import dataclasses

import numpy as np
import pytest
import torch
from conftest import TOY_CONFIG
from toy import toy_samples

from shapeuq.methods.deepsdf.checkpoint import load_checkpoint
from shapeuq.methods.deepsdf.train import PROFILES, TrainConfig, main, train

QUICK = dataclasses.replace(TOY_CONFIG, epochs=6, max_shapes=3, snapshot_every=3)


def test_training_reduces_the_loss(toy_atlas):
    history = np.array(toy_atlas.meta["history"])
    assert history.shape == (TOY_CONFIG.epochs, 3)
    assert history[-1, 1] < 0.2 * history[0, 1]
    losses = toy_atlas.meta["final_losses"]
    assert set(losses) >= {"total", "data", "latent", "lipschitz", "data_rmse_mm"}
    assert toy_atlas.meta["normalisation"]["scale"] > 0
    # every epoch walks each shape's whole pool of 2048 samples in steps of 512 points
    assert toy_atlas.meta["pool_per_shape"] == 2048
    assert toy_atlas.meta["point_evaluations"] == TOY_CONFIG.epochs * 6 * 2048
    assert len(toy_atlas.meta["samples_sha256"]) == 64


def test_same_seed_same_weights_other_seed_other_weights(tmp_path):
    samples = toy_samples(3, n=1024)
    a = train(QUICK, samples, tmp_path / "a.safetensors", seed=7, progress=False, log=lambda m: None)
    b = train(QUICK, samples, tmp_path / "b.safetensors", seed=7, progress=False, log=lambda m: None)
    c = train(QUICK, samples, tmp_path / "c.safetensors", seed=8, progress=False, log=lambda m: None)
    (na, la, _, _), (nb, lb, _, _), (nc, _, _, _) = (load_checkpoint(p) for p in (a, b, c))
    assert all(torch.equal(x, y) for x, y in zip(na.state_dict().values(), nb.state_dict().values()))
    np.testing.assert_array_equal(la, lb)
    assert not torch.equal(na.layers[0].weight, nc.layers[0].weight)


class Interrupt(Exception):
    pass


def test_interrupted_training_resumes_to_the_same_weights(tmp_path):
    samples = toy_samples(3, n=1024)
    full = train(QUICK, samples, tmp_path / "full.safetensors", seed=1, progress=False, log=lambda m: None)

    def stop_at_snapshot(msg):
        if "snapshot" in msg:
            raise Interrupt

    out = tmp_path / "resumed.safetensors"
    with pytest.raises(Interrupt):
        train(QUICK, samples, out, seed=1, progress=False, log=stop_at_snapshot)
    assert (tmp_path / "resumed.snapshot.safetensors").is_file() and not out.exists()
    messages = []
    train(QUICK, samples, out, seed=1, progress=False, log=messages.append)
    assert any("resuming" in m and "epoch 3" in m for m in messages)
    (n1, l1, m1, _), (n2, l2, m2, _) = load_checkpoint(full), load_checkpoint(out)
    for x, y in zip(n1.state_dict().values(), n2.state_dict().values()):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-6)
    np.testing.assert_allclose(l1, l2, atol=1e-6)
    assert not (tmp_path / "resumed.snapshot.safetensors").exists()


def test_schedule_is_the_papers_scaled():
    cfg = TrainConfig(epochs=2000)
    assert [cfg.lr_factor(e) for e in (0, 1799, 1800, 1949, 1950)] == pytest.approx([1, 1, 0.2, 0.2, 0.04])
    short = TrainConfig(epochs=100)
    assert short.lr_factor(89) == 1 and short.lr_factor(90) == pytest.approx(0.2)
    assert cfg.sigma == pytest.approx(1 / np.sqrt(1.8e-8))
    assert PROFILES["paper"].epochs == 2000 and PROFILES["default"].hidden == 256
    assert PROFILES["default"].latent_dim == 64 and PROFILES["default"].n_layers == 5


def test_bad_inputs_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="sdf \\(N, 4\\)"):
        train(QUICK, [{"points": np.zeros((10, 3)), "sdf": np.zeros((10, 2))}], tmp_path / "x.safetensors",
              progress=False)
    with pytest.raises(SystemExit):
        main(["--profile", "huge"])
