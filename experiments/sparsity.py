"""`sparsity` (the paper's Fig. 1): NUTS from 20 l LV points in the lower l/5 of the y-range.

Its figure draws the per-node error and std per sparsity level; its finding checks that both fall
as points are added.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Callable

import numpy as np

from shapeuq.experiments.base import MESH, SCORING, Experiment, Presentation, ok_rows, register, trend
from shapeuq.publisher.figures import pyplot, row_label, save_figure
from shapeuq.publisher.findings import Finding
from shapeuq.publisher.layout import CALIBRATION_NOTE, GEOMETRY_NOTE


def sparsity_boxplots(rows: list[dict], out: Path, load: Callable[[str], dict]) -> Path | None:
    """The paper's Fig. 1: per sparsity level and method, boxplots of per-node |true SDF| and
    per-node std, with each heart's median joined across the levels (the within-heart trend that
    pooling the hearts' nodes hides)."""
    err, std = defaultdict(list), defaultdict(list)  # (method, level) -> [(heart, array)]
    for r in rows:
        level = r.get("scenario_params", {}).get("level")
        arrays = r.get("artifacts", {})
        if level is None or "node_abs_sdf" not in arrays:
            continue
        err[row_label(r), level].append((r["shape"], load(arrays["node_abs_sdf"])))
        if "node_std" in arrays:
            std[row_label(r), level].append((r["shape"], load(arrays["node_std"])))
    if not err:
        return None
    plt = pyplot()
    methods = sorted({m for m, _ in err})
    levels = sorted({lv for _, lv in err})
    fig, axes = plt.subplots(len(methods), 2, figsize=(8.6, 3.3 * len(methods)), squeeze=False)
    for row_axes, m in zip(axes, methods):
        for ax, data, name in ((row_axes[0], err, "|true SDF| at MMSE mesh nodes [mm]"),
                               (row_axes[1], std, "posterior std of the SDF [mm]")):
            pos = np.arange(1, len(levels) + 1)
            vals = [np.concatenate([a for _, a in data[m, lv]]) if data.get((m, lv)) else np.array([np.nan])
                    for lv in levels]
            ax.boxplot(vals, positions=pos, tick_labels=[f"{20 * int(lv)} pts" for lv in levels], showfliers=False)
            hearts = sorted({h for lv in levels for h, _ in data.get((m, lv), [])})
            for h in hearts:
                med = [next((float(np.median(a)) for hh, a in data.get((m, lv), []) if hh == h), np.nan)
                       for lv in levels]
                ax.plot(pos, med, "-", lw=0.8, alpha=0.6, marker=".", ms=3)
            ax.set(ylabel=name, xlabel="observed LV points (lower l/5 of the y-range)", title=m)
    return save_figure(fig, out, "sparsity: error and uncertainty against the number of points "
                                 "(lines: per-heart medians)")


def error_std_boxplots(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_boxplots.png`: node error and std per sparsity level (Fig. 1)."""
    return sparsity_boxplots(rows, out_dir / f"{experiment}_boxplots.png", load)


def sparsity_finding(rows) -> Finding:
    """Error and posterior std fall as points are added (Spearman over the levels, per method)."""
    claim = "error and posterior std fall as points are added"
    by_label = defaultdict(list)
    for r in ok_rows(rows, "sparsity"):
        m = r["metrics"]
        if "level" in r["scenario_params"] and m.get("abs_sdf_nodes_mm") is not None and m.get("mean_std_mm") is not None:
            by_label[r["method_label"]].append((r["scenario_params"]["level"], m["abs_sdf_nodes_mm"], m["mean_std_mm"]))
    by_label = {k: v for k, v in by_label.items() if len({p[0] for p in v}) >= 3}
    if not by_label:
        return Finding("sparsity", claim, "not enough cells", "fewer than 3 sparsity levels with errors")
    parts, verdicts = [], []
    for label, pts in by_label.items():
        lv, err, std = (np.array(c, float) for c in zip(*pts))
        r_err, _ = trend(lv, err)
        r_std, _ = trend(lv, std)
        means = ", ".join(f"{20 * int(v)} pts: {err[lv == v].mean():.2f} / {std[lv == v].mean():.2f} mm"
                          for v in np.unique(lv))
        verdicts.append("agrees" if max(r_err, r_std) <= -0.3 else
                        "partly agrees (weak trend)" if r_err < 0 and r_std < 0 else "disagrees")
        parts.append(f"{label}: Spearman rho(points, |SDF| at nodes) = {r_err:.2f}, rho(points, std) = {r_std:.2f} "
                     f"(mean error / std per level: {means})")
    verdict = verdicts[0] if len(set(verdicts)) == 1 else "partly agrees"
    return Finding("sparsity", claim, verdict, "; ".join(parts) + ".")


SPARSITY = register(Experiment(
    name="sparsity",
    description="Fig. 1: NUTS from 20 l LV points in the lower l/5 of the y-range; error and std at MMSE nodes",
    metrics=("geometry", "calibration", "calibration_truth", "localisation", "node_errors", "sampling", "cost"),
    metric_options={**SCORING, "node_errors": MESH},
    show=Presentation(
        "Sparsity (the paper's Fig. 1)",
        ("abs_sdf_nodes_mm", "node_abs_sdf_median_mm", "node_std_median_mm", "mean_std_mm", "cd_mm", "ece",
         "crps_mm", "runtime_s"),
        "abs_sdf_nodes_mm", (GEOMETRY_NOTE, CALIBRATION_NOTE),
        "NUTS from 20 l LV points in the lower l/5 of the y-range (l = 1..5); MMSE mesh nodes.",
        figures=(error_std_boxplots,),
        findings=(sparsity_finding,),
        compare_to="nuts-numpyro"),
))
