"""Choose the atlas's data prior by the held-out likelihood of validation hearts' latents.

`fit_heldout_latents` fits one latent code per held-out heart with the network frozen, on the
heart's DeepSDF training samples (the atlas's own sample sizes) and the training data loss (mean
squared SDF error over the four surfaces, in mm), started from the training latent that fits the
heart best: the codes the auto-decoder would have given those hearts. `select_prior` scores the
candidates of `covariance.py` by the mean log-likelihood of those codes under the Gaussian fitted
to the training latents and `write_prior_file` records the winner, every score, the held-out
codes and the spectrum in `<atlas>.prior.json` beside the checkpoint, which `Atlas.prior("data")`
reads. Command: `python -m shapeuq.methods.deepsdf.prior_fit --atlas default`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from shapeuq.core.digest import file_sha256
from shapeuq.methods.deepsdf.covariance import candidate, heldout_scores
from shapeuq.methods.deepsdf.prior_file import prior_path

FIT_STEPS = 400
FIT_POINTS = 1024  # samples per heart per Adam step (resampled each step, as in training)
FIT_LR = 0.01


def fit_heldout_latents(atlas: Any, shape_ids: list[str], steps: int = FIT_STEPS, points: int = FIT_POINTS,
                        lr: float = FIT_LR, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(latents (H, D) float64, final RMS SDF error (H,) mm) of the held-out hearts (see module doc)."""
    import torch

    from shapeuq.datasets.cohort import training_samples

    cfg = atlas.meta.get("config", {})
    n_near, n_uniform = int(cfg.get("samples_near", 60000)), int(cfg.get("samples_uniform", 6000))
    pools = [training_samples(i, n_near=n_near, n_uniform=n_uniform) for i in shape_ids]
    x = [torch.as_tensor((p["points"] - atlas.center) / atlas.scale, dtype=torch.float32) for p in pools]
    s = [torch.as_tensor(p["sdf"] / atlas.scale, dtype=torch.float32) for p in pools]
    gen = torch.Generator().manual_seed(int(seed))
    train = torch.as_tensor(atlas.training_latents, dtype=torch.float32)
    h, d = len(shape_ids), atlas.latent_dim

    def loss_of(z: torch.Tensor, idx: list[torch.Tensor]) -> torch.Tensor:
        xs = torch.cat([x[i][idx[i]] for i in range(h)])
        zs = torch.repeat_interleave(z, torch.tensor([len(j) for j in idx]), dim=0)
        err = ((atlas.net.forward_pairs(xs, zs) - torch.cat([s[i][idx[i]] for i in range(h)])) * atlas.scale) ** 2
        return torch.stack([e.mean() for e in torch.split(err, [len(j) for j in idx])])  # (H,) mm^2

    with torch.no_grad():  # start each heart at the training code that fits it best
        probe = [torch.randint(len(x[i]), (points,), generator=gen) for i in range(h)]
        start = []
        for i in range(h):
            xs, ss = x[i][probe[i]], s[i][probe[i]]
            errs = [(((atlas.net.forward_pairs(xs, t.expand(len(xs), d)) - ss) * atlas.scale) ** 2).mean()
                    for t in train]
            start.append(train[int(torch.argmin(torch.stack(errs)))])
    z = torch.stack(start).clone().requires_grad_(True)
    opt = torch.optim.Adam([z], lr=lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[int(0.7 * steps), int(0.9 * steps)], gamma=0.25)
    for _ in range(int(steps)):
        idx = [torch.randint(len(x[i]), (points,), generator=gen) for i in range(h)]
        opt.zero_grad(set_to_none=True)
        loss_of(z, idx).sum().backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        idx = [torch.randint(len(x[i]), (8 * points,), generator=gen) for i in range(h)]
        rms = torch.sqrt(loss_of(z, idx)).numpy().astype(np.float64)
    return z.detach().numpy().astype(np.float64), rms


def select_prior(training_latents: np.ndarray, heldout: np.ndarray) -> dict[str, Any]:
    """The winning candidate, every candidate's held-out score and the winner's spectrum."""
    scores = heldout_scores(training_latents, heldout)
    best = scores[0]
    _, cov = candidate(training_latents, best["spec"])
    xc = np.asarray(training_latents, np.float64) - np.mean(training_latents, axis=0)
    return {"choice": best["spec"], "choice_name": best["name"], "candidates": scores,
            "spectrum": sorted(np.linalg.eigvalsh(cov).tolist(), reverse=True),
            "sample_spectrum": sorted(np.linalg.eigvalsh(xc.T @ xc / len(xc)).tolist(), reverse=True)}


def write_prior_file(atlas: Any, heldout_ids: list[str], heldout: np.ndarray, rms: np.ndarray,
                     settings: dict[str, Any]) -> Path:
    """Write `<atlas>.prior.json` (the choice, the scores, the held-out codes, the spectra)."""
    path = Path(atlas.path)
    out = prior_path(path)
    entry = {"atlas_sha256": file_sha256(path), "heldout_ids": list(heldout_ids),
             "heldout_latents": np.asarray(heldout, np.float64).round(8).tolist(),
             "heldout_fit_rms_mm": np.asarray(rms, np.float64).round(6).tolist(), "fit": settings,
             "fitted_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
             **select_prior(atlas.training_latents, heldout)}
    out.write_text(json.dumps(entry, indent=1, sort_keys=True) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    """Fit the validation hearts' latents with an atlas and record its data prior beside it."""
    from shapeuq.datasets.cohort import shape_ids
    from shapeuq.methods.deepsdf.atlas import load_atlas

    ap = argparse.ArgumentParser(prog="prior_fit", description=main.__doc__)
    ap.add_argument("--atlas", default="default", help="atlas name (tiny, default, paper) or checkpoint path")
    ap.add_argument("--split", default="val", help="cohort split of the held-out hearts (default val)")
    ap.add_argument("--steps", type=int, default=FIT_STEPS)
    ap.add_argument("--points", type=int, default=FIT_POINTS)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    atlas = load_atlas(args.atlas)
    ids = shape_ids(args.split)
    t0 = time.perf_counter()
    latents, rms = fit_heldout_latents(atlas, ids, steps=args.steps, points=args.points)
    settings = {"steps": args.steps, "points": args.points, "lr": FIT_LR, "split": args.split,
                "seconds": round(time.perf_counter() - t0, 1)}
    out = write_prior_file(atlas, ids, latents, rms, settings)
    entry = json.loads(out.read_text())
    print(f"{out}: {entry['choice_name']} (held-out fit RMS {np.mean(rms):.3f} mm, {settings['seconds']} s)")
    for c in entry["candidates"]:
        print(f"  {c['name']:>14}  {c['heldout_loglik']:10.2f} nats per heart")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
