"""Cost of one potential + gradient evaluation of the atlas posterior, torch vs JAX, vs a roofline.

For K = 100, 200, 1000 observed points: the median time of U(z) and dU/dz with
`TorchPosterior.potential_and_grad` and with `jax.value_and_grad(jax_potential(...))` (jitted),
next to FLOPs / (best matrix-multiply rate measured in this run, per engine): the time the
evaluation would take if it ran at matmul speed. Single thread, so numbers compare across cells.

    .venv/bin/python benchmarks/bench_atlas.py [--atlas default] [--repeats 30]
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import numpy as np  # noqa: E402

from shapeuq.benchmarks.bench_args import atlas_parser  # noqa: E402


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up (jit compilation, allocations)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def best_matmul_rate(engine: str, hidden: int, repeats: int, sizes: tuple[int, ...] = (256, 1024, 4096)) -> float:
    """Best FLOP/s of (n, hidden) @ (hidden, hidden) over the n in `sizes`, for 'torch' or 'jax'."""
    best = 0.0
    for n in sizes:
        a = np.random.default_rng(0).normal(size=(n, hidden)).astype(np.float32)
        b = np.random.default_rng(1).normal(size=(hidden, hidden)).astype(np.float32)
        if engine == "torch":
            import torch

            ta, tb = torch.from_numpy(a), torch.from_numpy(b)
            t = median_time(lambda: ta @ tb, repeats)
        else:
            import jax

            ja, jb = jax.numpy.asarray(a), jax.numpy.asarray(b)
            mm = jax.jit(lambda x, y: x @ y)
            t = median_time(lambda: mm(ja, jb).block_until_ready(), repeats)
        best = max(best, 2 * n * hidden * hidden / t)
    return best


def main(argv: list[str] | None = None) -> int:
    p = atlas_parser(__doc__)
    p.add_argument("--repeats", type=int, default=30)
    a = p.parse_args(argv)

    import jax
    import torch

    from shapeuq.core.types import Observation
    from shapeuq.methods.deepsdf.atlas import load_atlas
    from shapeuq.methods.deepsdf.posterior import TorchPosterior, jax_potential

    torch.set_num_threads(1)
    atlas = load_atlas(a.atlas)
    hidden = atlas.net.arch.hidden
    rates = {e: best_matmul_rate(e, hidden, a.repeats) for e in ("torch", "jax")}
    # forward + backward to the inputs (no weight gradients): ~2x the forward multiply-adds
    flops_per_point = 2 * atlas.net.flops_per_point()
    rng = np.random.default_rng(0)
    z = atlas.training_latents[0]
    print(f"atlas {a.atlas} ({atlas.net.arch.n_layers} x {hidden}, latent {atlas.latent_dim}); one thread; "
          f"best matmul: torch {rates['torch'] / 1e9:.1f} GFLOP/s, jax {rates['jax'] / 1e9:.1f} GFLOP/s")
    print("| K | torch U+grad [ms] | jax U+grad [ms] | FLOPs | roofline torch [ms] | roofline jax [ms] |"
          " torch / roofline | jax / roofline |")
    print("|---|---|---|---|---|---|---|---|")
    for k in (100, 200, 1000):
        pts = atlas.center + atlas.scale * rng.uniform(-0.5, 0.5, size=(k, 3))
        obs = Observation(points=pts, surface=rng.integers(0, 4, k), sdf=np.zeros(k))
        post = TorchPosterior(atlas, obs)
        zt = torch.tensor(z)
        t_torch = median_time(lambda: post.potential_and_grad(zt), a.repeats)
        vg = jax.jit(jax.value_and_grad(jax_potential(atlas, obs)))
        zj = jax.numpy.asarray(z)
        t_jax = median_time(lambda: jax.block_until_ready(vg(zj)), a.repeats)
        flops = flops_per_point * k
        rt, rj = flops / rates["torch"], flops / rates["jax"]
        print(f"| {k} | {t_torch * 1e3:.3f} | {t_jax * 1e3:.3f} | {flops / 1e6:.1f} M | {rt * 1e3:.3f} | "
              f"{rj * 1e3:.3f} | {t_torch / rt:.1f} | {t_jax / rj:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
