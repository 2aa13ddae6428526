"""The smoke suite runs every experiment end to end; the published leaderboard shows all of it."""

import csv
from collections import Counter

import pytest

from shapeuq.runners.store import Store
from shapeuq.runners.suite import load_suite

EXPERIMENTS = ("sparsity", "samplers", "cost", "multichamber", "baselines", "noise", "wellspecified", "real",
               "heldout-check")


def test_every_experiment_and_method_ran(smoke_results):
    rows = Store(smoke_results, create=False).rows(suite="smoke")
    planned = load_suite("smoke").cells
    assert len(rows) == len(planned) and {r["key"] for r in rows} == {c.key for c in planned}
    assert {r["experiment"] for r in rows} == set(EXPERIMENTS)
    status = Counter((r["experiment"], r["method"], r["status"]) for r in rows)
    failed = [(r["experiment"], r["method_label"], (r["error"] or "").strip().splitlines()[-1:]) for r in rows
              if r["status"] in ("failed", "timeout")]
    assert not failed, failed
    # the baselines refuse observations without normals, before any work
    assert status[("sparsity", "spsr", "skipped")] == 2
    for exp in EXPERIMENTS:
        assert any(r["status"] == "ok" for r in rows if r["experiment"] == exp), exp


def test_experiment_specific_scores(smoke_results):
    rows = [r for r in Store(smoke_results, create=False).rows(suite="smoke") if r["status"] == "ok"]
    by = {(r["experiment"], r["method_label"], r["scenario_label"]): r for r in rows}
    sparsity = [r for r in rows if r["experiment"] == "sparsity" and r["method"] == "nuts-numpyro"]
    assert {r["scenario_params"]["level"] for r in sparsity} == {1, 5}
    assert all("node_abs_sdf" in r["artifacts"] for r in sparsity)
    inferred = [r for r in rows if r["experiment"] == "noise" and "inferred" in r["method_label"]]
    assert inferred and all(0 < r["metrics"]["zeta2_mean"] < 10 for r in inferred)
    fixed = [r for r in rows if r["experiment"] == "noise" and "zeta2 = 1" in r["method_label"]]
    assert fixed and all("zeta2_mean" not in r["metrics"] for r in fixed)
    nuts = by[("multichamber", "nuts-numpyro", "lv_only")]
    assert "rv_cert_precision" in nuts["metrics"] and "rv_certainty_slice" in nuts["artifacts"]
    bssd = by[("multichamber", "bssd", "lv_only")]
    assert "cd_lv_endo_mm" in bssd["metrics"] and "cd_rv_endo_mm" not in bssd["metrics"]  # RV not covered
    spsr = [r for r in rows if r["experiment"] == "baselines" and r["method"] == "spsr"]
    assert len(spsr) == 2
    # SPSR's mesh keeps only closed components near the data; a surface it leaves open has no mesh, and
    # the mesh-node scores say so instead of scoring nodes it does not claim
    for r in spsr:
        for fn, cols in (("calibration", {"ece", "ece_dist"}), ("spsr_nodes", {"ece_on_spsr_nodes"})):
            assert cols <= set(r["metrics"]) or "empty" in r["diagnostics"].get(f"metric_error.{fn}", ""), (fn, r)
    oracle = next(r for r in spsr if "oracle" in r["scenario_label"])
    assert {"ece", "ece_dist", "ece_on_spsr_nodes"} <= set(oracle["metrics"])
    cost = [r for r in rows if r["experiment"] == "cost" and r["method"] == "nuts-numpyro"]
    assert sorted(r["params"]["samples"] for r in cost) == [10, 20]
    assert all(r["metrics"]["grad_evals"] > 0 and r["metrics"]["ess_bulk_mean"] > 0 for r in cost)


def test_leaderboard_tables(smoke_board):
    readme = (smoke_board / "README.md").read_text()
    for exp in EXPERIMENTS:
        assert (smoke_board / f"{exp}.md").exists()
        with open(smoke_board / f"{exp}.csv") as fh:
            table = list(csv.DictReader(fh))
        assert table and all(r["cells"] for r in table)
        assert f"](figures/{exp}_calibration.png)" in readme or exp in ("cost", "multichamber")
    samplers = {r["label"]: r for r in csv.DictReader(open(smoke_board / "samplers.csv"))}
    assert samplers["oracle"]["reference"] == "1" and samplers["laplace"]["reference"] == "0"
    assert samplers["oracle"]["rank"] == "" and samplers["laplace"]["rank"] != ""
    sparsity = list(csv.DictReader(open(smoke_board / "sparsity.csv")))
    refused = [r for r in sparsity if r["method"] == "spsr"]
    assert refused and all(r["cells_ok"] == "0" and "needs oriented normals" in r["notes"] for r in refused)
    assert "ece ↓" in readme and "[mm]" in readme and "## Provenance" in readme
    for fig in ("sparsity_boxplots.png", "noise_zeta2.png", "multichamber_certainty.png",
                "samplers_ac_boxplots.png"):
        assert (smoke_board / "figures" / fig).stat().st_size > 5000, fig


def test_html_page_in_headless_chromium(smoke_board, browser_page, tmp_path):
    page = browser_page
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto((smoke_board / "index.html").as_uri())
    tables = page.eval_on_selector_all("table.sortable", "ts => ts.map(t => t.id)")
    # one table per experiment, plus the control's pooled tables (sections "<experiment>-extra")
    sections = page.eval_on_selector_all("h2", "hs => hs.map(h => h.id)")
    assert set(EXPERIMENTS) <= set(sections)
    assert len(tables) == len(EXPERIMENTS) + sum(s.endswith("-extra") for s in sections)
    for exp in EXPERIMENTS:
        with open(smoke_board / f"{exp}.csv") as fh:
            n_rows = len(list(csv.DictReader(fh)))
        shown = page.eval_on_selector_all(f"#{exp} + table tbody tr", "rs => rs.length")
        assert shown == n_rows, exp
    # sort the samplers table by its method column, both ways: the rows reorder
    col = "#samplers + table tbody tr"
    names = lambda: page.eval_on_selector_all(col, "rs => rs.map(r => r.cells[1].textContent)")  # noqa: E731
    before = names()
    page.click("#samplers + table th:nth-child(2)")
    asc = names()
    page.click("#samplers + table th:nth-child(2)")
    desc = names()
    assert asc == sorted(before) and desc == asc[::-1] and asc != before
    assert all(u.startswith("file://") or u.startswith("data:") for u in requests), requests
    page.screenshot(path=str(tmp_path / "leaderboard.png"), full_page=True)
    assert (tmp_path / "leaderboard.png").stat().st_size > 10000


@pytest.mark.parametrize("status", ["failed", "timeout", "skipped", "unscored"])
def test_builder_reports_missing_cells(tmp_path, status):
    """A row whose cells all failed/timed out/skipped shows '—' with the reason; nothing is averaged away."""
    from shapeuq.publisher.publish import build_tables
    from shapeuq.runners.result import CellResult
    from shapeuq.runners.suite import Cell

    store = Store(tmp_path)
    cells = []
    for i, (method, st) in enumerate([("good", "ok"), ("good", "ok"), ("bad", status), ("bad", "ok")]):
        cell = Cell(suite="t", experiment="builder-only", method=method, method_label=method, params={}, method_version="1",
                    dataset="d", shape=f"s{i}", scenario="sc", scenario_label="sc", scenario_params={},
                    repetition=0, seed=0, atlas="tiny", timeout_s=10, metrics=(), metric_options={}, modules=(),
                    reference=False).with_key()
        cells.append(cell)
        metrics = {"m": float(i)} if st == "ok" else {}
        store.write(cell, CellResult(cell.key, st, metrics=metrics, runtime_s=1.0,
                                     error="ValueError: boom" if st != "ok" else None))
    store.plan("t", cells, [("m", "mm", "lower", "", "toy", 0)])
    table = build_tables(store, "t")["builder-only"]  # an unregistered experiment: the default layout
    good, bad = table.rows
    assert good.values["m"].mean == 0.5 and good.values["m"].n == 2 and good.n_ok == 2
    assert bad.values["m"].mean == 3.0 and bad.values["m"].n == 1 and (bad.n_ok, bad.n_cells) == (1, 2)
    assert bad.reasons and bad.reasons[0].startswith(f"1x {status}")
    assert good.rank == 1 and bad.rank == 1  # no common cells: no paired test separates them, so they tie
