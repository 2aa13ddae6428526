"""Execution: every fault kind once, resume, determinism, SIGINT/SIGTERM of the runner, Dask == local.

Retries, recycling, more faults and SIGKILL of the runner with resume: test_faults.py.
"""

import dataclasses
import os
import signal
import time

import numpy as np
import pytest
from harness_helpers import TOY_SUITE, runner, toy_suite, wait_rows

from shapeuq.core.registry import DATASETS, METHODS, SCENARIOS
from shapeuq.core.types import Context
from shapeuq.runners.execute import run_plan
from shapeuq.runners.store import Store
from shapeuq.runners.suite import load_suite

EXPECTED = {
    "toy-mean": "ok", "toy-mean-sweep[jitter=0.0]": "ok", "toy-mean-sweep[jitter=1.0]": "ok",
    "toy-truth": "ok", "toy-raise": "failed", "toy-hang": "timeout", "toy-abort": "failed", "toy-segv": "failed", "toy-oom": "failed",
    "toy-nan": "failed", "toy-missing-dep": "skipped", "toy-normals": "skipped",
}


def comparable(rows):
    """The parts of a row that must not depend on where or when the cell ran."""
    return {r["key"]: (r["status"], r["metrics"], r["artifacts"], r["diagnostics"].get("radius")) for r in rows}


@pytest.fixture(scope="module")
def fault_run(discovered, tmp_path_factory):
    """The toy suite (every kind of fault) once on 2 local workers, with a 1.5 s timeout."""
    root = tmp_path_factory.mktemp("faults")
    suite = load_suite(str(TOY_SUITE))
    cells = [dataclasses.replace(c, timeout_s=1.5) for c in suite.cells]
    with Store(root) as store:
        counts = run_plan(cells, store, suite="toy", jobs=2, quiet=True)
        rows = store.rows(suite="toy")
    return root, cells, counts, rows


def test_every_fault_gets_its_status(fault_run):
    _, cells, counts, rows = fault_run
    assert len(rows) == len(cells) == 24
    for row in rows:
        assert row["status"] == EXPECTED[row["method_label"]], (row["method_label"], row["error"])
    assert counts == {"ok": 8, "failed": 10, "timeout": 2, "skipped": 4, "unscored": 0}
    by = {r["method_label"]: r for r in rows}
    assert "RuntimeError: toy-raise always fails" in by["toy-raise"]["error"] and "Traceback" in by["toy-raise"]["error"]
    assert "died with SIGABRT" in by["toy-abort"]["error"]
    assert "died with SIGSEGV" in by["toy-segv"]["error"]
    assert "died with SIGKILL (out of memory?)" in by["toy-oom"]["error"]
    assert "time limit of 1.5 s" in by["toy-hang"]["error"]
    assert "returned NaN in metric column 'toy_abs'" in by["toy-nan"]["error"]
    assert "shapeuq_no_such_module_xyz" in by["toy-missing-dep"]["error"]
    assert "needs oriented normals" in by["toy-normals"]["error"]
    ok = by["toy-mean"]
    # metric options (scale 2) apply; the uncovered surface leaves its column missing
    assert set(ok["metrics"]) == {"toy_abs", "toy_std"} and ok["metrics"]["toy_std"] == 0.5
    cell = next(c for c in cells if c.key == ok["key"])
    shape = DATASETS.get("toy").load(cell.shape)
    obs = SCENARIOS.get("toy-points")(shape, cell.observation_rng(), **cell.scenario_params)
    rec = METHODS.get("toy-mean")().run(obs, Context(seed=cell.method_seed()))
    in_process = 2.0 * np.mean(np.abs(rec.predictive(obs.points, 0).mean))
    assert ok["metrics"]["toy_abs"] == pytest.approx(in_process, rel=1e-12)
    assert ok["diagnostics"]["peak_rss_mb"] > 10 and ok["runtime_s"] >= 0
    assert ok["versions"]["method"] == "1" and "numpy" in ok["versions"]


def test_rerun_computes_nothing_and_fresh_is_deterministic(fault_run):
    root, cells, _, rows = fault_run
    ok_cells = [c for c in cells if EXPECTED[c.method_label] == "ok"]
    with Store(root) as store:
        assert run_plan(ok_cells, store, suite="toy", jobs=2, quiet=True) == \
            {"ok": 0, "failed": 0, "timeout": 0, "skipped": 0, "unscored": 0}
        again = run_plan(ok_cells, store, suite="toy", jobs=1, quiet=True, fresh=True)
        assert again["ok"] == len(ok_cells)
        fresh_rows = store.rows(suite="toy")
    before = {k: v for k, v in comparable(rows).items() if v[0] == "ok"}
    after = {k: v for k, v in comparable(fresh_rows).items() if v[0] == "ok"}
    assert before == after


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_and_sigterm_stop_cleanly(discovered, tmp_path, sig):
    path = toy_suite(tmp_path, ['method = "toy-mean"\nsweep = { sleep_s = [0.3, 0.31] }'], reps=3, shapes='"all"')
    root = tmp_path / "res"
    proc = runner(root, str(path), "--jobs", "2")
    wait_rows(root, 2, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted: finished cells are in" in err
    with Store(root) as store:
        statuses = store.statuses()
        run = store.runs()[-1]
    assert 2 <= len(statuses) < 24 and set(statuses.values()) == {"ok"}
    assert run["outcome"] == "interrupted"


def test_dask_two_workers_gives_the_same_rows_as_local(fault_run, tmp_path):
    _, cells, _, local_rows = fault_run
    keep = {"toy-mean", "toy-mean-sweep[jitter=1.0]", "toy-truth", "toy-raise", "toy-abort", "toy-hang", "toy-nan"}
    subset = [c for c in cells if c.method_label in keep]
    with Store(tmp_path) as store:
        counts = run_plan(subset, store, suite="toy", executor="dask", jobs=2, quiet=True)
        dask_rows = store.rows(suite="toy")
    assert counts == {"ok": 6, "failed": 6, "timeout": 2, "skipped": 0, "unscored": 0}
    local = comparable(r for r in local_rows if r["method_label"] in keep)
    assert comparable(dask_rows) == local


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="core pinning is Linux-only")
def test_local_workers_are_pinned_one_core_each():
    """Each local worker runs on its own core (what keeps XLA's thread pool to one core)."""
    from shapeuq.runners.worker import WorkerProcess, cpu_slots

    cpus = sorted(os.sched_getaffinity(0))
    slots = cpu_slots(len(cpus))
    assert slots == cpus and cpu_slots(len(cpus) + 1) == [None] * (len(cpus) + 1)
    w = WorkerProcess(cpus[-1])
    try:
        deadline = time.monotonic() + 20
        while os.sched_getaffinity(w.proc.pid) != {cpus[-1]} and time.monotonic() < deadline:
            time.sleep(0.05)
        assert os.sched_getaffinity(w.proc.pid) == {cpus[-1]}
    finally:
        w.kill()


def _cell(method, shape, n=100):
    from types import SimpleNamespace

    return SimpleNamespace(key=f"{method}/{shape}/{n}", method=method, params={"chains": 2}, atlas="default",
                           scenario="surface_points", scenario_params={"n": n})


def test_affinity_queue_keeps_each_configuration_on_one_worker():
    from shapeuq.runners.execute import AffinityQueue

    cells = [_cell(m, s) for m in ("a", "b") for s in range(3)] + [_cell("a", 0, n=200)]
    queue = AffinityQueue(cells)
    order = []
    while queue:  # two workers taking turns, as if every cell took equally long
        for slot in (0, 1):
            if queue:
                order.append((slot, queue.take(slot, queue.peek(slot)).key))
    # each worker keeps its configuration; an observation of another size is another configuration
    assert order == [(0, "a/0/100"), (1, "b/0/100"), (0, "a/1/100"), (1, "b/1/100"),
                     (0, "a/2/100"), (1, "b/2/100"), (0, "a/0/200")]
    queue = AffinityQueue([_cell("a", 0), _cell("a", 1)])
    assert queue.take(0, queue.peek(0)).key == "a/0/100"
    queue.forget(0)  # the worker was replaced: nothing compiled any more, and no other worker has "a"
    assert queue.peek(1) == 0 and queue.peek(0) == 0
