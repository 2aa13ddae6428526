"""The paper's qualitative claims, checked on the published rows (computed, never assumed).

Each check returns a `Finding`: the claim, whether our rows support it, and the numbers behind
it. A check with too few cells says so instead of guessing.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from shapeuq.core.status import Status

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
    return [r for r in rows if r["experiment"] == experiment and r["status"] == Status.OK and not r["reference"]]


def _trend(xs, ys) -> tuple[float, float]:
    rho, p = spearmanr(xs, ys)
    return float(rho), float(p)


def sparsity(rows) -> Finding:
    claim = "error and posterior std fall as points are added"
    by_label = defaultdict(list)
    for r in _ok(rows, "sparsity"):
        m = r["metrics"]
        if "level" in r["scenario_params"] and m.get("abs_sdf_nodes_mm") is not None and m.get("mean_std_mm") is not None:
            by_label[r["method_label"]].append((r["scenario_params"]["level"], m["abs_sdf_nodes_mm"], m["mean_std_mm"]))
    by_label = {k: v for k, v in by_label.items() if len({p[0] for p in v}) >= 3}
    if not by_label:
        return Finding("sparsity", claim, "not enough cells", "fewer than 3 sparsity levels with errors")
    parts, verdicts = [], []
    for label, pts in by_label.items():
        lv, err, std = (np.array(c, float) for c in zip(*pts))
        r_err, _ = _trend(lv, err)
        r_std, _ = _trend(lv, std)
        means = ", ".join(f"{20 * int(v)} pts: {err[lv == v].mean():.2f} / {std[lv == v].mean():.2f} mm"
                          for v in np.unique(lv))
        verdicts.append("agrees" if max(r_err, r_std) <= -0.3 else
                        "partly agrees (weak trend)" if r_err < 0 and r_std < 0 else "disagrees")
        parts.append(f"{label}: Spearman rho(points, |SDF| at nodes) = {r_err:.2f}, rho(points, std) = {r_std:.2f} "
                     f"(mean error / std per level: {means})")
    verdict = verdicts[0] if len(set(verdicts)) == 1 else "partly agrees"
    return Finding("sparsity", claim, verdict, "; ".join(parts) + ".")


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
    refused = [r for r in base if r["status"] == Status.SKIPPED and "normals" in (r["error"] or "")]
    ok = [r for r in base if r["status"] == Status.OK]
    lv_only = [r for r in ok if r["scenario"] in ("lv_only", "sparsity")]
    uncovered = [r for r in lv_only if "cd_rv_endo_mm" not in r["metrics"]]
    parts = [f"{len(refused)} cells without normals were refused before any work"]
    if lv_only:
        parts.append(f"{len(uncovered)}/{len(lv_only)} LV-only cells leave the RV uncovered (no RV metrics)")
    verdict = "agrees" if refused and (not lv_only or len(uncovered) == len(lv_only)) else "disagrees"
    return Finding("baselines", claim, verdict, "; ".join(parts) + ".")


DEEPSDF = (*SAMPLERS, "nuts-numpyro-warm", "deepsdf-map")
# the goals a calibrated and localising UQ method should reach on the healthy hearts
GOAL_ECE, GOAL_SPEARMAN, GOAL_AUSE_SHARE = 0.05, 0.4, 0.5
CONTROL_ECE, CONTROL_REPLICATES = 0.03, 6
OOD_STD_RATIO = 1.5


def wellspecified(rows) -> Finding:
    from shapeuq.leaderboard.control import control_summary

    claim = (f"with data from the atlas itself, every sampler's coverage pooled over >= {CONTROL_REPLICATES} "
             f"replicates is calibrated (ECE <= {CONTROL_ECE})")
    summary = control_summary(rows)
    if not summary:
        return Finding("wellspecified", claim, "not enough cells", "no control cell finished")
    enough = [c for c in summary if c.replicates >= CONTROL_REPLICATES]
    good = [c for c in enough if c.pooled_ece <= CONTROL_ECE]
    verdict = ("not enough cells" if not enough else "agrees" if len(good) == len(summary) else
               "partly agrees" if good else "disagrees")
    text = ", ".join(f"{c.label} {c.pooled_ece:.3f} ({c.replicates} replicates; one replicate {c.mean_ece:.3f}, "
                     f"floor {c.floor:.3f}" + (f", SBC p {c.sbc_p:.2f}" if c.sbc_p is not None else "") + ")"
                     for c in summary if c.floor is not None)
    return Finding("wellspecified", claim, verdict, f"pooled ECE: {text}.")


def _label_means(rows, experiment: str, keep) -> dict[str, dict[str, float]]:
    acc = defaultdict(lambda: defaultdict(list))
    for r in _ok(rows, experiment):
        if keep(r):
            for col in ("ece", "spearman_std_err", "ause", "ause_const", "mean_std_mm", "crps_mm"):
                if r["metrics"].get(col) is not None:
                    acc[r["method_label"]][col].append(r["metrics"][col])
    return {label: {c: float(np.mean(v)) for c, v in cols.items()} for label, cols in acc.items()}


def localisation(rows) -> Finding:
    claim = (f"the best DeepSDF method on the healthy hearts is calibrated (ECE <= {GOAL_ECE}) and says where it "
             f"errs (Spearman(std, |error|) >= {GOAL_SPEARMAN}, AUSE <= {GOAL_AUSE_SHARE:g} x a constant std's)")
    means = _label_means(rows, "samplers", lambda r: r["method"] in DEEPSDF)
    means = {k: v for k, v in means.items() if {"ece", "spearman_std_err", "ause", "ause_const"} <= set(v)}
    if not means:
        return Finding("localisation", claim, "not enough cells", "no DeepSDF sampler cell with localisation scores")

    def meets(v):
        return (v["ece"] <= GOAL_ECE, v["spearman_std_err"] >= GOAL_SPEARMAN,
                v["ause"] <= GOAL_AUSE_SHARE * v["ause_const"])

    best = min(means, key=lambda k: (-sum(meets(means[k])), means[k]["ece"]))
    v = means[best]
    hit = meets(v)
    verdict = "agrees" if all(hit) else ("partly agrees" if any(hit) else "disagrees")
    lead = max(means, key=lambda k: means[k]["spearman_std_err"])
    return Finding("localisation", claim, verdict,
                   f"best: {best}: ECE {v['ece']:.3f}, Spearman {v['spearman_std_err']:.2f}, AUSE {v['ause']:.3f} "
                   f"vs constant std {v['ause_const']:.3f} ({'met' if hit[0] else 'missed'}, "
                   f"{'met' if hit[1] else 'missed'}, {'met' if hit[2] else 'missed'}); highest Spearman: {lead} "
                   f"{means[lead]['spearman_std_err']:.2f}.")


def _healthy(shape_id: str) -> bool:
    """A healthy cohort heart (`datasets.cohort.kind_of`); ids of other datasets count as not healthy."""
    from shapeuq.datasets.cohort import kind_of

    try:
        return kind_of(shape_id) == "healthy"
    except ValueError:
        return False


def ood(rows) -> Finding:
    claim = (f"on pathological hearts the std and the AUSE say that the reconstruction is less reliable "
             f"(mean std >= {OOD_STD_RATIO:g} x that on healthy hearts)")
    healthy = _label_means(rows, "ood", lambda r: _healthy(r["shape"]))
    patho = _label_means(rows, "ood", lambda r: not _healthy(r["shape"]))
    same_observations = {r["scenario_label"] for r in _ok(rows, "ood")}
    for label, means in _label_means(rows, "samplers", lambda r: _healthy(r["shape"])
                                     and r["scenario_label"] in same_observations).items():
        healthy.setdefault(label, means)  # a suite whose ood experiment has no healthy hearts: the samplers' rows
    labels = [k for k in healthy if k in patho and "mean_std_mm" in healthy[k] and "mean_std_mm" in patho[k]]
    if not labels:
        return Finding("ood", claim, "not enough cells", "the ood experiment needs healthy and pathological hearts")
    parts, ok = [], []
    for k in labels:
        h, p = healthy[k], patho[k]
        ratio = p["mean_std_mm"] / max(h["mean_std_mm"], 1e-12)
        ok.append(ratio >= OOD_STD_RATIO)
        crps = (f", CRPS x{p['crps_mm'] / max(h['crps_mm'], 1e-12):.2f}" if "crps_mm" in h and "crps_mm" in p else "")
        ause = (f", AUSE {h['ause']:.3f} -> {p['ause']:.3f}" if "ause" in h and "ause" in p else "")
        parts.append(f"{k}: std {h['mean_std_mm']:.2f} -> {p['mean_std_mm']:.2f} mm (x{ratio:.2f}){crps}{ause}")
    verdict = "agrees" if all(ok) else ("partly agrees" if any(ok) else "disagrees")
    return Finding("ood", claim, verdict, "healthy -> pathological: " + "; ".join(parts) + ".")


def findings(rows) -> list[Finding]:
    """The checks that the experiments with rows declare (their `Presentation.findings`), in row order."""
    from shapeuq.leaderboard.layout import presentation, resolve

    out = []
    for exp in dict.fromkeys(r["experiment"] for r in rows):
        show = presentation(exp)
        out += [resolve(ref)(rows) for ref in (show.findings if show is not None else ())]
    return out
