"""The clinical volumes of an experiment: a table over hearts and a figure of each heart's interval.

`volume_extras(experiment)` gives a `Presentation.extras` function that adds a Markdown table
(per row and quantity: mean |error|, coverage of the 90 % interval over hearts, CRPS and width, in
mL, each with its hierarchical bootstrap interval) below the experiment's headline table, and draws
`volume_intervals` (each cell's 90 % interval and mean against the true volume, hearts sorted by it).
Columns come from the `volumes` metric (docs/metrics.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shapeuq.core.status import Status
from shapeuq.metrics.comparison import hierarchical_bootstrap
from shapeuq.metrics.volumes import QUANTITIES
from shapeuq.publisher.bootstrap import _fmt
from shapeuq.publisher.figures import conditions, pyplot, row_label, save_figure, slug

LABELS = {"lv_cavity": "LV cavity", "rv_cavity": "RV cavity", "lv_myo": "LV myocardium"}
# (metric suffix, key, header); no "|" in a header: it would split the Markdown table's column
SUMMARY = (("abs_err_ml", "abs_err_ml", "abs. error [mL]"), ("cover90", "cover90", "coverage 90%"),
           ("crps_ml", "crps_ml", "CRPS [mL]"), ("width90_ml", "width90_ml", "width 90% [mL]"))
NOTE = ("- Volumes: each posterior draw's own LV cavity, RV cavity and LV myocardial volume (16 draws, "
        "4 mm plane-cut grid; `vol_*_grid_err_ml` bounds the discretisation) against the truth's meshes; "
        "coverage = fraction of cells whose central 90 % interval holds the true volume. Point estimates "
        "(one draw) report the error only. Intervals: hierarchical bootstrap over hearts, then repetitions.")


def _cell(rows: list[dict], column: str) -> str:
    vals = [(r["shape"], r["metrics"][column]) for r in rows if r["metrics"].get(column) is not None]
    if not vals:
        return "—"
    iv = hierarchical_bootstrap([v for _, v in vals], [h for h, _ in vals])
    if not np.isfinite(iv.lo):
        return _fmt(iv.estimate, 3)
    return f"{_fmt(iv.estimate, 3)} [{_fmt(iv.lo, 3)}, {_fmt(iv.hi, 3)}]"


def volume_markdown(ok: list[dict], experiment: str) -> list[str]:
    """Markdown lines of the volume table of one experiment's ok rows (empty without volume columns)."""
    have = [q for q in QUANTITIES if any(f"vol_{q}_abs_err_ml" in r["metrics"] for r in ok)]
    if not have:
        return []
    several = len(conditions(ok)) > 1
    lines = [f"### {experiment}: clinical volumes", ""]
    head = ["method"] + (["scenario"] if several else []) + ["quantity", "hearts"] + [h for _, _, h in SUMMARY]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cond, rows in conditions(ok).items():
        by_label: dict[str, list[dict]] = {}
        for r in rows:
            by_label.setdefault(row_label(r), []).append(r)
        for label, rs in by_label.items():
            for q in have:
                cells = [r for r in rs if f"vol_{q}_abs_err_ml" in r["metrics"]]
                if not cells:
                    continue
                vals = [_cell(cells, f"vol_{q}_{col}") for col, _, _ in SUMMARY]
                n = len({r["shape"] for r in cells})
                lines.append("| " + " | ".join([label] + ([cond] if several else []) + [LABELS[q], str(n)] + vals)
                             + " |")
    return lines + ["", NOTE]


def volume_intervals(ok: list[dict], path: Path, experiment: str) -> Path | None:
    """Per quantity, each cell's central 90 % interval (bar) and mean (dot) against the true volume
    (black cross), hearts sorted by their true volume; point estimates are dots only."""
    have = [q for q in QUANTITIES if any(f"vol_{q}_ml" in r["metrics"] for r in ok)]
    if not have:
        return None
    plt = pyplot()
    labels = sorted({row_label(r) for r in ok})
    fig, axes = plt.subplots(1, len(have), figsize=(max(5.5, 4.2 * len(have)), 3.8), squeeze=False)
    for ax, q in zip(axes[0], have):
        cells = [r for r in ok if f"vol_{q}_ml" in r["metrics"]]
        truth = {r["shape"]: r["metrics"][f"vol_{q}_true_ml"] for r in cells}
        hearts = sorted(truth, key=truth.get)
        pos = {h: i for i, h in enumerate(hearts)}
        width = 0.8 / max(len(labels), 1)
        for j, label in enumerate(labels):
            mine = [r for r in cells if row_label(r) == label]
            for r in mine:
                m = r["metrics"]
                x = pos[r["shape"]] - 0.4 + (j + 0.5) * width
                if f"vol_{q}_lo90_ml" in m:
                    ax.plot([x, x], [m[f"vol_{q}_lo90_ml"], m[f"vol_{q}_hi90_ml"]], color=f"C{j}", lw=1.5)
                ax.plot([x], [m[f"vol_{q}_ml"]], "o", color=f"C{j}", ms=3, label=label if r is mine[0] else None)
        ax.plot(range(len(hearts)), [truth[h] for h in hearts], "kx", ms=6, label="truth")
        ax.set_xticks(range(len(hearts)), hearts, rotation=60, fontsize=7)
        ax.set_title(f"{LABELS[q]} [mL]")
    axes[0][0].legend(fontsize=6, loc="best")
    return save_figure(fig, path, f"{experiment}: 90 % volume intervals vs truth")


def volume_extras(experiment: str):
    """A Presentation extra for `experiment`: its volume table below its headline table, and one
    interval figure per condition (under `fig_dir`, when figures are drawn)."""

    def extra(rows: list[dict], tables: dict, fig_dir: Path | None, store=None) -> list[Path]:
        table = tables.get(experiment)
        ok = [r for r in rows if r["experiment"] == experiment and r["status"] == Status.OK]
        lines = volume_markdown(ok, experiment)
        if table is None or not lines:
            return []
        table.extra.extend(lines)
        if fig_dir is None:
            return []
        made, groups = [], conditions(ok)
        for cond, rs in groups.items():
            stem = f"{experiment}_volumes" + (f"_{slug(cond)}" if len(groups) > 1 else "")
            drawn = volume_intervals(rs, Path(fig_dir) / f"{stem}.png", experiment)
            if drawn is not None:
                made.append(drawn)
        return made

    extra.__name__ = extra.__qualname__ = f"volume_extras_{experiment}"
    return extra
