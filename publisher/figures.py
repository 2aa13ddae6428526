"""The figures every experiment gets, and the helpers the experiments' own figures use (matplotlib, PNG).

Each function takes the `ok` rows of one experiment (dicts as the results store returns them)
and writes one PNG; it returns the path, or None when the rows hold nothing to draw. Rows of
different conditions (scenario labels: sparsity levels, noise levels, normals sources) are never
pooled: `per_condition` draws one figure per condition, as the tables keep one row per condition.
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

import numpy as np

LEVELS = np.round(np.arange(1, 21) * 0.05, 2)
AC_COLUMNS = [f"ac_q{int(round(q * 100)):02d}" for q in LEVELS]


def pyplot():
    """matplotlib.pyplot on the Agg backend with the leaderboard's style."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 110, "font.size": 9, "axes.grid": True, "grid.alpha": 0.3})
    return plt


def save_figure(fig, out: Path, title: str | None = None) -> Path:
    """Title the figure (if given), lay it out, write it to `out` and free it; returns `out`."""
    if title is not None:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out


def row_label(row: dict) -> str:
    return row.get("method_label") or row["method"]


def _by_method(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        out[row_label(r)].append(r)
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


def hearts_band(per_heart: np.ndarray, *, alpha: float = 0.05, n_boot: int = 2000,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise (1 - alpha) percentile-bootstrap interval of the mean curve over hearts: the hearts
    (rows of `per_heart`, one curve each) are resampled with replacement, as `bootstrap_mean` resamples
    a column's cells (same seed, same draws). NaN with fewer than two hearts."""
    h = np.asarray(per_heart, dtype=np.float64)
    if len(h) < 2:
        return np.full(h.shape[1], np.nan), np.full(h.shape[1], np.nan)
    idx = np.random.default_rng(seed).integers(0, len(h), size=(n_boot, len(h)))
    means = h[idx].mean(axis=1)  # (n_boot, levels)
    return np.quantile(means, alpha / 2, axis=0), np.quantile(means, 1 - alpha / 2, axis=0)


def method_family(row: dict) -> str:
    """The panel a row's curve goes in: its registered method (labelled variants together), or one
    panel for the rows that know the truth."""
    return "reference rows" if row.get("reference") else row["method"]


def calibration_curves(rows: list[dict], out: Path, title: str, max_cols: int = 4) -> Path | None:
    """Reliability diagrams, one panel per condition (never pooled) and method family: AC(q) against q
    for each of the family's rows (mean over hearts) with a 95 % bootstrap band over the hearts and
    the ideal diagonal; colours follow the row label across panels."""
    panels = {}
    for cond, rs in conditions(rows).items():
        for family in dict.fromkeys(method_family(r) for r in rs):
            groups = reliability([r for r in rs if method_family(r) == family])
            if groups:
                panels[(cond, family)] = groups
    if not panels:
        return None
    plt = pyplot()
    cols = min(len(panels), max_cols)
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.9 * cols, 3.7 * nrows), squeeze=False)
    reference = {row_label(r) for r in rows if r.get("reference")}
    # one colour per row label: tab10's strong colours first, then tab20's light ones (tab10 repeats after ten)
    colours = plt.get_cmap("tab10").colors + plt.get_cmap("tab20").colors[1::2]
    labels = list(dict.fromkeys(m for g in panels.values() for m in g))
    several = len({c for c, _ in panels}) > 1
    for ax, ((cond, family), groups) in zip(axes.ravel(), panels.items()):
        ax.plot([0, 1], [0, 1], "k--", lw=1, label="ideal")
        for m, h in groups.items():
            c = colours[labels.index(m) % len(colours)]
            ax.plot(LEVELS, h.mean(axis=0), marker="o", ms=3, lw=1.3, color=c,
                    ls=":" if m in reference else "-", label=f"{m} ({len(h)} hearts)")
            lo, hi = hearts_band(h)
            if np.all(np.isfinite(lo)):
                ax.fill_between(LEVELS, lo, hi, color=c, alpha=0.18, lw=0)
        ax.set(xlabel="nominal level q", ylabel="achieved coverage AC(q)", xlim=(0, 1.02), ylim=(0, 1.02),
               title=f"{cond} · {family}" if several else family)
        ax.legend(fontsize=6.5, loc="upper left")
    for extra in axes.ravel()[len(panels):]:
        extra.set_visible(False)
    return save_figure(fig, out, f"{title}: reliability per condition and method "
                                 "(band: 95 % bootstrap interval of the mean over hearts)")


def ac_boxplots(rows: list[dict], out: Path, title: str, max_cols: int = 5) -> Path | None:
    """The paper's Fig. 2/4/5 panel of one condition: per method, boxplots of AC at each level
    (a grid of at most `max_cols` columns), and ECE mean +- std."""
    groups = {m: (_ac_matrix(rs), [r["metrics"]["ece"] for r in rs if "ece" in r["metrics"]])
              for m, rs in _by_method(rows).items()}
    groups = {m: g for m, g in groups.items() if len(g[0])}
    if not groups:
        return None
    plt = pyplot()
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
    return save_figure(fig, out, title)

# --- a figure an experiment can name in its Presentation: fn(ok_rows, out_dir, experiment, load) ----

def ac_boxplots_by_condition(rows: list[dict], out_dir: Path, experiment: str, load) -> list[Path]:
    """AC boxplots per method, one file per condition (`<experiment>_ac_boxplots[_<condition>].png`)."""
    return per_condition(rows, out_dir, f"{experiment}_ac_boxplots",
                         lambda rs, p, c: ac_boxplots(rs, p, f"{experiment}: {c}"))
