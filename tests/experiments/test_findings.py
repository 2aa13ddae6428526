"""The paper's claims are checked from rows: clear trends agree, flat or reversed ones do not."""

import numpy as np

from shapeuq.experiments.noise import noise_finding
from shapeuq.experiments.ood import ood_finding
from shapeuq.experiments.samplers import localisation_finding, samplers_finding
from shapeuq.experiments.sparsity import sparsity_finding
from shapeuq.experiments.wellspecified import wellspecified_finding
from shapeuq.publisher.findings import findings
from shapeuq.metrics.calibration import LEVELS, level_column


def row(exp, method, metrics, label=None, status="ok", error=None, scenario="sc", shape="test-0", **sp):
    return {"experiment": exp, "method": method, "method_label": label or method, "status": status,
            "error": error, "reference": False, "metrics": metrics, "scenario": scenario,
            "scenario_label": scenario, "scenario_params": sp, "diagnostics": {}, "shape": shape}


def test_sparsity_trend_verdicts():
    falling = [row("sparsity", "nuts", {"abs_sdf_nodes_mm": 3 - 0.4 * lv, "mean_std_mm": 2 - 0.3 * lv}, level=lv)
               for lv in range(1, 6)]
    rising = [row("sparsity", "nuts", {"abs_sdf_nodes_mm": lv, "mean_std_mm": lv}, level=lv) for lv in range(1, 6)]
    assert sparsity_finding(falling).verdict == "agrees"
    assert sparsity_finding(rising).verdict == "disagrees"
    assert sparsity_finding(falling[:2]).verdict == "not enough cells"


def test_samplers_and_noise_verdicts():
    good = [row("samplers", "nuts-numpyro", {"ece": 0.05}), row("samplers", "laplace", {"ece": 0.08})]
    mixed = good + [row("samplers", "hmc-pyro", {"ece": 0.3})]
    assert samplers_finding(good).verdict == "agrees" and samplers_finding(mixed).verdict == "partly agrees"
    inferred = [row("noise", "nuts-numpyro", {"zeta2_mean": s * s + 0.1, "ece": 0.05}, label="inf", sigma=s)
                for s in (0.5, 1.0, 2.0, 3.0)]
    fixed = [row("noise", "nuts-numpyro", {"ece": 0.2}, label="fixed", sigma=s) for s in (0.5, 1.0, 2.0, 3.0)]
    assert noise_finding(inferred + fixed).verdict == "agrees"
    assert {f.experiment for f in findings(inferred + fixed + good)} == {"noise", "samplers", "localisation"}


def _control_row(method, ac_shift, shape):
    m = {level_column(q): min(1.0, max(0.0, q + ac_shift)) for q in LEVELS}
    m.update(ece=abs(ac_shift) + 0.05, ece_floor=0.07, **{f"sbc_rank_pc{j}": (3 * j + int(shape[-1])) % 20
                                                         for j in range(1, 5)})
    return row("wellspecified", method, m, shape=shape)


def test_control_pools_replicates_and_needs_six():
    calibrated = [_control_row("nuts", 0.0, f"draw-{i}") for i in range(6)]
    narrow = [_control_row("hmc", -0.1, f"draw-{i}") for i in range(6)]
    assert wellspecified_finding(calibrated).verdict == "agrees"
    assert wellspecified_finding(calibrated + narrow).verdict == "partly agrees"
    assert wellspecified_finding(calibrated[:5]).verdict == "not enough cells"
    assert "nuts 0.000 (6 replicates; one replicate 0.050, floor 0.070" in wellspecified_finding(calibrated).evidence


def test_localisation_goals_are_all_needed():
    good = row("samplers", "nuts-numpyro", {"ece": 0.04, "spearman_std_err": 0.5, "ause": 0.2, "ause_const": 0.5})
    weak = row("samplers", "laplace", {"ece": 0.03, "spearman_std_err": 0.2, "ause": 0.4, "ause_const": 0.5})
    assert localisation_finding([good, weak]).verdict == "agrees" and "best: nuts-numpyro" in localisation_finding([good, weak]).evidence
    assert localisation_finding([weak]).verdict == "partly agrees"
    assert localisation_finding([row("samplers", "spsr", {"ece": 0.01})]).verdict == "not enough cells"


def test_ood_compares_pathological_with_healthy_rows_of_the_same_method():
    healthy = [row("samplers", "nuts", {"mean_std_mm": 1.0, "crps_mm": 0.5, "ause": 0.3}, shape=f"test-{i}")
               for i in range(4)]
    wider = [row("ood", "nuts", {"mean_std_mm": 1.8, "crps_mm": 1.5, "ause": 0.35}, shape=s) for s in ("dcm-0", "hcm-0")]
    flat = [row("ood", "nuts", {"mean_std_mm": 1.1, "crps_mm": 1.5, "ause": 0.35}, shape=s) for s in ("dcm-0", "hcm-0")]
    assert ood_finding(healthy + wider).verdict == "agrees" and "x1.80" in ood_finding(healthy + wider).evidence
    assert ood_finding(healthy + flat).verdict == "disagrees"
    assert ood_finding(wider).verdict == "not enough cells"
