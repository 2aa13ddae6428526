"""`cost` (the paper's Table I): one chain, 50 warm-up, 50/100/500 samples; ESS, wall time, gradients."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from shapeuq.experiments.base import Experiment, Presentation, register
from shapeuq.experiments.reference_runs import reference_extras
from shapeuq.publisher.figures import pyplot, save_figure
from shapeuq.publisher.paired import summary


COST_COLUMNS = (("ess_per_s", "bulk ESS per second"), ("runtime_s", "wall time of fit() [s]"),
                ("grad_evals", "gradient evaluations"))


def _value(row: dict, column: str) -> float | None:
    v = row["metrics"].get(column, row.get("runtime_s") if column == "runtime_s" else None)
    return None if v is None or not np.isfinite(v) else float(v)


def cost_points(rows: list[dict]) -> dict[str, dict[str, list[tuple]]]:
    """method -> column -> [(samples or None, Summary)]: per number of samples, the mean of the heart
    means and the tables' 95 % hierarchical bootstrap interval (hearts, then repetitions; none from one cell)."""
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        cells[r["method"], (r.get("params") or {}).get("samples")].append(r)
    out: dict[str, dict[str, list[tuple]]] = defaultdict(lambda: defaultdict(list))
    for (method, samples), rs in sorted(cells.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0)):
        for col, _ in COST_COLUMNS:
            keep = [(v, r.get("shape", "")) for r in rs if (v := _value(r, col)) is not None]
            if keep:
                out[method][col].append((samples, summary([v for v, _ in keep], [h for _, h in keep])))
    return out


def _log_axis(axis, values) -> None:
    """A log axis labelled in plain numbers: ticks at 1, 2, 5 x 10^k (or at the given values), no minor labels."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter, NullLocator

    plain = FuncFormatter(lambda v, _: f"{v:,.0f}" if v >= 10 else f"{v:g}")
    if values is not None:
        axis.set_major_locator(FixedLocator(sorted(set(values))))
    else:
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(plain)
    axis.set_minor_locator(NullLocator())
    axis.set_minor_formatter(NullFormatter())


def cost_figure(rows: list[dict], out: Path) -> Path | None:
    """The paper's Table I as a picture: ESS/s, wall time and gradient evaluations against the
    number of samples, one line per sampler (methods without a `samples` parameter as a dashed level),
    each point the mean over hearts with the tables' 95 % hierarchical bootstrap interval."""
    pts = cost_points(rows)
    if not any(pts[m].get("ess_per_s") for m in pts):
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.9))
    colours = plt.get_cmap("tab10").colors
    xs = sorted({s for m in pts for c in pts[m].values() for s, _ in c if s is not None})
    intervals = 0
    for i, m in enumerate(sorted(pts)):
        c = colours[i % len(colours)]
        for ax, (col, _) in zip(axes, COST_COLUMNS):
            xy = [(s, v) for s, v in pts[m].get(col, []) if s is not None]
            flat = [v for s, v in pts[m].get(col, []) if s is None]
            if xy:
                x = [s for s, _ in xy]
                y = np.array([v.mean for _, v in xy])
                lo = np.array([v.lo if np.isfinite(v.lo) else v.mean for _, v in xy])
                hi = np.array([v.hi if np.isfinite(v.hi) else v.mean for _, v in xy])
                intervals += int(np.sum(hi > lo))
                ax.errorbar(x, y, yerr=[y - lo, hi - y] if np.any(hi > lo) else None, marker="o", ms=4, capsize=3,
                            color=c, ls="-" if len(xy) > 1 else "none", label=m)
            elif flat:
                ax.axhline(flat[0].mean, color=c, ls="--", lw=1, label=f"{m} (no samples parameter)")
                if np.isfinite(flat[0].lo):
                    ax.axhspan(flat[0].lo, flat[0].hi, color=c, alpha=0.15, lw=0)
    for ax, (_, name) in zip(axes, COST_COLUMNS):
        ax.set(xscale="log", yscale="log", xlabel="posterior samples per chain (log scale)",
               ylabel=f"{name} (log scale)")
        _log_axis(ax.xaxis, xs or None)
        _log_axis(ax.yaxis, None)
        ax.grid(True, which="major", alpha=0.3)
    axes[0].legend(fontsize=7)
    hearts = len({r.get("shape", "") for r in rows})
    bars = ("bars: the tables' 95 % hierarchical bootstrap interval over hearts, then repetitions" if intervals else
            f"no interval: one cell per point ({hearts} heart{'s' if hearts != 1 else ''})")
    return save_figure(fig, out, "cost: effective samples per second, wall time and gradient evaluations "
                                 f"(one CPU thread)\npoints: mean over hearts; {bars}")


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
        None,
        ("One chain, 50 warm-up steps, 50/100/500 samples; one CPU thread per cell (the paper used a GPU). "
         "ESS: ArviZ bulk ESS (rank-normalised), mean over the latent dimensions; ArviZ caps it at N log10 N "
         "(N draws), and ess_bulk_at_cap is the fraction of dimensions at that cap, where ESS says only "
         "'at least'. One chain cannot be checked for convergence (no R-hat).",
         "Not ranked: an MCMC ESS counts effective draws of the posterior itself, Laplace's counts independent "
         "draws of its Gaussian-mixture approximation, so ESS per second does not compare them; what does is "
         "the accuracy each row reaches against a reference run of the same posterior in its wall time (the "
         "accuracy table below, where a reference is cached).",),
        "Effective sample size, wall time and gradient evaluations per sampler and engine.",
        figures=(ess_and_cost,), extras=(reference_extras("cost"),)),
))
