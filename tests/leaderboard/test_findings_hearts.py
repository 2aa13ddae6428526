"""A finding from fewer than three hearts gives no verdict; it says how many hearts it had."""

from shapeuq.experiments.samplers import samplers_finding
from shapeuq.publisher.findings import MIN_HEARTS, Finding, findings, too_few_hearts


def row(shape, ece=0.05, method="nuts-numpyro", status="ok"):
    return {"experiment": "samplers", "method": method, "method_label": method, "status": status, "error": None,
            "reference": False, "metrics": {"ece": ece}, "scenario": "sc", "scenario_label": "sc",
            "scenario_params": {}, "diagnostics": {}, "shape": shape}


def test_one_heart_gives_no_verdict_but_keeps_the_numbers():
    (found,) = [f for f in findings([row("test-0")]) if f.experiment == "samplers"]
    assert found.verdict == "not enough hearts (n=1)"
    assert "test-0" in found.evidence and "'agrees'" in found.evidence and "nuts-numpyro 0.050" in found.evidence
    assert "**not enough hearts (n=1)**" in found.markdown()


def test_three_hearts_give_the_checks_verdict():
    rows = [row(f"test-{i}") for i in range(MIN_HEARTS)]
    (found,) = [f for f in findings(rows) if f.experiment == "samplers"]
    assert found == samplers_finding(rows) and found.verdict == "agrees"
    two = [f for f in findings(rows[:2]) if f.experiment == "samplers"][0]
    assert two.verdict == "not enough hearts (n=2)"


def test_only_ok_cells_count_and_no_verdict_stays_as_it_is():
    rows = [row("test-0"), row("test-1"), row("test-2", status="failed")]
    assert [f for f in findings(rows) if f.experiment == "samplers"][0].verdict == "not enough hearts (n=2)"
    missing = Finding("x", "claim", "not enough cells", "no cell")
    assert too_few_hearts(missing, ["test-0"]) == missing
