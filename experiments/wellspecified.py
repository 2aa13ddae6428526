"""`wellspecified`: the control on data from the atlas itself; inference error and model misfit read apart.

Observations come from the model the samplers assume (z* from the atlas's data prior,
s_k = S(x_k, z*) + N(0, zeta^2), truth S(., z*)), so what stays miscalibrated is inference error.
`control_summary` pools the `wellspecified` experiment per method: the coverage of all its
replicates pooled (mean AC(q) over cells, then ECE), the mean single-replicate ECE with its Monte
Carlo floor (`ece_floor`), the ECE near the surfaces and the SBC ranks' uniformity test.
`beside_hearts` puts each sampler's pooled control ECE next to its ECE on the hearts (the
`samplers` experiment's rows of the same method: paper likelihood, noise model, misfit
predictive). `sbc_histograms` draws, per method, the rank histogram of each prior direction pooled
over the replicates, with the uniform expectation and its 99 % binomial band (`uniform_band`).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shapeuq.experiments.base import CAL, Experiment, Presentation, ok_rows, register
from shapeuq.metrics.calibration import LEVELS, ece, level_column
from shapeuq.metrics.control import SBC_BINS, SBC_DIRECTIONS, SBC_DRAWS, expected_coverage_test, sbc_uniformity
from shapeuq.publisher.findings import Finding
from shapeuq.publisher.layout import CALIBRATION_NOTE

EXPERIMENT = "wellspecified"
HEARTS_EXPERIMENT = "samplers"


@dataclass(frozen=True)
class ControlRow:
    method: str
    label: str
    replicates: int
    pooled_ece: float
    mean_ece: float
    floor: float | None
    ece_near: float | None
    ranks: np.ndarray
    sbc_p: float | None
    coverage_excess: float | None = None  # mean over replicates (0 when calibrated)
    coverage_p: float | None = None  # t-test over replicates that it is 0
    direction_ranks: dict[int, np.ndarray] = field(default_factory=dict)  # direction j (1..) -> its ranks over replicates


def _mean(xs) -> float | None:
    xs = [float(x) for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def control_summary(rows: list[dict]) -> list[ControlRow]:
    """One ControlRow per method label of the control experiment (labels in the order they come)."""
    by: dict[str, list[dict]] = defaultdict(list)
    for r in ok_rows(rows, EXPERIMENT):
        if all(level_column(q) in r["metrics"] for q in LEVELS):
            by[r["method_label"]].append(r)
    out = []
    for label, rs in by.items():
        ac = np.array([[r["metrics"][level_column(q)] for q in LEVELS] for r in rs])
        ranks = np.array([r["metrics"][f"sbc_rank_pc{j + 1}"] for r in rs for j in range(SBC_DIRECTIONS)
                          if f"sbc_rank_pc{j + 1}" in r["metrics"]], dtype=int)
        by_direction = {j: np.array([r["metrics"][f"sbc_rank_pc{j}"] for r in rs if f"sbc_rank_pc{j}" in r["metrics"]],
                                    dtype=int) for j in range(1, SBC_DIRECTIONS + 1)}
        excess = [r["metrics"]["coverage_excess"] for r in rs if "coverage_excess" in r["metrics"]]
        coverage = expected_coverage_test(excess) if len(excess) >= 3 else (None, None)
        out.append(ControlRow(
            method=rs[0]["method"], label=label, replicates=len(rs), pooled_ece=ece(ac.mean(axis=0)),
            mean_ece=float(np.mean([r["metrics"]["ece"] for r in rs])),
            floor=_mean(r["metrics"].get("ece_floor") for r in rs), ece_near=_mean(r["metrics"].get("ece_near") for r in rs),
            ranks=ranks, sbc_p=sbc_uniformity(ranks)[1] if len(ranks) else None,
            coverage_excess=coverage[0], coverage_p=coverage[1],
            direction_ranks={j: v for j, v in by_direction.items() if len(v)}))
    return out


def _fmt(x: float | None, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def control_lines(summary: list[ControlRow]) -> list[str]:
    """Markdown: the control table, one row per method."""
    if not summary:
        return []
    lines = ["| method | replicates | pooled ECE | ECE of one replicate | its Monte Carlo floor | ECE near the surfaces "
             "| SBC ranks | SBC p | coverage excess | coverage p |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for c in summary:
        counts = sbc_uniformity(c.ranks)[0].tolist() if len(c.ranks) else []
        lines.append(f"| {c.label} | {c.replicates} | {_fmt(c.pooled_ece)} | {_fmt(c.mean_ece)} | {_fmt(c.floor)} | "
                     f"{_fmt(c.ece_near)} | {counts or '—'} | {_fmt(c.sbc_p, 2)} | {_fmt(c.coverage_excess)} | "
                     f"{_fmt(c.coverage_p, 2)} |")
    lines += ["", "- pooled ECE: ECE of the mean achieved coverage over the replicates (each replicate a heart drawn "
              "from the atlas's data prior); one replicate's ECE cannot fall below its floor (the predictive scored "
              f"against one of its own held-out draws), because all its points share one latent error. SBC: rank of "
              f"z* among {SBC_DRAWS} thinned draws along the training latents' {SBC_DIRECTIONS} leading principal "
              f"directions (docs/metrics.md), counted in {SBC_BINS} bins; p: chi-square test of uniformity (small p: "
              "the posterior is too narrow, too wide or shifted). Coverage excess: mean over replicates of the "
              "truth's rank distance from the predictive's centre against its exact expectation (> 0 too wide, "
              "< 0 too narrow); p: t-test over the replicates that it is 0."]
    return lines


def beside_hearts(rows: list[dict], summary: list[ControlRow]) -> list[str]:
    """Markdown: each control method's pooled control ECE next to its ECE on the hearts (samplers rows)."""
    hearts: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in ok_rows(rows, HEARTS_EXPERIMENT):
        if "ece" in r["metrics"]:
            hearts[r["method"]][r["method_label"]].append(r["metrics"]["ece"])
    if not summary or not hearts:
        return []
    lines = ["| method | control: pooled ECE | on the hearts: ECE (mean over hearts), per configuration |",
             "|---|---:|---|"]
    for c in summary:
        confs = hearts.get(c.method, {})
        text = "; ".join(f"{label} {np.mean(v):.3f}" for label, v in confs.items()) or "—"
        lines.append(f"| {c.method} | {c.pooled_ece:.3f} | {text} |")
    lines += ["", "- a small control ECE beside a large ECE on the hearts says that the sampler is right and the "
              "atlas misfits the hearts: the spread it reports is the posterior's, not the error's."]
    return lines


SBC_BAND = 0.99  # the band drawn around the uniform expectation of each bin


def binomial_quantile(n: int, p: float, q: float) -> int:
    """The q-quantile of Binomial(n, p): the smallest k with P(X <= k) >= q (exact pmf sums in log space)."""
    if not (0 <= p <= 1 and 0 <= q <= 1) or n < 0:
        raise ValueError(f"binomial_quantile needs n >= 0, p and q in [0, 1]; got n={n}, p={p}, q={q}")
    if p in (0.0, 1.0):
        return 0 if p == 0 else n
    cdf = 0.0
    for k in range(n + 1):
        cdf += math.exp(math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)
                        + k * math.log(p) + (n - k) * math.log1p(-p))
        if cdf >= q * (1 - 1e-12):  # the float sum of the pmf may fall a rounding error short of q
            return k
    return n


def uniform_band(n: int, edges: np.ndarray, n_values: int, level: float = SBC_BAND) -> tuple[np.ndarray, np.ndarray]:
    """Per bin (rank values edges[i]..edges[i+1]-1 of n_values equally likely ones): the central `level`
    interval of its count among n uniform ranks, Binomial(n, width / n_values)."""
    widths = np.diff(np.asarray(edges, dtype=int))
    lo = [binomial_quantile(n, w / n_values, (1 - level) / 2) for w in widths]
    hi = [binomial_quantile(n, w / n_values, (1 + level) / 2) for w in widths]
    return np.array(lo), np.array(hi)


def sbc_histograms(summary: list[ControlRow], fig_dir: Path) -> list[Path]:
    """Per method, `wellspecified_sbc_<label>.png`: one panel per prior direction with the ranks of z*
    over the replicates in SBC_BINS bins, the uniform expectation and its 99 % binomial band."""
    from shapeuq.publisher.figures import pyplot, save_figure, slug

    made = []
    edges = np.linspace(0, SBC_DRAWS + 1, SBC_BINS + 1).round().astype(int)
    for c in summary:
        if not c.direction_ranks:
            continue
        plt = pyplot()
        cols = min(4, len(c.direction_ranks))
        nrows = -(-len(c.direction_ranks) // cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(2.5 * cols, 2.2 * nrows + 0.7), sharey=True, squeeze=False)
        for ax, (j, ranks) in zip(axes.ravel(), c.direction_ranks.items()):
            counts, p = sbc_uniformity(ranks)
            lo, hi = uniform_band(len(ranks), edges, SBC_DRAWS + 1)
            mid = np.arange(len(counts))
            ax.fill_between(np.repeat(np.arange(len(counts) + 1) - 0.5, 2)[1:-1], np.repeat(lo, 2), np.repeat(hi, 2),
                            color="0.85", lw=0, zorder=0, label=f"{SBC_BAND:.0%} band")
            expected = len(ranks) * np.diff(edges) / (SBC_DRAWS + 1)
            ax.step(np.arange(len(counts) + 1) - 0.5, np.r_[expected, expected[-1]], where="post", color="0.35", lw=1,
                    label="uniform")
            ax.bar(mid, counts, color="tab:blue", width=0.8, zorder=2)
            ax.set_xticks([0, len(counts) - 1], [f"{edges[0]}-{edges[1] - 1}", f"{edges[-2]}-{edges[-1] - 1}"])
            ax.set(xlim=(-0.6, len(counts) - 0.4), ylim=(0, max(hi.max(), counts.max()) * 1.15 + 0.2),
                   title=f"direction {j}: n = {len(ranks)}, p = {p:.2f}")
            ax.title.set_fontsize(8)
        for ax in axes[:, 0]:
            ax.set_ylabel("replicates per bin")
        for ax in axes[-1]:
            ax.set_xlabel(f"rank of z* (0..{SBC_DRAWS})", fontsize=8)
        axes[0][0].legend(fontsize=6.5, loc="upper left")
        for extra in axes.ravel()[len(c.direction_ranks):]:
            extra.set_visible(False)
        made.append(save_figure(fig, fig_dir / f"{EXPERIMENT}_sbc_{slug(c.label)}.png",
                                f"{c.label}: SBC ranks of z* along the prior's leading directions, "
                                f"{c.replicates} replicates\n(line: uniform expectation; grey: its {SBC_BAND:.0%} "
                                "binomial band per bin; p: chi-square test of uniformity)"))
    return made


def add_to_tables(rows: list[dict], tables: dict, fig_dir: Path | None, store=None) -> list[Path]:
    """The control experiment's `extras`: its pooled scores under its own table, the control beside
    the hearts under the samplers' table, and the SBC rank histograms."""
    summary = control_summary(rows)
    if not summary:
        return []
    if EXPERIMENT in tables:
        tables[EXPERIMENT].extra.extend(["### Pooled over the replicates", ""] + control_lines(summary))
    beside = beside_hearts(rows, summary)
    if beside and HEARTS_EXPERIMENT in tables:
        tables[HEARTS_EXPERIMENT].extra.extend(["", "### Inference error or model misfit? The control beside the hearts", ""]
                                               + beside)
    return sbc_histograms(summary, fig_dir) if fig_dir is not None else []


CONTROL_ECE, CONTROL_REPLICATES = 0.03, 6


def wellspecified_finding(rows) -> Finding:
    """Every sampler's coverage pooled over enough replicates of the control is calibrated."""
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


WELLSPECIFIED = register(Experiment(
    name=EXPERIMENT,
    description=("control: observations from the atlas itself (z* from the data prior, s_k = S(x_k, z*) + "
                 "N(0, zeta^2), truth S(., z*)); what remains miscalibrated is inference error, not misfit"),
    metrics=("calibration", "near_surface", "control", "localisation", "sampling", "cost"),
    metric_options={"calibration": CAL, "localisation": CAL, "control": CAL},
    show=Presentation(
        "Well-specified control: data from the atlas itself",
        ("ece", "ece_floor", "ece_near", "crps_mm", "mean_std_mm", "spearman_std_err", "rhat_max", "ess_bulk_mean",
         "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, "Truth S(., z*) with z* drawn from the atlas's data prior; observations "
                           "s_k = S(x_k, z*) + N(0, 4 mm^2) at 100 points on its four surfaces; ordinary likelihood "
                           "with the true zeta^2. ece_floor: the ECE the predictive gets against one of its own "
                           "held-out draws (what one replicate's ECE cannot go below); ece_near: at points within "
                           "2 mm of the true surfaces."),
        "Observations generated by the model the samplers assume: what stays miscalibrated is inference error.",
        findings=(wellspecified_finding,),
        extras=(add_to_tables,),
        compare_to="nuts-numpyro"),
))
