"""The paper's figures, drawn from store rows (matplotlib, PNG).

Each function takes the `ok` rows of one experiment (dicts as the results store returns them)
and writes one PNG; it returns the path, or None when the rows hold nothing to draw.
"""

from __future__ import annotations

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


def calibration_curves(rows: list[dict], out: Path, title: str) -> Path | None:
    """AC(q) against q per method (mean over cells), with the ideal diagonal."""
    groups = {m: _ac_matrix(rs) for m, rs in _by_method(rows).items()}
    groups = {m: a for m, a in groups.items() if len(a)}
    if not groups:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="ideal")
    reference = {_label(r) for r in rows if r.get("reference")}
    colours = plt.get_cmap("tab20").colors  # one colour per curve (tab10 repeats after ten)
    for i, (m, a) in enumerate(groups.items()):
        ax.plot(LEVELS, np.nanmean(a, axis=0), marker="o", ms=3, lw=1.3, color=colours[i % len(colours)],
                ls=":" if m in reference else "-", label=f"{m} (n={len(a)})")
    ax.set(xlabel="nominal level q", ylabel="achieved coverage AC(q)", xlim=(0, 1.02), ylim=(0, 1.02),
           title=f"{title}: calibration")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def ac_boxplots(rows: list[dict], out: Path, title: str) -> Path | None:
    """The paper's Fig. 2/4/5 panel: per method, boxplots of AC at each level, and ECE mean +- std."""
    groups = {m: (_ac_matrix(rs), [r["metrics"]["ece"] for r in rs if "ece" in r["metrics"]])
              for m, rs in _by_method(rows).items()}
    groups = {m: g for m, g in groups.items() if len(g[0])}
    if not groups:
        return None
    plt = _plt()
    n = len(groups)
    fig, axes = plt.subplots(1, n + 1, figsize=(2.9 * n + 3.2, 3.3), squeeze=False)
    for ax, (m, (a, _)) in zip(axes[0], groups.items()):
        ax.boxplot([a[:, j] for j in range(a.shape[1])], positions=LEVELS, widths=0.03, manage_ticks=False,
                   flierprops={"markersize": 2})
        ax.plot([0, 1], [0, 1], "r--", lw=1)
        ax.set(title=m, xlabel="q", xlim=(0, 1.04), ylim=(0, 1.04))
    axes[0][0].set_ylabel("AC(q)")
    ax = axes[0][n]
    names = list(groups)
    eces = [np.asarray(groups[m][1], float) for m in names]
    ax.errorbar(range(n), [e.mean() if len(e) else np.nan for e in eces],
                yerr=[e.std() if len(e) > 1 else 0 for e in eces], fmt="o", capsize=4)
    ax.set_xticks(range(n), names, rotation=35, ha="right", fontsize=7)
    ax.set(title="ECE (mean ± std)", ylabel="ECE")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def sparsity_boxplots(rows: list[dict], out: Path, load: Callable[[str], dict]) -> Path | None:
    """The paper's Fig. 1: per sparsity level, boxplots of per-node |true SDF| and per-node std."""
    err, std = defaultdict(list), defaultdict(list)
    for r in rows:
        level = r.get("scenario_params", {}).get("level")
        arrays = r.get("artifacts", {})
        if level is None or "node_abs_sdf" not in arrays:
            continue
        err[level].append(load(arrays["node_abs_sdf"]))
        if "node_std" in arrays:
            std[level].append(load(arrays["node_std"]))
    if not err:
        return None
    plt = _plt()
    levels = sorted(err)
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.3))
    for ax, data, name in ((axes[0], err, "|true SDF| at MMSE mesh nodes [mm]"),
                           (axes[1], std, "posterior std of the SDF [mm]")):
        vals = [np.concatenate(data[lv]) if data.get(lv) else np.array([np.nan]) for lv in levels]
        ax.boxplot(vals, tick_labels=[f"{20 * int(lv)} pts" for lv in levels], showfliers=False)
        ax.set(ylabel=name, xlabel="observed LV points (lower l/5 of the y-range)")
    fig.suptitle("sparsity: error and uncertainty against the number of points")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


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
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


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
