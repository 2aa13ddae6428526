"""The baselines finding tests what the rows can show: refusals where a cell gives a baseline no
normals (in any experiment), the uncovered RV where it observes the LV only."""

from shapeuq.experiments.baselines import baselines_finding


def row(exp, method, metrics, status="ok", error=None, scenario="surface_points", normals="oracle", shape="test-0"):
    return {"experiment": exp, "method": method, "method_label": method, "status": status, "error": error,
            "reference": False, "metrics": metrics, "scenario": scenario, "scenario_label": scenario,
            "scenario_params": {"normals": normals}, "diagnostics": {}, "shape": shape}


REFUSED = row("sparsity", "spsr", {}, status="skipped", error="ObservationError: SPSR needs oriented normals",
              scenario="sparsity", normals="none")
LV_ONLY = row("multichamber", "bssd", {"cd_lv_endo_mm": 0.7, "cd_lv_epi_mm": 0.8}, scenario="lv_only")
WITH_NORMALS = row("baselines", "spsr", {"cd_lv_endo_mm": 0.5, "cd_rv_endo_mm": 0.9})


def test_refusals_in_other_experiments_and_the_uncovered_rv_agree():
    found = baselines_finding([REFUSED, LV_ONLY, WITH_NORMALS])
    assert found.verdict == "agrees"
    assert "1/1 cells without normals were refused" in found.evidence and "1/1 LV-only cells" in found.evidence
    assert "need normals" in found.claim


def test_a_suite_without_normal_free_cells_tests_the_coverage_alone():
    found = baselines_finding([LV_ONLY, WITH_NORMALS])  # the default suite: normals everywhere
    assert found.verdict == "agrees" and found.claim == "the baselines cannot cover an unobserved chamber"
    assert "not tested here" in found.evidence


def test_a_baseline_that_runs_without_normals_or_covers_the_rv_disagrees():
    ran = row("sparsity", "geospsr", {"cd_lv_endo_mm": 1.0}, scenario="sparsity", normals="none")
    assert baselines_finding([ran, LV_ONLY]).verdict == "disagrees"
    covered = row("multichamber", "spsr", {"cd_lv_endo_mm": 0.7, "cd_rv_epi_mm": 3.0}, scenario="lv_only")
    assert baselines_finding([REFUSED, covered]).verdict == "disagrees"


def test_nothing_to_test_says_so():
    assert baselines_finding([WITH_NORMALS]).verdict == "not enough cells"
    assert baselines_finding([row("samplers", "laplace", {})]).verdict == "not enough cells"
