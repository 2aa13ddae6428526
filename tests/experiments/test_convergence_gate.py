"""The convergence gate in the harness and the leaderboard: unconverged cells are stored ok and
marked, shown and counted, never ranked and never in a finding."""

import numpy as np

from shapeuq.core.status import Status
from shapeuq.metrics.convergence import chain_diagnostics


class _FakeStore:
    """The two read calls `build_tables` makes, over hand-made rows."""

    def __init__(self, rows):
        self._rows = rows

    def columns(self):
        return [{"name": "err", "unit": "", "direction": "lower", "doc": "", "function": "toy"},
                {"name": "converged", "unit": "", "direction": "info", "doc": "", "function": "sampling"}]

    def rows(self, suite=None):
        return self._rows


def _row(label, shape, err, converged=None, reason_metrics=None):
    metrics = {"err": err, **(reason_metrics or {})}
    if converged is not None:
        metrics["converged"] = float(converged)
    return {"experiment": "gate-toy", "method": label, "method_label": label, "scenario_label": "s", "shape": shape,
            "status": Status.OK, "error": None, "metrics": metrics, "diagnostics": {}, "reference": False,
            "runtime_s": 1.0, "repetition": 0}


def test_unconverged_rows_are_shown_counted_and_not_ranked():
    from shapeuq.publisher.publish import build_tables, markdown_table, table_notes

    stuck = {"rhat_max": 1.2, "ess_bulk_min": 30.0, "ess_tail_min": 500.0, "divergences": 0.0}
    rows = ([_row("good-mcmc", f"h{i}", 2.0, 1) for i in range(3)]
            + [_row("bad-mcmc", "h0", 0.5, 0, stuck)] + [_row("bad-mcmc", f"h{i}", 0.5, 1) for i in (1, 2)]
            + [_row("laplace", f"h{i}", 1.0) for i in range(3)])  # no gate for i.i.d. draws
    table = build_tables(_FakeStore(rows))["gate-toy"]
    by = {r.label: r for r in table.rows}
    assert (by["bad-mcmc"].n_gated, by["bad-mcmc"].n_converged) == (3, 2) and by["bad-mcmc"].rank is None
    # the best mean (0.5) is not ranked; the others are (ties are the paired tests' business)
    assert by["laplace"].rank is not None and by["good-mcmc"].rank is not None
    assert by["laplace"].rank <= by["good-mcmc"].rank
    assert by["bad-mcmc"].mean("err") == 0.5  # shown: its mean over every ok cell
    assert any("unconverged: R-hat 1.200 > 1.01; bulk ESS 30 < 400" in n for n in by["bad-mcmc"].reasons)
    text = "\n".join(markdown_table(table))
    assert "3/3 (2 converged)" in text and "3/3 (3 converged)" in text
    assert any("1 such rows" in n for n in table_notes(table))


def test_unconverged_cells_never_enter_a_finding(monkeypatch):
    from shapeuq.publisher import findings as findings_mod

    seen = []

    def check(rows):
        seen.append([r["method_label"] for r in rows])
        return findings_mod.Finding("gate-toy", "a claim", "agrees", "what the check read")

    class _Show:
        findings = (check,)

    monkeypatch.setattr(findings_mod, "presentation", lambda exp: _Show())
    findings_mod.findings([_row("good", "h0", 1.0, 1), _row("bad", "h0", 1.0, 0), _row("laplace", "h0", 1.0)])
    assert seen == [["good", "laplace"]]


def test_the_harness_marks_the_cell_with_the_reason():
    from shapeuq.core.types import Predictive, Reconstruction
    from shapeuq.runners.cell import Scores, assemble

    class _Rec(Reconstruction):
        def _predictive(self, points, surface):
            return Predictive.point(np.zeros(len(points)))

        def _mesh(self, surface, resolution):
            raise ValueError("no mesh")

    class _Cell:
        method = "toy"

    stuck = np.random.default_rng(0).standard_normal((4, 200, 2)) + np.arange(4)[:, None, None]
    scores = Scores()
    scores.metrics.update(chain_diagnostics(stuck), divergences=0.0, converged=0.0)
    diagnostics, _ = assemble(_Cell(), _Rec((0,)), scores, {})
    assert diagnostics["unconverged"].startswith("R-hat ")
    ok = Scores()
    ok.metrics.update(converged=1.0)
    assert "unconverged" not in assemble(_Cell(), _Rec((0,)), ok, {})[0]
