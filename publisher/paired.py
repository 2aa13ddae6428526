"""Row statistics of a table: hierarchical bootstrap intervals, paired comparisons with the
experiment's comparison row, and ranks tied where the corrected paired tests do not separate rows.

`summary` is the interval of every table cell (hearts, then repetitions); `compare` fills each
row's `versus` (mean paired difference of the ranked column against the comparison row named by
the experiment's `Presentation.compare_to`, its interval, the Wilcoxon and sign-flip p values and
the sign-flip p Holm-corrected over the table) and its tied rank. The statistics are
`shapeuq.metrics.comparison` (docs/metrics.md, "Comparing rows").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shapeuq.core.registry import MetricSpec
from shapeuq.metrics.comparison import (Comparison, hierarchical_bootstrap, holm, paired, paired_comparison,
                                        tied_ranks)
from shapeuq.publisher.bootstrap import Summary, _fmt

ALPHA = 0.05


def summary(values: list, hearts: list, *, seed: int = 0) -> Summary:
    """Mean of the heart means with the 95 % hierarchical bootstrap interval; n = finite values."""
    keep = [(v, h) for v, h in zip(values, hearts) if v is not None and math.isfinite(v)]
    if not keep:
        return Summary(float("nan"), float("nan"), float("nan"), 0)
    iv = hierarchical_bootstrap([v for v, _ in keep], [h for _, h in keep], seed=seed)
    return Summary(iv.estimate, iv.lo, iv.hi, len(keep))


@dataclass
class Versus:
    """A row against the comparison row on their common cells (difference = row - comparison row,
    in the ranked column's own units and sign)."""

    comparison: Comparison
    p_holm: float = float("nan")

    def format(self) -> str:
        d = self.comparison.difference
        text = _fmt(d.estimate, 3)
        if math.isfinite(d.lo):
            text += f" [{_fmt(d.lo, 3)}, {_fmt(d.hi, 3)}]"
        return f"{text}; p = {_fmt(self.p_holm, 2)} (n = {d.n_units})"


def cell_values(ok: list[dict], column: str) -> dict[tuple, float]:
    """(heart, repetition) -> the column's value in the ok cells that have it."""
    out = {}
    for r in ok:
        v = r["metrics"].get(column, r.get("runtime_s") if column == "runtime_s" else None)
        if v is not None and math.isfinite(v):
            out[(r["shape"], r["repetition"])] = float(v)
    return out


def compare(table, ok_by_row: dict[tuple[str, str], list[dict]], spec: MetricSpec | None, compare_to: str,
            *, seed: int = 0) -> None:
    """Set `rank`, `rank_tied` and `versus` of the table's rows from their ok cells
    (`ok_by_row[(label, scenario)]`). Ranks compare one condition's non-reference rows; the paired
    columns compare every other row with the `compare_to` row of its condition (Holm over the table)."""
    if spec is None or spec.direction == "info":
        return
    versus = []
    for scenario in dict.fromkeys(r.scenario for r in table.rows):
        rows = [r for r in table.rows if r.scenario == scenario]
        values = {r.label: cell_values(ok_by_row.get((r.label, r.scenario), []), spec.name) for r in rows}
        # a row with an unconverged MCMC cell is shown but not ranked (the convergence gate)
        ranked = {r.label: values[r.label] for r in rows
                  if not r.reference and values[r.label] and not getattr(r, "unconverged", False)}
        ranks = tied_ranks(ranked, spec.direction, alpha=ALPHA, seed=seed) if ranked else {}
        counts = {k: list(ranks.values()).count(k) for k in set(ranks.values())}
        for r in rows:
            if r.label in ranks:
                r.rank, r.rank_tied = ranks[r.label], counts[ranks[r.label]] > 1
        base = next((r for r in rows if r.label == compare_to), None)
        if not compare_to or base is None:
            continue
        for r in rows:
            if r is base:
                continue
            ref, other, hearts = paired(values[base.label], values[r.label])
            if len(ref) == 0:
                continue
            r.versus = Versus(paired_comparison(ref, other, hearts, seed=seed))
            versus.append(r.versus)
    for v, p in zip(versus, holm([v.comparison.p_permutation for v in versus])):
        v.p_holm = float(p)


def rank_text(row) -> str:
    """'ref' for reference rows, '=k' for a rank shared with other rows, 'k' otherwise, '—' unranked."""
    if row.reference:
        return "ref"
    if not row.rank:
        return "—"
    return f"={row.rank}" if getattr(row, "rank_tied", False) else str(row.rank)


def paired_header(table) -> str:
    return f"Δ {table.rank_by} vs {table.compare_to} [95%]; Holm p"


def paired_text(table, row) -> str:
    if row.label == table.compare_to:
        return "(comparison row)"
    return row.versus.format() if row.versus is not None else "—"


def paired_note(table) -> str:
    return (f"Δ vs {table.compare_to}: the mean paired difference (row − {table.compare_to}) of {table.rank_by} on "
            "the cells both rows have (same heart, scenario and repetition), 95 % hierarchical bootstrap interval "
            "over hearts then repetitions; p: two-sided sign-flip permutation test on the heart means (exact up to "
            "16 hearts), Holm-corrected over the table (n = hearts; with n hearts p >= 2/2^n).")


def csv_fields(row) -> list[str]:
    """difference, lo, hi, Wilcoxon p, sign-flip p, Holm p ('' when absent)."""
    if row.versus is None:
        return [""] * 6
    c = row.versus.comparison
    vals = (c.difference.estimate, c.difference.lo, c.difference.hi, c.p_wilcoxon, c.p_permutation, row.versus.p_holm)
    return ["" if not np.isfinite(v) else repr(float(v)) for v in vals]


def units_note(table) -> str:
    """How many hearts the intervals resample and how many cells a row holds at most."""
    hearts = {h for r in table.rows for h in getattr(r, "per_heart", {})}
    most = max((r.n_ok for r in table.rows), default=0)
    if len(hearts) == 1:
        return (f"Units: 1 heart; a row holds up to {most} ok cell{'s' if most != 1 else ''} (its repetitions); the "
                "intervals resample the repetitions (none from one cell).")
    return (f"Units: {len(hearts)} hearts; a row holds up to {most} ok cells (hearts x repetitions); the intervals "
            "resample hearts, then each heart's repetitions.")
