"""The paper's qualitative claims, checked on the published rows (computed, never assumed).

Each check returns a `Finding`: the claim, whether our rows support it, and the numbers behind
it. A check with too few cells says so instead of guessing.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

SAMPLERS = ("laplace", "hmc-pyro", "nuts-pyro", "hmc-numpyro", "nuts-numpyro")
BASELINES = ("spsr", "bssd", "spsr-dist", "bssd-dist")


@dataclass(frozen=True)
class Finding:
    experiment: str
    claim: str
    verdict: str  # "agrees" | "disagrees" | "not enough cells"
    evidence: str

    def markdown(self) -> str:
        return f"- **{self.experiment}** — {self.claim}: **{self.verdict}**. {self.evidence}"


def _ok(rows, experiment):
    return [r for r in rows if r["experiment"] == experiment and r["status"] == "ok" and not r["reference"]]


def _trend(xs, ys) -> tuple[float, float]:
    rho, p = spearmanr(xs, ys)
    return float(rho), float(p)


def sparsity(rows) -> Finding:
    claim = "error and posterior std fall as points are added"
    ok = [r for r in _ok(rows, "sparsity") if "level" in r["scenario_params"]]
    pts = [(r["scenario_params"]["level"], r["metrics"].get("abs_sdf_nodes_mm"), r["metrics"].get("mean_std_mm"))
           for r in ok]
    pts = [p for p in pts if p[1] is not None and p[2] is not None]
    if len({p[0] for p in pts}) < 3:
        return Finding("sparsity", claim, "not enough cells", f"{len(pts)} cells with errors")
    lv, err, std = (np.array(c, float) for c in zip(*pts))
    r_err, _ = _trend(lv, err)
    r_std, _ = _trend(lv, std)
    means = ", ".join(f"{20 * int(v)} pts: {err[lv == v].mean():.2f} mm / {std[lv == v].mean():.2f} mm"
                      for v in np.unique(lv))
    verdict = ("agrees" if max(r_err, r_std) <= -0.3 else
               "partly agrees (weak trend)" if r_err < 0 and r_std < 0 else "disagrees")
    return Finding("sparsity", claim, verdict,
                   f"Spearman rho(points, |SDF| at nodes) = {r_err:.2f}, rho(points, std) = {r_std:.2f}; "
                   f"mean error / std per level: {means}.")


def samplers(rows) -> Finding:
    claim = "Laplace, HMC and NUTS are well calibrated on the MAP/MMSE mesh nodes (ECE < 0.1)"
    ece = defaultdict(list)
    for r in _ok(rows, "samplers"):
        if r["method"] in SAMPLERS and "ece" in r["metrics"]:
            ece[r["method_label"]].append(r["metrics"]["ece"])
    if not ece:
        return Finding("samplers", claim, "not enough cells", "no sampler cell finished")
    means = {m: float(np.mean(v)) for m, v in sorted(ece.items())}
    good = [m for m, v in means.items() if v < 0.1]
    verdict = "agrees" if len(good) == len(means) else ("partly agrees" if good else "disagrees")
    return Finding("samplers", claim, verdict,
                   "mean ECE: " + ", ".join(f"{m} {v:.3f}" for m, v in means.items()) + ".")


def noise(rows) -> Finding:
    claim = "the inferred zeta^2 grows with the injected noise sigma_in, and inferring it improves ECE"
    ok = _ok(rows, "noise")
    inferred = [(r["scenario_params"].get("sigma"), r["metrics"]["zeta2_mean"]) for r in ok
                if "zeta2_mean" in r["metrics"] and r["scenario_params"].get("sigma") is not None]
    if len({s for s, _ in inferred}) < 3:
        return Finding("noise", claim, "not enough cells", f"{len(inferred)} cells with inferred zeta^2")
    s, z = (np.array(c, float) for c in zip(*inferred))
    rho, _ = _trend(s, z)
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


def baselines(rows) -> Finding:
    claim = "the baselines need normals and cannot cover an unobserved chamber"
    base = [r for r in rows if r["method"] in BASELINES]
    if not base:
        return Finding("baselines", claim, "not enough cells", "no baseline cell in the store")
    refused = [r for r in base if r["status"] == "skipped" and "normals" in (r["error"] or "")]
    ok = [r for r in base if r["status"] == "ok"]
    lv_only = [r for r in ok if r["scenario"] in ("lv_only", "sparsity")]
    uncovered = [r for r in lv_only if "cd_rv_endo_mm" not in r["metrics"]]
    parts = [f"{len(refused)} cells without normals were refused before any work"]
    if lv_only:
        parts.append(f"{len(uncovered)}/{len(lv_only)} LV-only cells leave the RV uncovered (no RV metrics)")
    verdict = "agrees" if refused and (not lv_only or len(uncovered) == len(lv_only)) else "disagrees"
    return Finding("baselines", claim, verdict, "; ".join(parts) + ".")


CHECKS = (sparsity, samplers, noise, baselines)


def findings(rows) -> list[Finding]:
    """Every check whose experiment has rows."""
    present = {r["experiment"] for r in rows}
    return [check(rows) for check in CHECKS if check.__name__ in present]
