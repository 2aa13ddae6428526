"""Cost of one atlas training step (loss (1)+(2), backward, Adam), torch vs JAX, vs the FLOP bound.

For each training profile's batch (shapes per step x points per shape) and a few larger ones: the
median step time, points/s and GFLOP/s of a torch step (what `train` runs) and of the same step
written in JAX (jit of value_and_grad + Adam), next to the bound: 3 x forward FLOPs per point at
the best float32 matmul rate measured in this run with the same threads. The ratio printed is
step time / bound (1.0 = at matmul speed). Run it on a quiet machine:

    .venv/bin/python benchmarks/bench_train.py [--threads 2] [--repeats 20]
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("XLA_FLAGS", "")  # keep XLA multi-threaded (bench_atlas pins it to one thread)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

from bench_atlas import best_matmul_rate, median_time  # noqa: E402


def torch_step(config, n_shapes: int, batch_shapes: int, batch_points: int):
    """A closure running one torch training step of `train` on random data of the given batch."""
    import torch

    from shapeuq.methods.deepsdf.network import SDFNet
    from shapeuq.methods.deepsdf.train import atlas_loss

    net = SDFNet(config.architecture(), seed=0)
    latents = torch.nn.Parameter(torch.randn(n_shapes, config.latent_dim) * 0.01)
    opt = torch.optim.Adam([{"params": list(net.parameters()), "lr": 1e-4}, {"params": [latents], "lr": 1e-4}])
    g = torch.Generator().manual_seed(0)
    x = torch.rand(batch_shapes, batch_points, 3, generator=g) * 2 - 1
    s = torch.rand(batch_shapes, batch_points, 4, generator=g) - 0.5
    shp = torch.arange(batch_shapes)

    def step():
        loss, _ = atlas_loss(net, x, s, latents[shp], config.latent_reg, config.alpha, 50.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    return net, step


def jax_step(net, config, n_shapes: int, batch_shapes: int, batch_points: int):
    """The same step in JAX: Lipschitz layers, the same loss, Adam written out (jit, float32)."""
    import jax
    import jax.numpy as jnp

    params = {"layers": [(jnp.asarray(l.weight.detach().numpy()), jnp.asarray(l.bias.detach().numpy()),
                          jnp.asarray(l.c.detach().numpy())) for l in net.layers],
              "latents": jnp.asarray(np.random.default_rng(0).normal(size=(n_shapes, config.latent_dim)) * 0.01,
                                     dtype=jnp.float32)}
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.random((batch_shapes, batch_points, 3), dtype=np.float32) * 2 - 1)
    s = jnp.asarray(rng.random((batch_shapes, batch_points, 4), dtype=np.float32) - 0.5)
    shp = jnp.arange(batch_shapes)

    def loss_fn(p):
        z = p["latents"][shp]
        h = jnp.concatenate([x, jnp.broadcast_to(z[:, None, :], (batch_shapes, batch_points, z.shape[1]))], -1)
        bounds = []
        for i, (w, b, c) in enumerate(p["layers"]):
            bound = jax.nn.softplus(c)
            bounds.append(bound)
            w_hat = w * jnp.minimum(1.0, bound / jnp.maximum(jnp.abs(w).sum(1, keepdims=True), 1e-12))
            h = h @ w_hat.T + b
            if i < len(p["layers"]) - 1:
                h = jnp.tanh(h)
        data = jnp.mean(((h - s) * 50.0) ** 2)
        return data + config.latent_reg * jnp.mean(jnp.sum(z**2, 1)) + config.alpha * jnp.prod(jnp.stack(bounds))

    b1, b2, eps, lr = 0.9, 0.999, 1e-8, 1e-4

    @jax.jit
    def update(p, m, v, t):
        loss, g = jax.value_and_grad(loss_fn)(p)
        m = jax.tree_util.tree_map(lambda m_, g_: b1 * m_ + (1 - b1) * g_, m, g)
        v = jax.tree_util.tree_map(lambda v_, g_: b2 * v_ + (1 - b2) * g_ * g_, v, g)
        corr = jnp.sqrt(1 - b2**t) / (1 - b1**t)
        p = jax.tree_util.tree_map(lambda p_, m_, v_: p_ - lr * corr * m_ / (jnp.sqrt(v_) + eps), p, m, v)
        return p, m, v, loss

    state = {"p": params, "m": jax.tree_util.tree_map(jnp.zeros_like, params),
             "v": jax.tree_util.tree_map(jnp.zeros_like, params), "t": 0}

    def step():
        state["t"] += 1
        state["p"], state["m"], state["v"], loss = update(state["p"], state["m"], state["v"], float(state["t"]))
        return float(loss.block_until_ready())

    return step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=20)
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    from shapeuq.methods.deepsdf.train import PROFILES

    config = PROFILES["default"]
    flops_pt = 3 * torch_step(config, 4, 1, 8)[0].flops_per_point()
    rates = {e: best_matmul_rate(e, config.hidden, a.repeats, sizes=(1024, 4096, 16384)) for e in ("torch", "jax")}
    print(f"threads {a.threads}; default profile {config.n_layers} x {config.hidden}, latent {config.latent_dim}: "
          f"{flops_pt / 1e6:.2f} MFLOP per training point (3 x forward)")
    print("best matmul: " + ", ".join(f"{e} {r / 1e9:.0f} GFLOP/s" for e, r in rates.items()))
    batches = sorted({(p.shapes_per_step or 60, p.points_per_step) for n, p in PROFILES.items() if n != "paper"}
                     | {(30, 256), (60, 128)})
    print(f"{'batch':>14} {'engine':>6} {'step ms':>8} {'Mpoints/s':>10} {'GFLOP/s':>8} {'x bound':>8}")
    for shapes, points in batches:
        n = shapes * points
        net, tstep = torch_step(config, max(shapes, 60), shapes, points)
        for engine, step in (("torch", tstep), ("jax", jax_step(net, config, max(shapes, 60), shapes, points))):
            t = median_time(step, a.repeats)
            bound = n * flops_pt / rates[engine]
            print(f"{shapes:>4} x {points:>6} {engine:>6} {t * 1e3:8.1f} {n / t / 1e6:10.3f} "
                  f"{n * flops_pt / t / 1e9:8.1f} {t / bound:8.2f}")


if __name__ == "__main__":
    main()
