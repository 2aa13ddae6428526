"""Paired columns and tied ranks of a table, from hand-made ok cells."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from shapeuq.core.registry import MetricSpec
from shapeuq.metrics.comparison import hierarchical_bootstrap, holm, sign_flip_p
from shapeuq.publisher.paired import compare, csv_fields, paired_text, rank_text, summary


@dataclass
class Row:
    label: str
    scenario: str = "s"
    reference: bool = False
    rank: int | None = None
    rank_tied: bool = False
    versus: object = None


@dataclass
class Table:
    rows: list
    rank_by: str = "ece"
    compare_to: str = "nuts"
    extra: list = field(default_factory=list)


def _cells(offsets, n_hearts=12, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.normal(0.3, 0.05, n_hearts)
    return {(label, "s"): [{"shape": f"test-{h}", "repetition": r, "runtime_s": 1.0,
                            "metrics": {"ece": base[h] + off + 0.005 * rng.standard_normal()}}
                           for h in range(n_hearts) for r in range(2)] for label, off in offsets.items()}


def test_compare_ranks_with_ties_and_fills_holm_corrected_paired_columns():
    offsets = {"nuts": 0.0, "hmc": 0.0, "map": 0.2, "oracle": -0.3}
    cells = _cells(offsets)
    table = Table([Row("nuts"), Row("hmc"), Row("map"), Row("oracle", reference=True)])
    compare(table, cells, MetricSpec("ece", "", "lower"), "nuts")
    by = {r.label: r for r in table.rows}
    assert [rank_text(by[k]) for k in ("nuts", "hmc", "map", "oracle")] == ["=1", "=1", "3", "ref"]
    assert by["nuts"].versus is None and paired_text(table, by["nuts"]) == "(comparison row)"
    # the difference and its interval: the hierarchical bootstrap of map - nuts per cell
    d = [m["metrics"]["ece"] - n["metrics"]["ece"] for m, n in zip(cells[("map", "s")], cells[("nuts", "s")])]
    hearts = [c["shape"] for c in cells[("map", "s")]]
    assert by["map"].versus.comparison.difference.estimate == pytest.approx(hierarchical_bootstrap(d, hearts).estimate)
    # Holm over the table's three comparisons (hmc, map, and the reference row oracle)
    raw = [by[k].versus.comparison.p_permutation for k in ("hmc", "map", "oracle")]
    assert [by[k].versus.p_holm for k in ("hmc", "map", "oracle")] == pytest.approx(list(holm(raw)))
    heart_d = np.array(d).reshape(12, 2).mean(axis=1)
    assert raw[1] == pytest.approx(sign_flip_p(heart_d))
    assert by["map"].versus.p_holm < 0.01 and by["hmc"].versus.p_holm > 0.05
    assert len(csv_fields(by["map"])) == 6 and csv_fields(by["nuts"]) == [""] * 6
    assert "p = " in paired_text(table, by["map"])


def test_summary_is_the_mean_of_heart_means_and_skips_missing_values():
    s = summary([1.0, 3.0, 5.0, None, float("nan")], ["a", "a", "b", "b", "c"])
    assert s.mean == pytest.approx((2.0 + 5.0) / 2) and s.n == 3
    assert summary([None], ["a"]).n == 0
