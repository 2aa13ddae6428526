"""The per-cell time breakdown: exclusive phases that add up, in every ok row; the estimate's pieces."""

import time

import pytest
from harness_helpers import TOY_SUITE

from shapeuq.core import timing
from shapeuq.core.timing import PHASES
from shapeuq.runners.cell import run_cell
from shapeuq.runners.estimate import fit_work, makespan
from shapeuq.runners.suite import load_suite


def test_nested_phases_are_exclusive_and_add_up():
    clock = timing.start()
    try:
        with timing.phase("fit"):
            time.sleep(0.02)
            with timing.phase("mesh"):
                time.sleep(0.03)
            time.sleep(0.01)
        clock.add("overhead", 0.5)
    finally:
        timing.stop()
    diag = clock.diagnostics()
    assert 0.03 <= diag["time.mesh_s"] < 0.03 + 0.02 + 0.01  # the inner block only
    assert 0.03 <= diag["time.fit_s"] < 0.03 + 0.03  # the outer block without the inner one
    assert diag["time.overhead_s"] >= 0.5
    assert diag["time.total_s"] == pytest.approx(sum(diag[f"time.{p}_s"] for p in PHASES))


def test_phase_without_a_breakdown_does_nothing():
    assert timing.current() is None
    with timing.phase("fit"):
        pass
    assert timing.current() is None


def test_ok_rows_carry_a_breakdown_that_sums_to_the_total(discovered):
    cells = [c for c in load_suite(str(TOY_SUITE)).cells if c.method_label in ("toy-mean", "toy-truth")]
    assert cells
    for cell in cells:
        result = run_cell(cell, import_s=0.25)
        assert result.ok, result.error
        d = result.diagnostics
        parts = [d[f"time.{p}_s"] for p in PHASES]
        assert all(v >= 0 for v in parts)
        assert d["time.total_s"] == pytest.approx(sum(parts))
        assert d["time.import_s"] >= 0.25  # the worker's imports before the cell
        assert d["time.fit_s"] == pytest.approx(result.runtime_s, abs=0.05)
        assert d["time.total_s"] >= d["metrics_s"]
    assert timing.current() is None  # run_cell leaves no breakdown running


def test_fit_work_scales_with_iterations_and_points():
    base = fit_work("nuts", {"chains": 2, "warmup": 50, "samples": 100}, {"n": 100})
    assert fit_work("nuts", {"chains": 20, "warmup": 100, "samples": 500}, {"n": 200}) == pytest.approx(
        base * 10 * 4 * 2)
    assert fit_work("spsr", {"grid": 64}, {}) == 8 * fit_work("spsr", {"grid": 32}, {})
    assert fit_work("oracle", {}, {"n": 100}) == 1.0


def test_makespan_is_a_list_schedule():
    assert makespan([1, 1, 2], 2) == 2  # longest first (in the given order it would be 3)
    assert makespan([3, 3, 2, 2], 2) == 5
    assert makespan([5, 1, 1], 64) == 5
    assert makespan([1, 1], 1, startup_s=2) == 4
    with pytest.raises(ValueError):
        makespan([1], 0)


def test_estimate_reproduces_the_measured_cells_and_scales_the_fit(discovered):
    import dataclasses

    from shapeuq.runners.estimate import estimate, report

    cells = [c for c in load_suite(str(TOY_SUITE)).cells if c.method_label == "toy-mean"]
    rows = []
    for cell in cells:
        r = run_cell(cell)
        rows.append({**vars(r), "experiment": cell.experiment, "method_label": cell.method_label, "method": cell.method,
                     "params": cell.params, "scenario_params": cell.scenario_params,
                     "definition": cell.definition()})
    est = estimate(cells, rows)
    measured = sum(r["diagnostics"]["time.total_s"] - r["diagnostics"]["time.import_s"] for r in rows) / len(rows)
    assert [c.matched for c in est.cells] == ["experiment"] * len(cells)
    assert est.cells[0].seconds == pytest.approx(measured, rel=1e-9)
    # a sampler's fit scales with observed points and iterations, the rest stays as measured
    sampler = {"chains": 2, "warmup": 10, "samples": 10}
    rows_n = [{**r, "params": sampler, "scenario_params": {**r["scenario_params"], "n": 100}} for r in rows]
    same = dataclasses.replace(cells[0], params=sampler, scenario_params=rows_n[0]["scenario_params"])
    bigger = dataclasses.replace(same, params={**sampler, "chains": 4}, scenario_params={"n": 300})
    one, two = estimate([same, bigger], rows_n).cells
    assert two.phases["fit"] == pytest.approx(6 * one.phases["fit"])
    assert two.seconds - one.seconds == pytest.approx(5 * one.phases["fit"])
    unknown = dataclasses.replace(cells[0], method="nope", method_label="nope")
    lines = report(estimate([unknown], rows), "toy", [2], startup_s=1.0)
    assert any("no measured row" in line for line in lines)


def test_a_workers_first_cell_pays_its_imports(discovered, tmp_path):
    from shapeuq.runners.execute import run_plan
    from shapeuq.runners.store import Store

    cells = [c for c in load_suite(str(TOY_SUITE)).cells if c.method_label == "toy-mean"]
    with Store(tmp_path) as store:
        run_plan(cells, store, suite="toy", jobs=1, quiet=True)
        rows = sorted(store.rows(suite="toy"), key=lambda r: r["diagnostics"]["worker_cell"])
    assert len(rows) >= 2 and all(r["status"] == "ok" for r in rows)
    first, later = rows[0]["diagnostics"], rows[1]["diagnostics"]
    assert first["worker_cell"] == 1 and first["time.import_s"] > 10 * later["time.import_s"]
    assert all(r["diagnostics"]["time.total_s"] > 0 for r in rows)
