"""The paper's claims are checked from rows: clear trends agree, flat or reversed ones do not."""

from shapeuq.leaderboard.findings import findings, noise, samplers, sparsity


def row(exp, method, metrics, label=None, status="ok", error=None, scenario="sc", **sp):
    return {"experiment": exp, "method": method, "method_label": label or method, "status": status,
            "error": error, "reference": False, "metrics": metrics, "scenario": scenario,
            "scenario_label": scenario, "scenario_params": sp, "diagnostics": {}}


def test_sparsity_trend_verdicts():
    falling = [row("sparsity", "nuts", {"abs_sdf_nodes_mm": 3 - 0.4 * lv, "mean_std_mm": 2 - 0.3 * lv}, level=lv)
               for lv in range(1, 6)]
    rising = [row("sparsity", "nuts", {"abs_sdf_nodes_mm": lv, "mean_std_mm": lv}, level=lv) for lv in range(1, 6)]
    assert sparsity(falling).verdict == "agrees"
    assert sparsity(rising).verdict == "disagrees"
    assert sparsity(falling[:2]).verdict == "not enough cells"


def test_samplers_and_noise_verdicts():
    good = [row("samplers", "nuts-numpyro", {"ece": 0.05}), row("samplers", "laplace", {"ece": 0.08})]
    mixed = good + [row("samplers", "hmc-pyro", {"ece": 0.3})]
    assert samplers(good).verdict == "agrees" and samplers(mixed).verdict == "partly agrees"
    inferred = [row("noise", "nuts-numpyro", {"zeta2_mean": s * s + 0.1, "ece": 0.05}, label="inf", sigma=s)
                for s in (0.5, 1.0, 2.0, 3.0)]
    fixed = [row("noise", "nuts-numpyro", {"ece": 0.2}, label="fixed", sigma=s) for s in (0.5, 1.0, 2.0, 3.0)]
    assert noise(inferred + fixed).verdict == "agrees"
    assert {f.experiment for f in findings(inferred + fixed + good)} == {"noise", "samplers"}


def test_baseline_refusals_are_counted():
    rows = [row("baselines", "spsr", {}, status="skipped", error="ObservationError: needs oriented normals"),
            row("multichamber", "bssd", {"cd_lv_endo_mm": 0.7}, scenario="lv_only")]
    (found,) = findings(rows)
    assert found.verdict == "agrees" and "1 cells without normals" in found.evidence
