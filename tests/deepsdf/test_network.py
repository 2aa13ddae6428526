"""The Lipschitz layers, the loss (1)+(2) and the JAX twin against independent computations."""

import numpy as np
import pytest
import torch

from shapeuq.methods.deepsdf.jax_net import jax_forward, to_jax_params
from shapeuq.methods.deepsdf.network import Architecture, LipschitzLinear, SDFNet
from shapeuq.methods.deepsdf.train import atlas_loss


def softplus(c):
    return np.log1p(np.exp(c))


def test_lipschitz_layer_bounds_infinity_norm_row_by_row():
    layer = LipschitzLinear(7, 5, torch.Generator().manual_seed(0))
    with torch.no_grad():
        layer.weight.mul_(torch.linspace(0.2, 3.0, 5)[:, None])  # some rows above, some below the bound
        layer.c.fill_(0.3)
    w = layer.weight.detach().numpy().astype(np.float64)
    bound = softplus(0.3)
    expected = np.array([row * min(1.0, bound / np.abs(row).sum()) for row in w])
    w_hat = layer.effective_weight().detach().numpy()
    np.testing.assert_allclose(w_hat, expected, rtol=1e-6)
    assert np.abs(w_hat).sum(axis=1).max() <= bound * (1 + 1e-6)
    small = np.abs(w).sum(axis=1) <= bound
    assert small.any() and (~small).any()
    np.testing.assert_array_equal(w_hat[small], w[small].astype(np.float32))


def test_initial_bound_is_initial_infinity_norm():
    layer = LipschitzLinear(11, 9, torch.Generator().manual_seed(3))
    norm = layer.weight.abs().sum(dim=1).max().item()
    assert layer.lipschitz_bound().item() == pytest.approx(norm, rel=1e-5)


def test_network_is_lipschitz_with_product_of_bounds():
    net = SDFNet(Architecture(latent_dim=4, hidden=32, n_layers=3), seed=1)
    with torch.no_grad():
        for layer in net.layers:
            layer.c.fill_(0.5)
    gen = torch.Generator().manual_seed(0)
    x1, x2 = torch.randn(500, 3, generator=gen), torch.randn(500, 3, generator=gen)
    z1, z2 = torch.randn(500, 4, generator=gen), torch.randn(500, 4, generator=gen)
    with torch.no_grad():
        d_out = (net.forward_pairs(x1, z1) - net.forward_pairs(x2, z2)).abs().max(dim=1).values
    d_in = torch.cat([x1 - x2, z1 - z2], dim=1).abs().max(dim=1).values
    assert torch.all(d_out <= net.lipschitz_product() * d_in + 1e-6)


def _numpy_forward(params, x, z):
    h = np.concatenate([x, z], axis=1)
    for w, b in params[:-1]:
        h = np.tanh(h @ w.T + b)
    w, b = params[-1]
    return h @ w.T + b


def test_loss_matches_hand_computation():
    net = SDFNet(Architecture(latent_dim=2, hidden=3, n_layers=1, n_out=4), seed=2)
    gen = torch.Generator().manual_seed(5)
    x = torch.randn(2, 3, 3, generator=gen)
    s = torch.randn(2, 3, 4, generator=gen)
    z = torch.randn(2, 2, generator=gen)
    reg, alpha, scale = 0.7, 0.01, 3.0
    loss, parts = atlas_loss(net, x, s, z, reg, alpha, sdf_scale=scale)
    params = [(w.astype(np.float64), b.astype(np.float64)) for w, b in net.effective_params()]
    total = 0.0
    for i in range(2):  # (1): mean over shapes of mean over points and surfaces + ||z_i||^2 / sigma^2
        pred = _numpy_forward(params, x[i].numpy(), np.repeat(z[i].numpy()[None], 3, axis=0))
        total += np.sum((scale * (pred - s[i].numpy())) ** 2) / (4 * 3) + reg * np.sum(z[i].numpy() ** 2)
    total /= 2
    total += alpha * np.prod([softplus(layer.c.item()) for layer in net.layers])  # (2)
    assert loss.item() == pytest.approx(total, rel=1e-5)
    assert parts["lipschitz"].item() == pytest.approx(alpha * net.lipschitz_product().item())


def test_forward_shapes_and_batched_latents_agree():
    net = SDFNet(Architecture(latent_dim=8, hidden=16, n_layers=2), seed=0)
    x, z = torch.randn(10, 3), torch.randn(3, 8)
    out = net(x, z)
    assert out.shape == (3, 10, 4) and net(x, z[0]).shape == (10, 4)
    for b in range(3):
        torch.testing.assert_close(out[b], net.forward_pairs(x, z[b].expand(10, 8)), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="z must have shape"):
        net(x, torch.randn(7))


def test_jax_twin_agrees_with_torch():
    import jax
    import jax.numpy as jnp

    net = SDFNet(Architecture(), seed=4)  # the paper's 5 x 256, latent 64
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(300, 3, generator=gen) * 2 - 1
    zb = torch.randn(5, 64, generator=gen) * 0.3
    params = to_jax_params(net.effective_params())
    with torch.no_grad():
        t1, tb = net(x, zb[0]).numpy(), net(x, zb).numpy()
    fwd = jax.jit(jax_forward)
    j1, jb = np.asarray(fwd(params, jnp.asarray(x.numpy()), jnp.asarray(zb[0].numpy()))), \
        np.asarray(fwd(params, jnp.asarray(x.numpy()), jnp.asarray(zb.numpy())))
    assert np.abs(t1 - j1).max() < 1e-5 and np.abs(tb - jb).max() < 1e-5
    # gradients in z agree too (what the samplers use)
    zt = zb[0].clone().requires_grad_(True)
    net(x, zt)[:, 1].sum().backward()
    gj = jax.grad(lambda z: jax_forward(params, jnp.asarray(x.numpy()), z)[:, 1].sum())(jnp.asarray(zb[0].numpy()))
    np.testing.assert_allclose(zt.grad.numpy(), np.asarray(gj), rtol=1e-4, atol=1e-4)
