"""Publish the leaderboard: per experiment, a Markdown table and a CSV built from the results store.

`build_tables` returns the tables as data (methods as rows, metric columns with unit and
direction, mean over the `ok` cells); `render_markdown` / `write_csv` only format them, so
later issues can add figures, confidence intervals and HTML on top of the same data.
Reads only the results store (its read API in `shapeuq.runners.store`).
"""

from __future__ import annotations

import csv
import datetime as _dt
import math
import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shapeuq.core.registry import MetricSpec
from shapeuq.runners.store import Store

MISSING = "—"
REFERENCE_MARK = " (reference)"
RUNTIME = {"name": "runtime_s", "unit": "s", "direction": "lower", "doc": "wall time of fit()", "function": ""}


@dataclass
class TableRow:
    label: str
    method: str
    reference: bool
    n_ok: int
    n_cells: int
    values: dict[str, float | None]


@dataclass
class Table:
    """One experiment's leaderboard as data."""

    experiment: str
    columns: list[MetricSpec]
    rows: list[TableRow] = field(default_factory=list)


def build_tables(store: Store, suite: str | None = None) -> dict[str, Table]:
    """experiment -> Table: one row per method label (plan order), mean of each column over ok cells."""
    specs = {c["name"]: c for c in store.columns()}
    order = list(specs)
    tables: dict[str, Table] = {}
    grouped: dict[str, dict[str, list[dict]]] = {}
    for row in store.rows(suite=suite):
        grouped.setdefault(row["experiment"], {}).setdefault(row["method_label"], []).append(row)
    for exp, by_label in grouped.items():
        seen = {k for rows in by_label.values() for r in rows if r["status"] == "ok" for k in r["metrics"]}
        names = [n for n in order if n in seen] + sorted(seen - set(order)) + ["runtime_s"]
        columns = [_spec(specs.get(n) or (RUNTIME if n == "runtime_s" else {"name": n})) for n in names]
        table = Table(experiment=exp, columns=columns)
        for label, rows in by_label.items():
            ok = [r for r in rows if r["status"] == "ok"]
            values: dict[str, float | None] = {}
            for col in names:
                vals = [r["runtime_s"] if col == "runtime_s" else r["metrics"].get(col) for r in ok]
                vals = [float(v) for v in vals if v is not None]
                values[col] = math.fsum(vals) / len(vals) if vals else None
            table.rows.append(TableRow(label=label, method=rows[0]["method"], reference=rows[0]["reference"],
                                       n_ok=len(ok), n_cells=len(rows), values=values))
        tables[exp] = table
    return tables


def _spec(col: dict[str, Any]) -> MetricSpec:
    return MetricSpec(col["name"], col.get("unit") or "", col.get("direction") or "info", col.get("doc") or "")


def _git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True,
                             timeout=10, cwd=Path(__file__).resolve().parents[1])
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def provenance(store: Store, suite: str | None) -> dict[str, Any]:
    """Date, git revisions, suite, cores, package versions and total runtime of the published rows."""
    rows = store.rows(suite=suite)
    runs = store.runs(suite)
    versions: dict[str, set[str]] = {}
    for row in rows:
        for pkg, ver in row["versions"].items():
            if pkg != "method":
                versions.setdefault(pkg, set()).add(str(ver))
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "git_revision": _git_revision(),
        "run_revisions": sorted({r["git_revision"] for r in runs if r["git_revision"]}),
        "suite": suite or "(all suites)",
        "cores": sorted({r["cores"] for r in runs if r["cores"]}) or [os.cpu_count()],
        "jobs": sorted({r["jobs"] for r in runs if r["jobs"]}),
        "versions": {k: ", ".join(sorted(v)) for k, v in sorted(versions.items())},
        "cell_runtime_s": math.fsum(r["runtime_s"] or 0.0 for r in rows),
        "metrics_s": math.fsum(r["diagnostics"].get("metrics_s") or 0.0 for r in rows),
        "wall_s": math.fsum(r["wall_s"] or 0.0 for r in runs),
        "cells": len(rows),
    }


def _fmt(val: float | None) -> str:
    return MISSING if val is None else f"{val:.4g}"


def render_markdown(table: Table, prov: dict[str, Any]) -> str:
    """A Markdown page: provenance header, then the table (references marked, missing as '—')."""
    lines = [
        f"# {table.experiment}",
        "",
        f"- date: {prov['date']}; git revision: {prov['git_revision']}"
        + (f" (runs at {', '.join(prov['run_revisions'])})" if prov["run_revisions"] else ""),
        f"- suite: {prov['suite']}; cores: {', '.join(map(str, prov['cores']))}"
        + (f"; jobs: {', '.join(map(str, prov['jobs']))}" if prov["jobs"] else ""),
        f"- total runtime: {prov['cell_runtime_s']:.1f} s fitting, {prov['metrics_s']:.1f} s scoring, "
        f"{prov['wall_s']:.1f} s wall clock, "
        f"{prov['cells']} cells",
        f"- versions: {'; '.join(f'{k} {v}' for k, v in prov['versions'].items()) or 'n/a'}",
        "- values are means over the cells with status ok; ↓ lower is better, ↑ higher is better; "
        f"{MISSING} = not measured; rows marked{REFERENCE_MARK} know the ground truth",
        "",
    ]
    header = ["method", "cells ok"] + [c.header for c in table.columns]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join(["---"] * 2 + ["---:"] * len(table.columns)) + "|")
    for row in table.rows:
        label = row.label + (REFERENCE_MARK if row.reference else "")
        cells = [label, f"{row.n_ok}/{row.n_cells}"] + [_fmt(row.values[c.name]) for c in table.columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(table: Table, path: Path) -> None:
    """One row per method: label, method, reference, cells, then the columns (empty = missing)."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["label", "method", "reference", "cells_ok", "cells"] + [c.name for c in table.columns])
        for row in table.rows:
            writer.writerow([row.label, row.method, int(row.reference), row.n_ok, row.n_cells]
                            + ["" if row.values[c.name] is None else repr(row.values[c.name]) for c in table.columns])


def publish(results: str | os.PathLike, out: str | os.PathLike = "leaderboard", suite: str | None = None) -> list[Path]:
    """Write `<out>/<experiment>.md` and `.csv` for every experiment; return the files written."""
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
    if not tables:
        raise ValueError(f"no results to publish in {results}; run `shapeuq run SUITE` first")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for exp, table in tables.items():
        md, csv_path = out_dir / f"{exp}.md", out_dir / f"{exp}.csv"
        md.write_text(render_markdown(table, prov))
        write_csv(table, csv_path)
        written += [md, csv_path]
    return written
