"""`noise` (the paper's Fig. 5): 100 LV points with injected noise; zeta^2 fixed or sampled jointly."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from shapeuq.experiments.base import SCORING, Experiment, Presentation, ok_rows, register, trend
from shapeuq.publisher.figures import ac_boxplots_by_condition, pyplot, row_label, save_figure
from shapeuq.publisher.findings import Finding
from shapeuq.publisher.layout import CALIBRATION_NOTE


def noise_scatter(rows: list[dict], out: Path) -> Path | None:
    """The paper's Fig. 5 (left): inferred zeta^2 against the injected noise sigma_in."""
    pts = [(r["scenario_params"].get("sigma"), r["metrics"].get("zeta2_mean"), row_label(r)) for r in rows
           if r["metrics"].get("zeta2_mean") is not None and r.get("scenario_params", {}).get("sigma") is not None]
    if not pts:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.4, 3.6))
    for m in sorted({p[2] for p in pts}):
        s = np.array([p[0] for p in pts if p[2] == m], float)
        z = np.array([p[1] for p in pts if p[2] == m], float)
        ax.scatter(s, z, s=14, label=m, alpha=0.8)
    grid = np.linspace(0, max(p[0] for p in pts) * 1.05 + 1e-9, 50)
    ax.plot(grid, grid ** 2, "k--", lw=1, label=r"$\zeta^2=\sigma_{in}^2$")
    ax.set(xlabel=r"injected noise $\sigma_{in}$ [mm]", ylabel=r"posterior mean of $\zeta^2$ [mm$^2$]",
           title="noise inference")
    ax.legend(fontsize=7)
    return save_figure(fig, out)


def zeta2_scatter(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_zeta2.png`: inferred zeta^2 against the injected noise (Fig. 5)."""
    return noise_scatter(rows, out_dir / f"{experiment}_zeta2.png")


def noise_finding(rows) -> Finding:
    """The inferred zeta^2 grows with sigma_in, and inferring it improves the ECE."""
    claim = "the inferred zeta^2 grows with the injected noise sigma_in, and inferring it improves ECE"
    ok = ok_rows(rows, "noise")
    inferred = [(r["scenario_params"].get("sigma"), r["metrics"]["zeta2_mean"]) for r in ok
                if "zeta2_mean" in r["metrics"] and r["scenario_params"].get("sigma") is not None]
    if len({s for s, _ in inferred}) < 3:
        return Finding("noise", claim, "not enough cells", f"{len(inferred)} cells with inferred zeta^2")
    s, z = (np.array(c, float) for c in zip(*inferred))
    rho, _ = trend(s, z)
    by_label = defaultdict(lambda: ([], []))  # label -> (ECE of fixed-zeta^2 cells, ECE of inferred ones)
    for r in ok:
        if "ece" in r["metrics"]:
            by_label[r["method_label"]]["zeta2_mean" in r["metrics"]].append(r["metrics"]["ece"])
    fixed = [e for f, _ in by_label.values() for e in f]
    infer = {label: float(np.mean(i)) for label, (_, i) in sorted(by_label.items()) if i}
    ece_txt = ("; mean ECE with zeta^2 fixed " + f"{np.mean(fixed):.3f}, inferred: "
               + ", ".join(f"{label} {v:.3f}" for label, v in infer.items())) if fixed and infer else ""
    better = bool(fixed and infer and min(infer.values()) < np.mean(fixed))
    verdict = "agrees" if rho > 0.5 and better else ("partly agrees" if rho > 0.5 or better else "disagrees")
    per = ", ".join(f"sigma_in {v:g}: {z[s == v].mean():.2f}" for v in np.unique(s))
    return Finding("noise", claim, verdict, f"Spearman rho(sigma_in, zeta^2) = {rho:.2f} ({per} mm^2){ece_txt}.")


NOISE = register(Experiment(
    name="noise",
    description="Fig. 5: 100 LV points with injected noise; zeta^2 fixed or sampled jointly (prior U(0, 10))",
    metrics=("calibration", "calibration_truth", "localisation", "geometry", "noise", "sampling", "cost"),
    metric_options=SCORING,
    show=Presentation(
        "Noise (the paper's Fig. 5)",
        ("zeta2_mean", "ece", "crps_mm", "mean_std_mm", "cd_mm", "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, "zeta2_mean: posterior mean of the noise variance zeta^2 (prior U(0, 10) mm^2) when it "
                           "is sampled jointly with the latent code."),
        "100 LV points with injected noise sigma_in along the normal; zeta^2 fixed or inferred.",
        figures=(ac_boxplots_by_condition, zeta2_scatter),
        findings=(noise_finding,),
        compare_to="nuts-numpyro (zeta2 inferred)"),
))
