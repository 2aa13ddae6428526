"""Reruns: a cell is reused while its definition holds and recomputed when any part changes;
non-finite scores fail the cell."""

import pytest
from harness_helpers import toy_suite

from shapeuq.core.registry import EXPERIMENTS, METHODS
from shapeuq.runners.execute import run_plan
from shapeuq.runners.store import Store
from shapeuq.runners.suite import load_suite


def run(root, path):
    suite = load_suite(str(path))
    with Store(root) as store:
        computed = run_plan(suite.cells, store, suite=suite.name, jobs=1, quiet=True)
        return sum(computed.values()), store.counts(suite.name)["toy"], store.rows(suite=suite.name)


def test_changed_definition_recomputes_unchanged_reuses(discovered, tmp_path, monkeypatch):
    path = toy_suite(tmp_path, ['method = "toy-mean"'])
    root = tmp_path / "results"
    computed, counts, rows = run(root, path)
    assert computed == 2 and counts["ok"] == 2
    assert run(root, path)[0] == 0  # nothing changed: both cells reused
    monkeypatch.setitem(EXPERIMENTS.get("toy").metric_options, "toy-error", {"scale": 4.0})
    computed, counts, new = run(root, path)
    assert computed == 2 and counts == {"ok": 2, "failed": 0, "timeout": 0, "skipped": 0, "unscored": 0}
    assert [r["metrics"]["toy_abs"] for r in new] == pytest.approx([2 * r["metrics"]["toy_abs"] for r in rows])
    monkeypatch.setattr(METHODS.get("toy-mean"), "version", "2")
    computed, counts, _ = run(root, path)
    assert computed == 2 and counts["ok"] == 2  # the superseded rows are not counted


def test_infinite_predictive_fails_the_cell(discovered, tmp_path):
    _, counts, rows = run(tmp_path / "results", toy_suite(tmp_path, ['method = "toy-inf"']))
    assert counts["failed"] == 2 and counts["ok"] == 0
    assert "ToyRecon._predictive returned a non-finite std (inf) at 6 of 6 points" in rows[0]["error"]


def test_sigkilled_runner_is_marked_killed_on_the_next_run(discovered, tmp_path, capsys):
    import signal

    from harness_helpers import runner, wait_rows

    from shapeuq.cli import main

    path = toy_suite(tmp_path, ['method = "toy-mean"\nparams = { sleep_s = 0.4 }'], reps=2)
    root = tmp_path / "results"
    proc = runner(root, str(path), "--jobs", "1")
    wait_rows(root, 1, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert main(["run", str(path), "--plugin", "shapeuq_testplugin", "--results", str(root), "--quiet"]) == 0
    with Store(root, create=False) as store:
        killed, resumed = store.runs()
        assert store.counts("toyrun")["toy"]["ok"] == 4
    assert killed["outcome"] == "killed" and killed["computed"] >= 1 and killed["wall_s"] > 0.3
    assert killed["finished_at"] > killed["started_at"]
    assert resumed["outcome"] == "complete" and resumed["computed"] == 4 - killed["computed"]
