"""`cost` (the paper's Table I): one chain, 50 warm-up, 50/100/500 samples; ESS, wall time, gradients."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from shapeuq.experiments.base import Experiment, Presentation, register
from shapeuq.publisher.figures import pyplot, save_figure


def cost_figure(rows: list[dict], out: Path) -> Path | None:
    """The paper's Table I as a picture: ESS/s, wall time and gradient evaluations against the
    number of samples, one line per sampler (methods without a `samples` parameter as a dashed level)."""
    cols = (("ess_per_s", "bulk ESS per second"), ("runtime_s", "wall time of fit() [s]"),
            ("grad_evals", "gradient evaluations"))
    pts = defaultdict(list)  # method -> [(samples, {col: value})]
    for r in rows:
        vals = {c: r["metrics"].get(c, r.get("runtime_s") if c == "runtime_s" else None) for c, _ in cols}
        pts[r["method"]].append((r.get("params", {}).get("samples"), vals))
    if not any(v.get("ess_per_s") is not None for ps in pts.values() for _, v in ps):
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.7))
    colours = plt.get_cmap("tab10").colors
    for i, (m, ps) in enumerate(sorted(pts.items())):
        c = colours[i % len(colours)]
        for ax, (col, name) in zip(axes, cols):
            xy = sorted((s, v[col]) for s, v in ps if s is not None and v.get(col) is not None)
            flat = [v[col] for s, v in ps if s is None and v.get(col) is not None]
            if xy:
                x, y = zip(*xy)
                ax.plot(x, y, marker="o", color=c, label=m)
            elif flat:
                ax.axhline(float(np.mean(flat)), color=c, ls="--", lw=1, label=f"{m} (no samples parameter)")
            ax.set(xlabel="posterior samples per chain", ylabel=name, xscale="log", yscale="log")
    axes[0].legend(fontsize=7)
    return save_figure(fig, out, "cost: effective samples per second, wall time and gradient evaluations "
                                 "(one CPU thread)")


def ess_and_cost(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_ess.png`: ESS/s, wall time and gradient evaluations against the draws (Table I)."""
    return cost_figure(rows, out_dir / f"{experiment}_ess.png")


COST = register(Experiment(
    name="cost",
    description="Table I: one chain, 50 warm-up, 50/100/500 samples; mean ESS, runtime, function evaluations",
    metrics=("sampling", "cost"),
    show=Presentation(
        "Cost (the paper's Table I)",
        ("ess_bulk_mean", "ess_bulk_at_cap", "runtime_s", "grad_evals", "ess_per_s", "ess_per_grad", "warmup_s", "sampling_s",
         "peak_rss_mb"),
        "ess_per_s",
        ("One chain, 50 warm-up steps, 50/100/500 samples; one CPU thread per cell (the paper used a GPU). "
         "ESS: ArviZ bulk ESS (rank-normalised), mean over the latent dimensions; ArviZ caps it at N log10 N "
         "(N draws), and ess_bulk_at_cap is the fraction of dimensions at that cap, where ESS says only "
         "'at least'. One chain cannot be checked for convergence (no R-hat): such cells are not ranked.",),
        "Effective sample size, wall time and gradient evaluations per sampler and engine.",
        figures=(ess_and_cost,),
        compare_to="nuts-numpyro"),
))
