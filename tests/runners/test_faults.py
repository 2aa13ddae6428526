"""Fault injection through the real runner: every fault's status and reason, a dead worker's cell
retried once (a timeout never), worker recycling by memory mappings, SIGKILL of the runner + resume.

The faulty methods are `toy-fault` (tests/runners/plugins/shapeuq_faultplugin.py); test_execute.py
covers the plain fault kinds once, determinism, SIGINT/SIGTERM and Dask == local.
"""

import os
import signal
import time

import pytest
from harness_helpers import children, runner, toy_suite, wait_rows

from shapeuq.runners import worker as worker_mod
from shapeuq.cli import main
from shapeuq.runners.execute import run_plan
from shapeuq.runners.store import Store
from shapeuq.runners.suite import load_suite

PLUGIN = "shapeuq_faultplugin"
TIMEOUT_S = 1.5

# label -> (params, status, reason fragments, attempts)
FAULTS = {
    "ok": ({"fault": "none"}, "ok", [], 1),
    "raise": ({"fault": "raise"}, "failed", ["RuntimeError: toy-fault raised on purpose", "Traceback"], 1),
    "hang": ({"fault": "hang"}, "timeout", [f"time limit of {TIMEOUT_S:g} s"], 1),
    "abort": ({"fault": "abort"}, "failed",
              ["worker process died with SIGABRT (retried after worker process died with SIGABRT)"], 2),
    "segv": ({"fault": "segv"}, "failed",
             ["worker process died with SIGSEGV (retried after worker process died with SIGSEGV)"], 2),
    "segv-once": ({"fault": "segv", "once": True}, "ok", [], 2),
    "killed": ({"fault": "kill"}, "failed", ["died with SIGKILL (out of memory?) (retried after"], 2),
    "memory": ({"fault": "memory"}, "failed", ["MemoryError"], 1),
    "nan": ({"fault": "nan"}, "failed", ["returned NaN in metric column 'toy_abs'"], 1),
    "short": ({"fault": "short"}, "failed",
              ["ShortRecon._predictive returned 5 values for 6 points of surface 'lv_endo'"], 1),
}


@pytest.fixture(scope="module")
def faults(discovered):
    from shapeuq.runners.discovery import discover

    return discover((PLUGIN,))


def entry(label, log=None, **params):
    """A TOML method entry of toy-fault (with an attempt log, when given)."""
    if log is not None:
        params["log"] = str(log)
    inline = ", ".join(f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v).replace(chr(39), chr(34))}"
                       for k, v in params.items())
    return f'method = "toy-fault"\nlabel = "{label}"\nparams = {{ {inline} }}'


def comparable(rows):
    """What must not depend on which worker (or which attempt, or which run) computed a row."""
    return {r["key"]: (r["status"], r["metrics"], r["artifacts"], r["diagnostics"].get("radius")) for r in rows}


def attempts(log):
    return len(log.read_text().split()) if log.exists() else 0


def check_unique(store, cells):
    keys = [r[0] for r in store.db.execute("SELECT key FROM cells")]
    assert len(keys) == len(set(keys)) and set(keys) == {c.key for c in cells}


@pytest.fixture(scope="module")
def fault_rows(faults, tmp_path_factory):
    root = tmp_path_factory.mktemp("toy-fault")
    entries = [entry(label, root / f"{label}.log", **params) for label, (params, *_) in FAULTS.items()]
    path = toy_suite(root, entries, timeout_s=TIMEOUT_S, shapes='["s0"]')
    cells = load_suite(str(path)).cells
    with Store(root / "res") as store:
        counts = run_plan(cells, store, suite="toyrun", jobs=2, quiet=True)
        rows = {r["method_label"]: r for r in store.rows(suite="toyrun")}
        check_unique(store, cells)
    return root, counts, rows


def test_each_fault_has_its_status_reason_and_attempts(fault_rows):
    root, counts, rows = fault_rows
    assert set(rows) == set(FAULTS)
    for label, (_, status, reasons, n) in FAULTS.items():
        row = rows[label]
        assert row["status"] == status, (label, row["error"])
        for reason in reasons:
            assert reason in row["error"], (label, row["error"])
        assert attempts(root / f"{label}.log") == n, label  # a dead worker's cell runs twice, nothing else
        assert ("retried" in row["diagnostics"]) == (n == 2), label
    assert counts == {"ok": 2, "failed": 7, "timeout": 1, "skipped": 0, "unscored": 0}
    assert "retried" not in rows["hang"]["error"]


def test_a_cell_that_survives_its_retry_is_ok_and_says_so(fault_rows):
    _, _, rows = fault_rows
    row = rows["segv-once"]
    assert row["error"] is None and row["metrics"]["toy_abs"] >= 0
    assert row["diagnostics"]["retried"] == "retried after worker process died with SIGSEGV"
    assert row["metrics"] == rows["ok"]["metrics"]  # same cell definition apart from the fault: same numbers


def test_rows_report_the_workers_memory_mappings(fault_rows):
    _, _, rows = fault_rows
    for label in ("ok", "raise", "memory", "nan"):  # results that came back from a worker
        diag = rows[label]["diagnostics"]
        assert diag["worker_maps"] > 10 and diag["worker_pid"] > 0 and diag["worker_cell"] >= 1, label


def test_recycle_limit_default_override_and_errors(monkeypatch):
    monkeypatch.delenv(worker_mod.MAX_MAPS_ENV, raising=False)
    with open("/proc/sys/vm/max_map_count") as fh:
        assert worker_mod.recycle_limit() == int(worker_mod.RECYCLE_FRACTION * int(fh.read()))
    assert worker_mod.recycle_limit(123) == 123
    monkeypatch.setenv(worker_mod.MAX_MAPS_ENV, "456")
    assert worker_mod.recycle_limit() == 456 and worker_mod.recycle_limit(7) == 7
    monkeypatch.setenv(worker_mod.MAX_MAPS_ENV, "many")
    with pytest.raises(ValueError, match="SHAPEUQ_WORKER_MAX_MAPS must be a whole number"):
        worker_mod.recycle_limit()
    with pytest.raises(ValueError, match="at least 1"):
        worker_mod.recycle_limit(0)
    lines = worker_mod.map_count()
    with open("/proc/self/maps") as fh:
        assert abs(lines - len(fh.readlines())) < 20


def test_a_worker_is_recycled_past_the_mapping_limit_with_unchanged_results(faults, tmp_path):
    """Each fit leaks 300 mappings; with the limit between the counts after 2 and 3 cells, every
    worker runs 3 cells, is replaced, and the rows equal those of one worker that is never replaced."""
    path = toy_suite(tmp_path, [entry("leak", leak_maps=300)], reps=6, shapes='["s0"]')
    cells = load_suite(str(path)).cells
    with Store(tmp_path / "once") as store:
        run_plan(cells, store, suite="toyrun", jobs=1, quiet=True, max_maps=10**9)
        never = sorted(store.rows(suite="toyrun"), key=lambda r: r["diagnostics"]["worker_cell"])
    maps = [r["diagnostics"]["worker_maps"] for r in never]
    assert len({r["diagnostics"]["worker_pid"] for r in never}) == 1
    assert all(290 <= b - a <= 310 for a, b in zip(maps, maps[1:])), maps
    with Store(tmp_path / "recycled") as store:
        run_plan(cells, store, suite="toyrun", jobs=1, quiet=True, max_maps=(maps[1] + maps[2]) // 2)
        recycled = store.rows(suite="toyrun")
        check_unique(store, cells)
    by_pid = {}
    for r in recycled:
        by_pid.setdefault(r["diagnostics"]["worker_pid"], []).append(r["diagnostics"]["worker_cell"])
    assert sorted(map(sorted, by_pid.values())) == [[1, 2, 3], [1, 2, 3]]
    assert comparable(recycled) == comparable(never)


def test_dask_retries_a_dead_workers_cell_and_recycles(faults, tmp_path):
    log = tmp_path / "segv.log"
    path = toy_suite(tmp_path, [entry("ok"), entry("segv", log, fault="segv"),
                                entry("segv-once", tmp_path / "once.log", fault="segv", once=True)], reps=2,
                     shapes='["s0"]')
    cells = load_suite(str(path)).cells
    with Store(tmp_path / "res") as store:
        counts = run_plan(cells, store, suite="toyrun", executor="dask", jobs=1, quiet=True, max_maps=1)
        rows = store.rows(suite="toyrun")
        check_unique(store, cells)
    assert counts == {"ok": 4, "failed": 2, "timeout": 0, "skipped": 0, "unscored": 0}
    assert attempts(log) == 4 and attempts(tmp_path / "once.log") == 3  # once: the first attempt only
    for r in rows:
        if r["method_label"] == "segv":
            assert "died with SIGSEGV (retried after worker process died with SIGSEGV)" in r["error"]
        else:
            assert r["status"] == "ok"
    ok = [r for r in rows if r["status"] == "ok"]
    # a limit of one mapping recycles the worker after every cell
    assert [r["diagnostics"]["worker_cell"] for r in ok] == [1] * 4
    assert len({r["diagnostics"]["worker_pid"] for r in ok}) == 4
    assert sum("retried" in r["diagnostics"] for r in ok) == 1


def test_sigkill_mid_run_then_resume_equals_an_uninterrupted_run(faults, tmp_path, capsys):
    path = toy_suite(tmp_path, [entry("sleepy", sleep_s=0.2, jitter=1.0)], reps=8)
    cells = load_suite(str(path)).cells
    n_cells = 2 * 8
    root = tmp_path / "res"
    proc = runner(root, str(path), "--jobs", "2", plugin=PLUGIN)
    wait_rows(root, 3, proc)
    workers = children(proc.pid)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with Store(root) as store:
        partial = store.statuses()
    assert 3 <= len(partial) < n_cells and set(partial.values()) == {"ok"}
    deadline = time.monotonic() + 10  # the workers die with their parent (PR_SET_PDEATHSIG)
    while any(os.path.exists(f"/proc/{w}") and open(f"/proc/{w}/stat").read().split()[2] != "Z" for w in workers):
        assert time.monotonic() < deadline, "worker processes outlived the killed runner"
        time.sleep(0.05)
    assert main(["run", str(path), "--plugin", PLUGIN, "--results", str(root), "--quiet"]) == 0
    assert f"{len(partial)} already ok, computed {n_cells - len(partial)}" in capsys.readouterr().err
    with Store(root) as store:
        resumed = store.rows(suite="toyrun")
        check_unique(store, cells)
    with Store(tmp_path / "straight") as store:
        assert run_plan(cells, store, suite="toyrun", jobs=2, quiet=True)["ok"] == n_cells
        straight = store.rows(suite="toyrun")
    assert comparable(resumed) == comparable(straight)
