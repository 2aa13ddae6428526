"""Train the DeepSDF atlas on the cohort's training shapes with the paper's loss (1) + (2).

J = (1/B) sum_i [ (1/(4 K_i)) sum_k ||S(x_k, z_i) - s_k||^2 + ||z_i||^2 / sigma^2 ] + alpha prod softplus(c)
with the network on normalised coordinates (x_norm = (x - center)/scale) and the SDF residuals in
mm (sdf_mm = scale * output), the units in which the paper's alpha and sigma balance the terms
(in normalised units alpha's term would dominate the fit); Adam, one latent per shape, and
the paper's schedule (lr x 0.2 after 90% and 97.5% of the epochs). Snapshots every few epochs make
an interrupted run resumable. `python -m shapeuq.methods.deepsdf.train --profile tiny|default|paper`.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from shapeuq.core import salts
from shapeuq.methods.deepsdf.checkpoint import load_checkpoint, save_checkpoint
from shapeuq.methods.deepsdf.network import Architecture, SDFNet


@dataclass(frozen=True)
class TrainConfig:
    """Training parameters; `PROFILES` holds the named ones. Paper values where the paper gives them."""

    epochs: int = 2000
    points_per_shape: int = 0  # pool of training samples kept per shape (0: all of them)
    points_per_step: int = 1024  # points of each shape in one Adam step
    shapes_per_step: int = 0  # shapes in one Adam step (0: all training shapes)
    max_shapes: int = 0  # use only the first n training shapes (0: all)
    lr: float = 0.005
    lr_latent: float = 0.005
    lr_decay: float = 0.2
    lr_decay_at: tuple[float, ...] = (0.9, 0.975)  # the paper's epochs 1800 and 1950 of 2000
    latent_reg: float = 1.8e-8  # 1 / sigma^2
    alpha: float = 1.9e-6
    latent_init_std: float = 0.01
    latent_dim: int = 64
    hidden: int = 256
    n_layers: int = 5
    snapshot_every: int = 10  # epochs
    samples_near: int = 200_000  # cohort training samples per shape near the surfaces ...
    samples_uniform: int = 20_000  # ... and uniform in the padded bounding box
    box_margin: float = 1.1  # scale = margin * half the largest extent of the training points

    @property
    def sigma(self) -> float:
        return 1.0 / math.sqrt(self.latent_reg)

    def architecture(self) -> Architecture:
        return Architecture(latent_dim=self.latent_dim, hidden=self.hidden, n_layers=self.n_layers)

    def lr_factor(self, epoch: int) -> float:
        """Learning-rate multiplier at a 0-based epoch: x lr_decay after each fraction in lr_decay_at."""
        return self.lr_decay ** sum(epoch >= round(f * self.epochs) for f in self.lr_decay_at)


PROFILES: dict[str, TrainConfig] = {
    # seconds, for tests: a small network on 8 shapes
    "tiny": TrainConfig(epochs=150, points_per_step=512, max_shapes=8, samples_near=1792, samples_uniform=256,
                        latent_dim=16, hidden=64, n_layers=3, lr=0.005, lr_latent=0.01, snapshot_every=1000),
    # the shipped atlas: the paper's architecture; a pool of 66k samples per training heart (each
    # epoch walks a fresh permutation of every pool), 64 epochs of 3840-point steps (30 hearts x 128
    # points): 253 M point evaluations, lr decayed x 0.25 after 70 % and 90 % of the epochs
    "default": TrainConfig(epochs=64, points_per_step=128, shapes_per_step=30, samples_near=60_000,
                           samples_uniform=6_000, lr=0.001, lr_latent=0.005, lr_decay=0.25,
                           lr_decay_at=(0.7, 0.9), snapshot_every=2),
    # the paper: 2000 epochs on every training sample
    "paper": TrainConfig(epochs=2000, points_per_shape=0, points_per_step=2048, snapshot_every=20),
}


def normalisation(samples: list[dict[str, np.ndarray]], margin: float) -> tuple[np.ndarray, float, np.ndarray]:
    """(center (3,), scale, box (2, 3) mm) so that every training point lies in [-1/margin, 1/margin]^3.

    `box` is the bounding box of the training points: the region where the network was fitted,
    and so the default meshing region (outside it the network only extrapolates).
    """
    pts = np.concatenate([np.asarray(s["points"], dtype=np.float64) for s in samples])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2, float(margin * (hi - lo).max() / 2), np.stack([lo, hi])


def atlas_loss(net: SDFNet, x: torch.Tensor, s: torch.Tensor, z: torch.Tensor, latent_reg: float,
               alpha: float, sdf_scale: float = 1.0) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """J of (1)+(2) on a batch: x (B, K, 3), s (B, K, 4) normalised, z (B, D) the shapes' latents.

    Residuals are multiplied by `sdf_scale` (the atlas scale: residuals in mm) before squaring.
    """
    b, k, _ = x.shape
    zz = z[:, None, :].expand(b, k, z.shape[1]).reshape(b * k, -1)
    pred = net.forward_pairs(x.reshape(b * k, 3), zz).reshape(b, k, -1)
    data = (((pred - s) * sdf_scale) ** 2).mean(dim=(1, 2)).mean()
    latent = latent_reg * (z**2).sum(dim=1).mean()
    lip = alpha * net.lipschitz_product()
    return data + latent + lip, {"data": data, "latent": latent, "lipschitz": lip}


def _adam_state(opt: torch.optim.Adam) -> dict[str, np.ndarray]:
    out = {}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            out[f"adam.{i}.{k}"] = np.asarray(v.detach().cpu().numpy() if torch.is_tensor(v) else v,
                                              dtype=np.float32)
    return out


def _load_adam_state(opt: torch.optim.Adam, extra: dict[str, np.ndarray]) -> None:
    sd = opt.state_dict()
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, v in extra.items():
        if key.startswith("adam."):
            _, i, k = key.split(".", 2)
            state.setdefault(int(i), {})[k] = torch.from_numpy(np.array(v))
    sd["state"] = state
    opt.load_state_dict(sd)


def training_pools(config: TrainConfig, samples: list[dict[str, np.ndarray]], rng: np.random.Generator,
                   center: np.ndarray, scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Each shape's pool of normalised training samples, cut to the smallest pool: points (N, P, 3)
    and SDF (N, P, 4) in normalised units (`points_per_shape` drawn per shape by `rng`, or all)."""
    xs, ss = [], []
    for smp in samples:
        pts, sdf = np.asarray(smp["points"], np.float32), np.asarray(smp["sdf"], np.float32)
        if sdf.ndim != 2 or sdf.shape[1] != 4 or len(sdf) != len(pts):
            raise ValueError(f"training samples need points (N, 3) and sdf (N, 4), got {pts.shape}, {sdf.shape}")
        n = config.points_per_shape or len(pts)
        if n > len(pts):
            raise ValueError(f"points_per_shape={n} but a shape has only {len(pts)} training samples; "
                             "lower points_per_shape or generate more samples")
        keep = rng.choice(len(pts), size=n, replace=False) if n < len(pts) else np.arange(n)
        xs.append((pts[keep] - center) / scale)
        ss.append(sdf[keep] / scale)
    pool = min(len(x) for x in xs)
    x_all = torch.from_numpy(np.stack([x[:pool] for x in xs]).astype(np.float32))
    s_all = torch.from_numpy(np.stack([s[:pool] for s in ss]).astype(np.float32))
    return x_all, s_all


def _resume(snap: Path, run_meta: dict[str, Any], net: SDFNet, latents: torch.nn.Parameter,
            opt: torch.optim.Adam, log: Callable[[str], None]) -> tuple[int, list, float]:
    """Load the snapshot into net, latents and Adam if it was made with the same config and seed
    (`run_meta`); returns (start epoch, loss history, seconds trained), (0, [], 0.0) without one."""
    if not snap.is_file():
        return 0, [], 0.0
    snet, slat, smeta, extra = load_checkpoint(snap)
    if smeta.get("config") != run_meta["config"] or smeta.get("seed") != run_meta["seed"]:
        log(f"ignoring snapshot {snap}: it was made with another configuration or seed")
        return 0, [], 0.0
    net.load_state_dict(snet.state_dict())
    with torch.no_grad():
        latents.copy_(torch.from_numpy(slat))
    _load_adam_state(opt, extra)
    log(f"resuming from {snap} at epoch {smeta['epoch']}")
    return smeta["epoch"], smeta["history"], smeta["train_seconds"]


def train_epoch(net: SDFNet, latents: torch.nn.Parameter, opt: torch.optim.Adam, x_all: torch.Tensor,
                s_all: torch.Tensor, config: TrainConfig, scale: float, epoch: int, seed: int) -> dict[str, float]:
    """One epoch of Adam steps: every shape's pool in chunks of `points_per_step` points, shapes in
    batches of `shapes_per_step`, both shuffled by a generator of (seed, epoch). Returns the mean
    loss terms and the data RMSE (mm)."""
    n_shapes, pool = x_all.shape[:2]
    step_pts = min(config.points_per_step, pool)
    per_step = config.shapes_per_step or n_shapes
    for g, base in zip(opt.param_groups, (config.lr, config.lr_latent)):
        g["lr"] = base * config.lr_factor(epoch)
    erng = np.random.default_rng(np.random.SeedSequence([seed, salts.TRAIN_EPOCH, epoch]))
    perm = torch.from_numpy(np.stack([erng.permutation(pool) for _ in range(n_shapes)]))
    order = erng.permutation(n_shapes)
    sums = {"total": 0.0, "data": 0.0, "latent": 0.0, "lipschitz": 0.0}
    steps = 0
    for c in range(max(1, pool // step_pts)):
        idx_pts = perm[:, c * step_pts:(c + 1) * step_pts]
        for j in range(0, n_shapes, per_step):
            shp = torch.from_numpy(order[j:j + per_step])
            rows, cols = shp[:, None], idx_pts[shp]  # index the batch only, never copy whole pools
            x, s = x_all[rows, cols], s_all[rows, cols]
            loss, parts = atlas_loss(net, x, s, latents[shp], config.latent_reg, config.alpha, scale)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sums["total"] += float(loss.detach())
            for k, v in parts.items():
                sums[k] += float(v.detach())
            steps += 1
    terms = {k: v / steps for k, v in sums.items()}
    terms["data_rmse_mm"] = math.sqrt(terms["data"])
    return terms


def train(config: TrainConfig, samples: list[dict[str, np.ndarray]], out: str | Path, *, seed: int = 0,
          resume: bool = True, progress: bool = True, meta: dict[str, Any] | None = None,
          log: Callable[[str], None] | None = None) -> Path:
    """Train an atlas on `samples` (one dict(points (N,3) mm, sdf (N,4) mm) per shape); write `out`.

    A snapshot beside `out` every `snapshot_every` epochs makes an interrupted run resumable.
    """
    out = Path(out)
    log = log or (lambda msg: print(msg, file=sys.stderr))
    if config.max_shapes:
        samples = samples[: config.max_shapes]
    if not samples:
        raise ValueError("no training shapes: the cohort's training split is empty")
    torch.manual_seed(seed)
    rng = np.random.default_rng(np.random.SeedSequence([seed, salts.TRAIN_INIT]))
    center, scale, box = normalisation(samples, config.box_margin)
    x_all, s_all = training_pools(config, samples, rng, center, scale)
    n_shapes, pool = x_all.shape[:2]
    digest = hashlib.sha256(x_all.numpy().tobytes() + s_all.numpy().tobytes()).hexdigest()
    arch = config.architecture()
    net = SDFNet(arch, seed=seed)
    latents = torch.nn.Parameter(torch.randn(n_shapes, arch.latent_dim,
                                             generator=torch.Generator().manual_seed(seed + 1)) * config.latent_init_std)
    opt = torch.optim.Adam([{"params": list(net.parameters()), "lr": config.lr},
                            {"params": [latents], "lr": config.lr_latent}])
    snap = out.with_name(out.stem + ".snapshot.safetensors")
    cfg_dict = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()}
    run_meta = {"config": {**cfg_dict, "sigma": config.sigma}, "seed": seed}
    start, history, elapsed = _resume(snap, run_meta, net, latents, opt, log) if resume else (0, [], 0.0)
    step_pts = min(config.points_per_step, pool)
    n_chunks = max(1, pool // step_pts)

    from tqdm import tqdm

    bar = tqdm(range(start, config.epochs), initial=start, total=config.epochs, disable=not progress,
               desc=f"train-atlas ({n_shapes} shapes)", file=sys.stderr)
    t0 = time.perf_counter() - elapsed
    terms: dict[str, float] = {}

    def meta_now(epoch: int) -> dict[str, Any]:
        return {**(meta or {}), **run_meta, "epoch": epoch,
                "normalisation": {"center": center.tolist(), "scale": scale, "box_mm": box.tolist()}, "history": history,
                "train_seconds": time.perf_counter() - t0, "n_training_shapes": n_shapes,
                "final_losses": terms, "samples_sha256": digest, "pool_per_shape": pool,
                "point_evaluations": int(epoch * n_chunks * step_pts * n_shapes)}

    for epoch in bar:
        terms = train_epoch(net, latents, opt, x_all, s_all, config, scale, epoch, seed)
        history.append([epoch + 1, terms["total"], terms["data"]])
        bar.set_postfix(loss=f"{terms['total']:.3g}", rmse_mm=f"{terms['data_rmse_mm']:.3f}")
        if (epoch + 1) % config.snapshot_every == 0 and epoch + 1 < config.epochs:
            save_checkpoint(snap, net, latents.detach().numpy(), meta_now(epoch + 1), extra=_adam_state(opt))
            log(f"epoch {epoch + 1}/{config.epochs}: loss {terms['total']:.4g}, "
                f"data RMSE {terms['data_rmse_mm']:.3f} mm (snapshot {snap.name})")
    bar.close()
    final = meta_now(config.epochs)
    path = save_checkpoint(out, net, latents.detach().numpy(), final)
    snap.unlink(missing_ok=True)
    snap.with_suffix(".json").unlink(missing_ok=True)
    log(f"wrote {path}: {final['train_seconds']:.0f} s, final losses {terms}")
    return path


def _samples_of(args: tuple[str, int, int, int]) -> dict[str, np.ndarray]:
    from shapeuq.datasets import cohort

    shape_id, seed, near, uniform = args
    return cohort.training_samples(shape_id, seed=seed, n_near=near, n_uniform=uniform)


def cohort_samples(config: TrainConfig, cohort_seed: int = 0, jobs: int = 2
                   ) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
    """The cohort's training samples (built in `jobs` processes if not cached) and the cohort's description."""
    from concurrent.futures import ProcessPoolExecutor

    from shapeuq.datasets import cohort

    ids = list(cohort.shape_ids("train", cohort_seed))
    if config.max_shapes:
        ids = ids[: config.max_shapes]
    jobs_args = [(i, cohort_seed, config.samples_near, config.samples_uniform) for i in ids]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            samples = list(pool.map(_samples_of, jobs_args))
    else:
        samples = [_samples_of(t) for t in jobs_args]
    info = {"ids": ids, "seed": cohort_seed, "version": cohort.COHORT_VERSION,
            "samples_near": config.samples_near, "samples_uniform": config.samples_uniform}
    return samples, {"cohort": info}


def train_atlas(profile: str = "default", out: str | Path | None = None, seed: int = 0, resume: bool = True,
                progress: bool = True, threads: int | None = None, jobs: int = 2) -> Path:
    """Train the named profile's atlas on the cohort; write it to `out` (default: the shipped checkpoint)."""
    from shapeuq.methods.deepsdf.atlas import CHECKPOINT_DIR

    if profile not in PROFILES:
        raise ValueError(f"unknown atlas profile {profile!r}; choose one of {', '.join(PROFILES)}")
    config = PROFILES[profile]
    out = Path(out) if out is not None else CHECKPOINT_DIR / f"{profile}.safetensors"
    samples, meta = cohort_samples(config, jobs=jobs)
    if threads:
        torch.set_num_threads(int(threads))
    return train(config, samples, out, seed=seed, resume=resume, progress=progress,
                 meta={**meta, "profile": profile})


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="shapeuq train-atlas",
                                description="Train the DeepSDF shape atlas on the cohort's training hearts; it "
                                            "resumes from the last snapshot unless --no-resume.")
    p.add_argument("--profile", choices=sorted(PROFILES), default="default",
                   help="network size and training length: tiny (seconds, for tests), default (the shipped "
                        "atlas, 64 epochs), paper (the paper's 2000 epochs)")
    p.add_argument("--out", default=None, help="checkpoint file (default: the shipped one for the profile)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial weights, the latents and the batch order (default 0)")
    p.add_argument("--no-resume", action="store_true", help="ignore an existing snapshot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    p.add_argument("--jobs", type=int, default=2, help="processes that build missing cohort samples")
    a = p.parse_args(argv)
    train_atlas(a.profile, a.out, seed=a.seed, resume=not a.no_resume, progress=not a.quiet,
                threads=a.threads, jobs=a.jobs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
