"""The paper's figures, drawn from store rows (matplotlib, PNG).

Each function takes the `ok` rows of one experiment (dicts as the results store returns them)
and writes one PNG; it returns the path, or None when the rows hold nothing to draw. Rows of
different conditions (scenario labels: sparsity levels, noise levels, normals sources) are never
pooled: `per_condition` draws one figure per condition, as the tables keep one row per condition.
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path
from typing import Callable

import numpy as np

LEVELS = np.round(np.arange(1, 21) * 0.05, 2)
AC_COLUMNS = [f"ac_q{int(round(q * 100)):02d}" for q in LEVELS]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 110, "font.size": 9, "axes.grid": True, "grid.alpha": 0.3})
    return plt


def _save(fig, out: Path, title: str | None = None) -> Path:
    """Title the figure (if given), lay it out, write it to `out` and free it; returns `out`."""
    if title is not None:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out


def _label(row: dict) -> str:
    return row.get("method_label") or row["method"]


def _by_method(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        out[_label(r)].append(r)
    return dict(sorted(out.items()))


def _ac_matrix(rows: list[dict]) -> np.ndarray:
    """(cells, 20) achieved coverage; rows without calibration columns are skipped."""
    mats = [[r["metrics"].get(c, np.nan) for c in AC_COLUMNS] for r in rows
            if all(c in r["metrics"] for c in AC_COLUMNS)]
    return np.asarray(mats, dtype=float).reshape(-1, len(AC_COLUMNS))


def conditions(rows: list[dict]) -> dict[str, list[dict]]:
    """Rows split by scenario label (one condition each: a sparsity level, a noise level, a normals
    source), in the order the rows come; figures draw one condition at a time, as the tables do."""
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r.get("scenario_label") or r["scenario"], []).append(r)
    return out


def slug(text: str) -> str:
    """A file-name-safe form of a scenario label, e.g. 'surface_points[normals=oracle]' -> 'normals-oracle'."""
    inner = text[text.index("[") + 1: text.rindex("]")] if "[" in text and text.endswith("]") else text
    return re.sub(r"[^A-Za-z0-9.]+", "-", inner).strip("-").lower() or "all"


def per_condition(rows: list[dict], out_dir: Path, stem: str, draw, *args) -> list[Path]:
    """Call draw(rows_of_condition, path, condition, *args) once per condition; one file each
    (`{stem}.png` when there is one condition, `{stem}_{slug}.png` otherwise)."""
    groups = conditions(rows)
    made = []
    for cond, rs in groups.items():
        path = out_dir / (f"{stem}.png" if len(groups) == 1 else f"{stem}_{slug(cond)}.png")
        made.append(draw(rs, path, cond, *args))
    return [p for p in made if p is not None]


def _heart_means(a: np.ndarray, hearts: list[str]) -> np.ndarray:
    """(hearts, levels): each heart's mean AC over its repetitions."""
    hs = np.asarray(hearts)
    return np.stack([np.nanmean(a[hs == h], axis=0) for h in dict.fromkeys(hearts)])


def reliability(rows: list[dict]) -> dict[str, np.ndarray]:
    """method label -> (hearts, 20) achieved coverage per heart (mean over its repetitions)."""
    groups = {}
    for m, rs in _by_method(rows).items():
        rs = [r for r in rs if all(c in r["metrics"] for c in AC_COLUMNS)]
        if rs:
            groups[m] = _heart_means(_ac_matrix(rs), [r["shape"] for r in rs])
    return groups


def calibration_curves(rows: list[dict], out: Path, title: str, max_cols: int = 3) -> Path | None:
    """Reliability diagrams, one panel per condition (never pooled): AC(q) against q per method
    (mean over hearts), with a band over the hearts (the range of the per-heart curves) and the
    ideal diagonal; colours follow the method across panels."""
    panels = {c: reliability(rs) for c, rs in conditions(rows).items()}
    panels = {c: g for c, g in panels.items() if g}
    if not panels:
        return None
    plt = _plt()
    cols = min(len(panels), max_cols)
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.0 * cols, 4.6 * nrows), squeeze=False)
    reference = {_label(r) for r in rows if r.get("reference")}
    colours = plt.get_cmap("tab20").colors  # one colour per method (tab10 repeats after ten)
    methods = list(dict.fromkeys(m for g in panels.values() for m in g))
    for ax, (cond, groups) in zip(axes.ravel(), panels.items()):
        ax.plot([0, 1], [0, 1], "k--", lw=1, label="ideal")
        for m, h in groups.items():
            c = colours[methods.index(m) % len(colours)]
            ax.plot(LEVELS, h.mean(axis=0), marker="o", ms=3, lw=1.3, color=c,
                    ls=":" if m in reference else "-", label=f"{m} ({len(h)} hearts)")
            if len(h) > 1:
                ax.fill_between(LEVELS, h.min(axis=0), h.max(axis=0), color=c, alpha=0.15, lw=0)
        ax.set(xlabel="nominal level q", ylabel="achieved coverage AC(q)", xlim=(0, 1.02), ylim=(0, 1.02),
               title=cond)
        ax.legend(fontsize=6.5, loc="upper left")
    for extra in axes.ravel()[len(panels):]:
        extra.set_visible(False)
    return _save(fig, out, f"{title}: reliability per condition (band: range over hearts)")


def ac_boxplots(rows: list[dict], out: Path, title: str, max_cols: int = 5) -> Path | None:
    """The paper's Fig. 2/4/5 panel of one condition: per method, boxplots of AC at each level
    (a grid of at most `max_cols` columns), and ECE mean +- std."""
    groups = {m: (_ac_matrix(rs), [r["metrics"]["ece"] for r in rs if "ece" in r["metrics"]])
              for m, rs in _by_method(rows).items()}
    groups = {m: g for m, g in groups.items() if len(g[0])}
    if not groups:
        return None
    plt = _plt()
    n = len(groups)
    cols = min(n + 1, max_cols)
    nrows = -(-(n + 1) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(2.9 * cols, 2.9 * nrows + 0.5), squeeze=False)
    flat = axes.ravel()
    for ax, (m, (a, _)) in zip(flat, groups.items()):
        ax.boxplot([a[:, j] for j in range(a.shape[1])], positions=LEVELS, widths=0.03, manage_ticks=False,
                   flierprops={"markersize": 2})
        ax.plot([0, 1], [0, 1], "r--", lw=1)
        ax.set(title=m, xlabel="q", ylabel="AC(q)", xlim=(0, 1.04), ylim=(0, 1.04))
        ax.title.set_fontsize(8)
    ax = flat[n]
    names = list(groups)
    eces = [np.asarray(groups[m][1], float) for m in names]
    ax.errorbar(range(n), [e.mean() if len(e) else np.nan for e in eces],
                yerr=[e.std() if len(e) > 1 else 0 for e in eces], fmt="o", capsize=4)
    ax.set_xticks(range(n), names, rotation=40, ha="right", fontsize=6)
    ax.set(title="ECE (mean ± std)", ylabel="ECE")
    for extra in flat[n + 1:]:
        extra.set_visible(False)
    return _save(fig, out, title)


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
        err[_label(r), level].append((r["shape"], load(arrays["node_abs_sdf"])))
        if "node_std" in arrays:
            std[_label(r), level].append((r["shape"], load(arrays["node_std"])))
    if not err:
        return None
    plt = _plt()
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
    return _save(fig, out, "sparsity: error and uncertainty against the number of points "
                           "(lines: per-heart medians)")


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
    plt = _plt()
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
    return _save(fig, out, "cost: effective samples per second, wall time and gradient evaluations "
                           "(one CPU thread)")


def noise_scatter(rows: list[dict], out: Path) -> Path | None:
    """The paper's Fig. 5 (left): inferred zeta^2 against the injected noise sigma_in."""
    pts = [(r["scenario_params"].get("sigma"), r["metrics"].get("zeta2_mean"), _label(r)) for r in rows
           if r["metrics"].get("zeta2_mean") is not None and r.get("scenario_params", {}).get("sigma") is not None]
    if not pts:
        return None
    plt = _plt()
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
    return _save(fig, out)


def certainty_slices(rows: list[dict], out: Path, load: Callable[[str], dict], max_panels: int = 4) -> Path | None:
    """The paper's Fig. 3: RV certainty map on a slice, with the true RV contour."""
    with_map = [r for r in rows if "rv_certainty_slice" in r.get("artifacts", {})]
    # sample-based methods first (their maps are graded); one point estimate for contrast
    sampled = [r for r in with_map if r["method"] != "deepsdf-map"]
    point = [r for r in with_map if r["method"] == "deepsdf-map"]
    panels = (sampled[: max_panels - 1] + point[:1]) if sampled else point[:max_panels]
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 3.9), squeeze=False)
    for ax, r in zip(axes[0], panels):
        cert = load(r["artifacts"]["rv_certainty_slice"])
        truth = load(r["artifacts"]["rv_true_sdf_slice"]) if "rv_true_sdf_slice" in r["artifacts"] else None
        ext_y = (load(r["artifacts"]["rv_slice_extent_mm"]) if "rv_slice_extent_mm" in r["artifacts"]
                 else np.array([0, cert.shape[1], 0, cert.shape[0], np.nan]))
        ext = [float(v) for v in ext_y[:4]]
        im = ax.imshow(cert, origin="lower", extent=ext, cmap="magma", vmin=0, vmax=1)
        if truth is not None:
            ax.contour(truth, levels=[0], origin="lower", extent=ext, colors="cyan", linewidths=1)
        ax.set(title=f"{_label(r)}, {r['shape']}\nshort-axis slice y = {ext_y[4]:.0f} mm", xlabel="x [mm]",
               ylabel="z [mm]")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="fraction of samples with |SDF_RV| < h")
    fig.suptitle("RV certainty from LV points only (cyan: true RV endocardium)", y=1.02)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


# --- figures an experiment names in its Presentation: fn(ok_rows, out_dir, experiment, load) ----

def ac_boxplots_by_condition(rows: list[dict], out_dir: Path, experiment: str, load) -> list[Path]:
    """AC boxplots per method, one file per condition (`<experiment>_ac_boxplots[_<condition>].png`)."""
    return per_condition(rows, out_dir, f"{experiment}_ac_boxplots",
                         lambda rs, p, c: ac_boxplots(rs, p, f"{experiment}: {c}"))


def ess_and_cost(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_ess.png`: ESS/s, wall time and gradient evaluations against the draws (Table I)."""
    return cost_figure(rows, out_dir / f"{experiment}_ess.png")


def error_std_boxplots(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_boxplots.png`: node error and std per sparsity level (Fig. 1)."""
    return sparsity_boxplots(rows, out_dir / f"{experiment}_boxplots.png", load)


def zeta2_scatter(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_zeta2.png`: inferred zeta^2 against the injected noise (Fig. 5)."""
    return noise_scatter(rows, out_dir / f"{experiment}_zeta2.png")


def rv_certainty(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_certainty.png`: RV certainty slices against the true RV (Fig. 3)."""
    return certainty_slices(rows, out_dir / f"{experiment}_certainty.png", load)
