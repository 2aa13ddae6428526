"""Publish the leaderboard from the results store: tables (Markdown, CSV), figures, HTML, findings.

`build_tables` returns the tables as data: per experiment, one row per (method, scenario), each
column summarised by its mean and a 95% bootstrap interval over the `ok` cells (hearts x
repetitions), missing values with their reason, a rank among the non-reference rows. The
renderers (`render_markdown`, `write_csv`, the HTML page, the figures) only format that data.
Reads only the results store (its read API in `shapeuq.runners.store`).
"""

from __future__ import annotations

import csv
import datetime as _dt
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shapeuq.core.digest import code_digest
from shapeuq.core.registry import MetricSpec
from shapeuq.core.status import Status
from shapeuq.metrics.convergence import unconverged_reason
from shapeuq.publisher.bootstrap import Summary
from shapeuq.publisher.figures import calibration_curves
from shapeuq.publisher.findings import findings as compute_findings
from shapeuq.publisher.findings import write_findings_block
from shapeuq.publisher.html import Section, page_title, render_html
from shapeuq.publisher.layout import CI_NOTE, layout_for, presentation
from shapeuq.publisher.paired import (compare, csv_fields, paired_header, paired_note, paired_text, rank_text,
                                      summary, units_note)
from shapeuq.runners.execute import git_revision
from shapeuq.runners.store import Store

MISSING = "—"
ROOT = Path(__file__).resolve().parents[1]
WRITER = ("publisher/", "experiments/")  # the code that writes the leaderboard (its digest goes on every page)
REFERENCE_MARK = " (reference)"
RUNTIME = {"name": "runtime_s", "unit": "s", "direction": "lower", "doc": "wall time of fit()", "function": ""}


@dataclass
class TableRow:
    """One (method, scenario) row: summaries per column and why cells or columns are missing."""

    label: str
    method: str
    scenario: str
    reference: bool
    n_ok: int
    n_cells: int
    values: dict[str, Summary]
    reasons: list[str] = field(default_factory=list)
    rank: int | None = None
    rank_tied: bool = False  # another row of the condition has the same rank (the paired tests do not separate them)
    versus: Any = None  # publisher.paired.Versus: the paired comparison with the table's comparison row
    per_heart: dict[str, dict[str, float]] = field(default_factory=dict)  # heart -> column -> mean over reps
    n_gated: int = 0  # ok cells under the convergence gate (MCMC cells: they have a `converged` column)
    n_converged: int = 0  # of those, the cells that meet it; a row with fewer is shown, never ranked

    @property
    def unconverged(self) -> bool:
        return self.n_converged < self.n_gated

    def mean(self, column: str) -> float | None:
        s = self.values.get(column)
        return None if s is None or s.n == 0 else s.mean


@dataclass
class Table:
    """One experiment's leaderboard as data."""

    experiment: str
    columns: list[MetricSpec]
    rows: list[TableRow] = field(default_factory=list)
    shown: list[str] = field(default_factory=list)
    rank_by: str = ""
    title: str = ""
    notes: tuple[str, ...] = ()
    summary: str = ""
    extra: list[str] = field(default_factory=list)  # Markdown shown after the table (e.g. the control's pooling)
    compare_to: str = ""  # the method label other rows are compared with, paired (Presentation.compare_to)

    @property
    def several_scenarios(self) -> bool:
        return len({r.scenario for r in self.rows}) > 1


def _short_error(error: str | None, limit: int = 140) -> str:
    lines = [ln.strip() for ln in (error or "").strip().splitlines() if ln.strip()]
    text = lines[-1] if lines else "no message"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _reasons(rows: list[dict]) -> list[str]:
    """Why cells of a row are not ok, or why an ok cell lacks metrics (counted, most common first)."""
    out = Counter()
    for r in rows:
        if r["status"] != Status.OK:
            out[f"{r['status']}: {_short_error(r['error'])}" if r["status"] != Status.TIMEOUT else "timeout"] += 1
        for key, msg in r["diagnostics"].items():
            if key.startswith("metric_error."):
                out[f"{key[len('metric_error.'):]} not scored: {_short_error(msg, 90)}"] += 1
        if r["status"] == Status.OK and r["metrics"].get("converged") == 0.0:
            out[f"unconverged: {_short_error(unconverged_reason(r['metrics']), 90)}"] += 1
    return [f"{n}x {why}" for why, n in out.most_common()]


def build_tables(store: Store, suite: str | None = None, *, seed: int = 0) -> dict[str, Table]:
    """experiment -> Table, rows in plan order; each column's mean and bootstrap CI over ok cells."""
    specs = {c["name"]: c for c in store.columns()}
    order = list(specs)
    grouped: dict[str, dict[tuple[str, str], list[dict]]] = {}
    for row in store.rows(suite=suite):
        grouped.setdefault(row["experiment"], {}).setdefault((row["method_label"], row["scenario_label"]), []
                                                             ).append(row)
    tables: dict[str, Table] = {}
    for exp, by_row in grouped.items():
        seen = {k for rows in by_row.values() for r in rows if r["status"] == Status.OK for k in r["metrics"]}
        names = [n for n in order if n in seen] + sorted(seen - set(order))
        if "runtime_s" not in names:
            names.append("runtime_s")
        columns = [_spec(specs.get(n) or (RUNTIME if n == "runtime_s" else {"name": n})) for n in names]
        layout = layout_for(exp, names)
        show = presentation(exp)
        table = Table(experiment=exp, columns=columns, shown=[c for c in layout.columns if c in names],
                      rank_by=layout.rank_by, title=layout.title, notes=layout.notes, summary=layout.summary,
                      compare_to=getattr(show, "compare_to", "") or "")
        ok_by_row = {}
        for (label, scenario), rows in by_row.items():
            ok = [r for r in rows if r["status"] == Status.OK]
            ok_by_row[(label, scenario)] = ok
            values = {}
            for col in names:
                vals = [r["metrics"].get(col, r["runtime_s"] if col == "runtime_s" else None) for r in ok]
                values[col] = summary(vals, [r["shape"] for r in ok], seed=seed)
            gated = [r["metrics"]["converged"] for r in ok if r["metrics"].get("converged") is not None]
            table.rows.append(TableRow(
                label=label, method=rows[0]["method"], scenario=scenario, reference=rows[0]["reference"],
                n_ok=len(ok), n_cells=len(rows), values=values,
                reasons=_reasons(rows), per_heart=_per_heart(ok, names),
                n_gated=len(gated), n_converged=sum(v >= 0.5 for v in gated)))
        compare(table, ok_by_row, next((c for c in columns if c.name == table.rank_by), None), table.compare_to,
                seed=seed)
        tables[exp] = table
    return tables


def _per_heart(ok: list[dict], names: list[str]) -> dict[str, dict[str, float]]:
    """heart -> column -> mean over the heart's ok repetitions (finite values only)."""
    out: dict[str, dict[str, float]] = {}
    for heart in dict.fromkeys(r["shape"] for r in ok):
        rs = [r for r in ok if r["shape"] == heart]
        vals = {}
        for col in names:
            xs = [r["metrics"].get(col, r["runtime_s"] if col == "runtime_s" else None) for r in rs]
            xs = [float(x) for x in xs if x is not None and math.isfinite(x)]
            if xs:
                vals[col] = math.fsum(xs) / len(xs)
        out[heart] = vals
    return out


def _spec(col: dict[str, Any]) -> MetricSpec:
    return MetricSpec(col["name"], col.get("unit") or "", col.get("direction") or "info", col.get("doc") or "")


def _cell_seconds(row: dict) -> float:
    try:
        t0 = _dt.datetime.fromisoformat(row["started_at"])
        t1 = _dt.datetime.fromisoformat(row["finished_at"])
        return max((t1 - t0).total_seconds(), 0.0)
    except (TypeError, ValueError):
        return float(row["runtime_s"] or 0.0)


def publisher_digest() -> str:
    """sha256 of the code that writes the leaderboard (WRITER), recorded on every page it writes."""
    return code_digest(ROOT, WRITER)


def provenance(store: Store, suite: str | None) -> dict[str, Any]:
    """Date, git revisions, suite, cores, package versions, total and per-experiment runtime."""
    rows = store.rows(suite=suite)
    runs = store.runs(suite)
    versions: dict[str, set[str]] = {}
    per_exp: dict[str, float] = {}
    breakdown: dict[str, dict[str, float]] = {}
    data: set[str] = set()
    atlases: set[str] = set()
    for row in rows:
        for pkg, ver in row["versions"].items():
            if pkg != "method":
                versions.setdefault(pkg, set()).add(str(ver))
        per_exp[row["experiment"]] = per_exp.get(row["experiment"], 0.0) + _cell_seconds(row)
        phases = breakdown.setdefault(row["experiment"], {})
        for key, val in (row.get("diagnostics") or {}).items():  # time.<phase>_s of the cell
            if key.startswith("time.") and key.endswith("_s") and isinstance(val, (int, float)):
                phases[key[5:-2]] = phases.get(key[5:-2], 0.0) + float(val)
        d = row.get("definition") or {}
        if d.get("dataset_version"):
            data.add(f"{d['dataset']} {d['dataset_version']}")
        if d.get("atlas_sha256"):
            atlases.add(f"{d['atlas']} (sha256 {str(d['atlas_sha256'])[:12]})")
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "git_revision": git_revision(),
        "run_revisions": sorted({r["git_revision"] for r in runs if r["git_revision"]}),
        "suite": suite or "(all suites)",
        "cores": sorted({r["cores"] for r in runs if r["cores"]}) or [os.cpu_count()],
        "jobs": sorted({r["jobs"] for r in runs if r["jobs"]}),
        "versions": {k: ", ".join(sorted(v)) for k, v in sorted(versions.items())},
        "data": sorted(data),
        "atlases": sorted(atlases),
        "cell_runtime_s": math.fsum(r["runtime_s"] or 0.0 for r in rows),
        "cell_seconds_per_experiment": dict(sorted(per_exp.items())),
        "time_breakdown_per_experiment": {k: v for k, v in sorted(breakdown.items()) if v},
        "wall_s": math.fsum(r["wall_s"] or 0.0 for r in runs),
        "gflops": sorted({round(r["gflops"], 1) for r in runs if r.get("gflops")}),  # each run's measured rate
        "cells": len(rows),
        "statuses": dict(Counter(r["status"] for r in rows)),
        "code": publisher_digest(),
    }


def provenance_lines(prov: dict[str, Any]) -> list[str]:
    """The provenance block as Markdown bullet lines."""
    per = ", ".join(f"{k} {v:.0f} s" for k, v in prov["cell_seconds_per_experiment"].items())
    return [
        f"- date: {prov['date']}; git revision: {prov['git_revision']}"
        + (f" (runs at {', '.join(prov['run_revisions'])})" if prov["run_revisions"] else ""),
        f"- suite: {prov['suite']}; cores: {', '.join(map(str, prov['cores']))}"
        + (f"; jobs: {', '.join(map(str, prov['jobs']))}" if prov["jobs"] else ""),
        f"- total runtime: {prov['wall_s']:.1f} s wall clock ({prov['wall_s'] / 60:.1f} min), "
        f"{prov['cell_runtime_s']:.1f} s in fits, {prov['cells']} cells "
        f"({', '.join(f'{n} {s}' for s, n in sorted(prov['statuses'].items()))})"
        + (f"; machine rate {', '.join(map(str, prov['gflops']))} GFLOP/s (float32 matmul, one thread, "
           "measured at the start of each run)" if prov.get("gflops") else ""),
        f"- cell time per experiment (fit + scoring, summed over cells): {per or 'n/a'}",
        *breakdown_lines(prov),
        f"- versions: {'; '.join(f'{k} {v}' for k, v in prov['versions'].items()) or 'n/a'}",
        f"- data: {', '.join(prov.get('data') or ['n/a'])}; atlas: {', '.join(prov.get('atlases') or ['n/a'])}",
        *([f"- written by code sha256 {prov['code'][:12]} ({', '.join(WRITER)}: the code that wrote this page)"]
          if prov.get("code") else []),
    ]


def breakdown_lines(prov: dict[str, Any]) -> list[str]:
    """One line: per experiment, the cells' time per phase (fit, mesh, truth, predictive, ...) and shares."""
    per = prov.get("time_breakdown_per_experiment") or {}
    parts = []
    for exp, phases in per.items():
        total = phases.get("total") or sum(v for k, v in phases.items() if k != "total")
        shown = [(k, v) for k, v in phases.items() if k != "total" and v >= 0.05]
        text = ", ".join(f"{k} {v:.0f} s ({100 * v / total:.0f} %)" if total > 0 else f"{k} {v:.0f} s"
                         for k, v in sorted(shown, key=lambda kv: -kv[1]))
        parts.append(f"{exp}: {text}")
    if not parts:
        return []
    return [f"- cell time by phase (summed over cells): {'; '.join(parts)}"]


def _cell_text(row: TableRow, col: str) -> str:
    s = row.values.get(col)
    return MISSING if s is None or s.n == 0 else s.format()


def _headers(table: Table, columns: list[str]) -> list[str]:
    by_name = {c.name: c for c in table.columns}
    head = ["rank", "method"] + (["scenario"] if table.several_scenarios else []) + ["cells ok"]
    paired_column = [paired_header(table)] if table.compare_to else []
    return head + [by_name[c].header for c in columns] + paired_column + ["notes"]


def _row_cells(table: Table, row: TableRow, columns: list[str]) -> list[str]:
    cells = [rank_text(row), row.label + (REFERENCE_MARK if row.reference else "")]
    cells += [row.scenario] if table.several_scenarios else []
    cells.append(f"{row.n_ok}/{row.n_cells}" + (f" ({row.n_converged} converged)" if row.n_gated else ""))
    cells += [_cell_text(row, c) for c in columns]
    cells += [paired_text(table, row)] if table.compare_to else []
    cells.append("; ".join(row.reasons) if row.reasons else "")
    return cells


def markdown_table(table: Table, columns: list[str] | None = None) -> list[str]:
    cols = columns if columns is not None else (table.shown or [c.name for c in table.columns])
    head = _headers(table, cols)
    n_left = 3 + table.several_scenarios
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join(["---"] * n_left + ["---:"] * (len(cols) + bool(table.compare_to)) + ["---"]) + "|"]
    for row in table.rows:
        lines.append("| " + " | ".join(c.replace("|", "/") for c in _row_cells(table, row, cols)) + " |")
    return lines


def table_notes(table: Table) -> list[str]:
    ranked = next((c for c in table.columns if c.name == table.rank_by), None)
    within = " of the same scenario" if table.several_scenarios else ""
    rank = (f"rank: by {ranked.header} among the non-reference rows{within}: 1 + the rows that a Holm-corrected "
            "paired test (sign flips of heart means, all pairs) finds better at 0.05, '=k' a shared rank. "
            if ranked else "")
    gate = ([f"(k converged): MCMC cells that meet the convergence gate (R-hat <= 1.01, bulk and tail ESS >= 400, "
             f"no divergence); a row with an unconverged cell is shown and counted but not ranked "
             f"({sum(r.unconverged for r in table.rows)} such rows here)."] if any(r.n_gated for r in table.rows) else [])
    return [rank + CI_NOTE + f" {MISSING} = not measured (the notes column says why).", *gate,
            units_note(table), *([paired_note(table)] if table.compare_to else []), *table.notes]


def render_markdown(table: Table, prov: dict[str, Any], figures: list[Path] = ()) -> str:
    """One experiment's page: provenance, the headline table, notes, figures, then every column."""
    lines = [f"# {table.title or table.experiment}", ""]
    if table.summary:
        lines += [table.summary, ""]
    lines += provenance_lines(prov) + [""] + markdown_table(table) + [""]
    lines += [f"- {n}" for n in table_notes(table)] + [""]
    lines += (table.extra + [""]) if table.extra else []
    lines += [f"![{Path(f).stem}](figures/{Path(f).name})" for f in figures] + [""]
    rest = [c.name for c in table.columns if c.name not in table.shown]
    if rest and table.shown:
        lines += ["## All columns", ""] + markdown_table(table, [c.name for c in table.columns]) + [""]
    return "\n".join(lines)


def write_csv(table: Table, path: Path) -> None:
    """One row per (method, scenario): ids, rank, cells, then each column's mean, lo and hi."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        names = [c.name for c in table.columns]
        writer.writerow(["label", "method", "scenario", "reference", "rank", "cells_ok", "cells", "cells_converged"]
                        + [f"{n}{suffix}" for n in names for suffix in ("", "_lo", "_hi")]
                        + [f"paired_{k}" for k in ("diff", "diff_lo", "diff_hi", "p_wilcoxon", "p_permutation",
                                                    "p_holm")] + ["notes"])
        for row in table.rows:
            vals = []
            for n in names:
                s = row.values[n]
                vals += ["" if not math.isfinite(v) else repr(v) for v in (s.mean, s.lo, s.hi)]
            writer.writerow([row.label, row.method, row.scenario, int(row.reference), row.rank or "", row.n_ok,
                             row.n_cells, row.n_converged if row.n_gated else ""] + vals + csv_fields(row)
                            + ["; ".join(row.reasons)])


def _figures(exp: str, rows: list[dict], out: Path, load) -> list[Path]:
    """The reliability diagrams (a panel per condition), then the figures the experiment declares."""
    ok = [r for r in rows if r["status"] == Status.OK]
    made = [calibration_curves(ok, out / f"{exp}_calibration.png", exp)]
    show = presentation(exp)
    for draw in (show.figures if show is not None else ()):
        drawn = draw(ok, out, exp, load)
        made += drawn if isinstance(drawn, list) else [drawn]
    return [p for p in made if p is not None]


def _extras(tables: dict[str, Table], rows: list[dict], fig_dir: Path | None, store: Store) -> dict[str, list[Path]]:
    """What the experiments' `extras` add (tables pooled across cells, their figures), per experiment."""
    out: dict[str, list[Path]] = {}
    for exp in tables:
        show = presentation(exp)
        for extra in (show.extras if show is not None else ()):
            out.setdefault(exp, []).extend(extra(rows, tables, fig_dir, store))
    return out


def _html_sections(tables: dict[str, Table], figures: dict[str, list[Path]]) -> list[Section]:
    sections = []
    for exp, table in tables.items():
        cols = table.shown or [c.name for c in table.columns]
        keys = []
        for row in table.rows:
            k: list[Any] = [row.rank if row.rank else None, row.label]
            k += [row.scenario] if table.several_scenarios else []
            k.append(row.n_ok)
            k += [row.mean(c) for c in cols]
            k += [row.versus.comparison.difference.estimate if row.versus else None] if table.compare_to else []
            k.append(len(row.reasons))
            keys.append(k)
        by_name = {c.name: c for c in table.columns}
        details = [{"name": row.label + (f" · {row.scenario}" if table.several_scenarios else ""),
                    "columns": [by_name[c].header for c in cols], "directions": [by_name[c].direction for c in cols],
                    "hearts": {h: [v.get(c) for c in cols] for h, v in row.per_heart.items()}} for row in table.rows]
        sections.append(Section(title=table.title or exp, headers=_headers(table, cols),
                                rows=[_row_cells(table, r, cols) for r in table.rows], sort_keys=keys, details=details,
                                notes=([table.summary] if table.summary else []) + table_notes(table),
                                figures=figures.get(exp, []), anchor=exp, csv=f"{exp}.csv"))
        if table.extra:
            sections.append(_markdown_section(table.extra, f"{exp}-extra"))
    return sections


def _markdown_section(lines: list[str], anchor: str) -> Section:
    """A Section from Markdown lines: the '### ' line titles it, '|' lines are its table, '- ' lines its notes."""
    title = next((ln[4:] for ln in lines if ln.startswith("### ")), anchor)
    table = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines if ln.startswith("|")]
    table = [r for r in table if not all(set(c) <= set("-:") for c in r)]
    return Section(title=title, headers=table[0] if table else [], rows=table[1:],
                   notes=[ln[2:] for ln in lines if ln.startswith("- ")], anchor=anchor)


def render_readme(tables: dict[str, Table], prov: dict[str, Any], figures: dict[str, list[Path]],
                  found: list) -> str:
    """leaderboard/README.md: the findings, every experiment's headline table and its figures."""
    lines = [f"# {page_title(prov['suite'])}", "",
             "Generated by `shapeuq publish` from the results store; do not edit by hand. "
             "Sortable version: [index.html](index.html). Full columns: the per-experiment pages and CSV files.",
             "", "## Provenance", ""] + provenance_lines(prov) + [""]
    if found:
        lines += ["## The paper's claims, checked", ""] + [f.markdown() for f in found] + [""]
    for exp, table in tables.items():
        lines += [f"## {table.title or exp}", ""]
        if table.summary:
            lines += [table.summary, ""]
        lines += markdown_table(table) + [""] + [f"- {n}" for n in table_notes(table)] + [""]
        lines += (table.extra + [""]) if table.extra else []
        lines += [f"![{p.stem}](figures/{p.name})" for p in figures.get(exp, [])]
        lines += ["", f"Details: [{exp}.md]({exp}.md), [{exp}.csv]({exp}.csv)", ""]
    return "\n".join(lines)


def publish(results: str | os.PathLike, out: str | os.PathLike = "leaderboard", suite: str | None = None,
            *, figures: bool = True, html: bool = True, extra_figures: dict[str, list[Path]] | None = None,
            readme: str | os.PathLike | None = None) -> list[Path]:
    """Write per-experiment `.md`/`.csv`, `README.md`, `index.html` and `figures/` under `out`.

    `extra_figures` (experiment -> PNGs already under `out/figures`) join an experiment's figures;
    `readme`: a file whose findings block (between FINDINGS_BEGIN and FINDINGS_END) is rewritten.
    """
    out_dir = Path(out)
    with Store(results, create=False) as store:
        if suite is None:
            runs = store.runs()
            suite = runs[-1]["suite"] if runs else None
        elif suite not in store.suites():
            raise ValueError(f"suite {suite!r} has no results in {results}; "
                             f"it holds {', '.join(store.suites()) or 'nothing yet'}")
        tables = build_tables(store, suite)
        prov = provenance(store, suite)
        rows = store.rows(suite=suite)
        fig_dir = out_dir / "figures"
        made: dict[str, list[Path]] = {}
        if figures and tables:
            fig_dir.mkdir(parents=True, exist_ok=True)
            for exp in tables:
                made[exp] = _figures(exp, [r for r in rows if r["experiment"] == exp], fig_dir, store.load_array)
        if not tables:
            raise ValueError(f"no results to publish in {results}; run `shapeuq run SUITE` first")
        for exp, paths in _extras(tables, rows, fig_dir if figures else None, store).items():
            made.setdefault(exp, []).extend(paths)
    out_dir.mkdir(parents=True, exist_ok=True)
    for exp, paths in (extra_figures or {}).items():
        if exp in tables:
            made.setdefault(exp, []).extend(paths)
    written = [p for ps in made.values() for p in ps]
    for exp, table in tables.items():
        md, csv_path = out_dir / f"{exp}.md", out_dir / f"{exp}.csv"
        md.write_text(render_markdown(table, prov, made.get(exp, [])))
        write_csv(table, csv_path)
        written += [md, csv_path]
    found = compute_findings(rows)
    board_readme = out_dir / "README.md"
    board_readme.write_text(render_readme(tables, prov, made, found))
    written.append(board_readme)
    if readme is not None:
        written.append(write_findings_block(Path(readme), found, prov, board_readme))
    if html:
        page = out_dir / "index.html"
        intro = ("Methods as rows, metrics as columns (units in brackets, arrows: better direction); "
                 "click a header to sort. Reference rows know the ground truth.")
        page.write_text(render_html(page_title(prov["suite"]), _html_sections(tables, made),
                                    [line.lstrip("- ") for line in provenance_lines(prov)], intro=intro,
                                    findings=[f.markdown().lstrip("- ") for f in found]))
        written.append(page)
    return written
