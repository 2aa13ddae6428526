"""Figures keep conditions apart (one per scenario label), ranks compare one condition's rows, the
README's findings block is rewritten between its markers and nowhere else."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shapeuq.core.registry import MetricSpec
from shapeuq.publisher import figures as figs
from shapeuq.publisher.bootstrap import bootstrap_mean
from shapeuq.publisher.findings import FINDINGS_BEGIN, FINDINGS_END, Finding, write_findings_block
from shapeuq.publisher.paired import compare
from shapeuq.publisher.publish import Table, TableRow, _figures


def cell(method, scenario, heart, ac, ece=0.1, **sp):
    metrics = {c: float(v) for c, v in zip(figs.AC_COLUMNS, ac)}
    metrics["ece"] = ece
    return {"experiment": "noise", "method": method, "method_label": method, "scenario": "lv_only",
            "scenario_label": scenario, "scenario_params": sp, "shape": heart, "status": "ok",
            "reference": False, "metrics": metrics, "artifacts": {}, "params": {}, "runtime_s": 1.0}


def rows_two_conditions():
    """Condition A is calibrated (AC = q), condition B overconfident (AC = q^2); two hearts each."""
    q = figs.LEVELS
    return ([cell("nuts", "lv_only[sigma=0.5]", h, q, sigma=0.5) for h in ("a", "b")]
            + [cell("nuts", "lv_only[sigma=3.0]", h, q ** 2, sigma=3.0) for h in ("a", "b")])


def test_each_condition_gets_its_own_figure_and_its_own_rows(tmp_path):
    rows = rows_two_conditions()
    seen = []

    def draw(rs, path, cond):
        seen.append((cond, {r["scenario_label"] for r in rs}, path.name))
        return figs.calibration_curves(rs, path, cond)

    made = figs.per_condition(rows, tmp_path, "noise_calibration", draw)
    assert [s[0] for s in seen] == ["lv_only[sigma=0.5]", "lv_only[sigma=3.0]"]
    assert all(labels == {cond} for cond, labels, _ in seen)  # never pooled
    assert [p.name for p in made] == ["noise_calibration_sigma-0.5.png", "noise_calibration_sigma-3.0.png"]
    assert all(Image.open(p).size[0] > 200 for p in made)
    # the curve drawn for each condition is that condition's: calibrated, then q^2 (pooled would be between)
    a, b = (figs.reliability([r for r in rows if r["scenario_label"] == c])["nuts"] for c, _, _ in seen)
    assert np.allclose(a.mean(axis=0), figs.LEVELS) and np.allclose(b.mean(axis=0), figs.LEVELS ** 2)
    # one condition: the plain file name
    assert [p.name for p in figs.per_condition(rows[:2], tmp_path, "x", draw)] == ["x.png"]


def test_publish_figures_split_noise_levels_and_normals(tmp_path):
    made = _figures("noise", rows_two_conditions(), tmp_path, lambda d: None)
    names = sorted(p.name for p in made)  # the reliability diagrams: one file, a panel per condition
    assert names == ["noise_ac_boxplots_sigma-0.5.png", "noise_ac_boxplots_sigma-3.0.png", "noise_calibration.png"]
    w, h = Image.open(tmp_path / "noise_calibration.png").size
    assert w > 1.8 * h  # two panels side by side
    assert figs.slug("surface_points[normals=oracle]") == "normals-oracle" and figs.slug("lv_only") == "lv-only"


def test_reliability_band_is_over_hearts():
    q = figs.LEVELS
    rows = [cell("m", "s", "a", q), cell("m", "s", "a", q + 0.1), cell("m", "s", "b", q - 0.2)]
    h = figs.reliability(rows)["m"]
    assert h.shape == (2, 20)  # two hearts; heart a's repetitions averaged
    assert np.allclose(h[0], q + 0.05) and np.allclose(h[1], q - 0.2)


def test_ranks_compare_rows_of_one_condition_only():
    spec = MetricSpec("err", "mm", "lower", "")
    means = (("a", "20 pts", 3.0), ("b", "20 pts", 2.0), ("a", "100 pts", 1.0), ("b", "100 pts", 1.5))
    rows = [TableRow(label=m, method=m, scenario=sc, reference=False, n_ok=8, n_cells=8,
                     values={"err": bootstrap_mean([v])}) for m, sc, v in means]
    # eight hearts per row, each row its own offset: every pair within a condition is separated
    ok = {(m, sc): [{"shape": f"h{h}", "repetition": 0, "metrics": {"err": v + 0.1 * h}} for h in range(8)]
          for m, sc, v in means}
    table = Table("sparsity", [spec], rows, rank_by="err")
    compare(table, ok, spec, "")
    assert [(r.label, r.scenario, r.rank) for r in table.rows] == [
        ("a", "20 pts", 2), ("b", "20 pts", 1), ("a", "100 pts", 1), ("b", "100 pts", 2)]


def test_findings_block_rewrites_only_between_its_markers(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\nbefore\n{FINDINGS_BEGIN}\nstale numbers 1.23\n{FINDINGS_END}\nafter\n")
    found = [Finding("sparsity", "error falls", "agrees", "rho = -0.9.")]
    prov = {"suite": "default", "cells": 12, "git_revision": "abc", "date": "today"}
    board = tmp_path / "leaderboard" / "README.md"
    write_findings_block(readme, found, prov, board)
    text = readme.read_text()
    assert text.startswith("# title\n\nbefore\n" + FINDINGS_BEGIN) and text.endswith(FINDINGS_END + "\nafter\n")
    assert "stale" not in text and "**sparsity** — error falls: **agrees**. rho = -0.9." in text
    assert "[leaderboard/README.md](leaderboard/README.md)" in text and "suite default, 12 cells" in text
    write_findings_block(readme, found, prov, board)
    assert readme.read_text() == text  # idempotent
    readme.write_text("# no markers\n")
    with pytest.raises(ValueError, match="has no findings block.*--no-readme"):
        write_findings_block(readme, found, prov, board)


def test_repository_readme_has_a_findings_block():
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert text.count(FINDINGS_BEGIN) == 1 and text.count(FINDINGS_END) == 1
    assert text.index(FINDINGS_BEGIN) < text.index(FINDINGS_END)
