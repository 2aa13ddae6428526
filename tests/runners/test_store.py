"""Results store: round trip, content-addressed arrays, WAL mode, replace-by-key, counts."""

import sqlite3

import numpy as np
import pytest
from harness_helpers import TOY_SUITE

from shapeuq.runners.result import CellResult
from shapeuq.runners.store import Store, array_hash
from shapeuq.runners.suite import load_suite


@pytest.fixture
def cells(discovered):
    return load_suite(str(TOY_SUITE)).cells[:3]


def result(key, status="ok", **kw):
    base = {"key": key, "status": status, "metrics": {"toy_abs": 1.5}, "diagnostics": {"runtime_s": 0.1},
            "artifacts": {}, "runtime_s": 0.1, "error": None, "versions": {"numpy": np.__version__},
            "host": "h", "started_at": "t0", "finished_at": "t1"}
    base.update(kw)
    return CellResult(**base)


def test_round_trip_and_arrays(tmp_path, cells):
    samples = np.arange(24, dtype=np.float32).reshape(2, 3, 4)
    with Store(tmp_path) as store:
        assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        store.plan("toy", cells, [("toy_abs", "mm", "lower", "", "toy-error", 0)])
        store.write(cells[0], result(cells[0].key, artifacts={"latent_samples": samples}))
        store.write(cells[1], result(cells[1].key, "failed", metrics={}, error="Traceback: boom"))
    with Store(tmp_path, create=False) as store:
        rows = store.rows(suite="toy")
        assert [r["key"] for r in rows] == [cells[0].key, cells[1].key]
        first = rows[0]
        assert first["method"] == cells[0].method and first["params"] == cells[0].params
        assert first["metrics"] == {"toy_abs": 1.5} and first["status"] == "ok"
        digest = first["artifacts"]["latent_samples"]
        assert digest == array_hash(samples)
        back = store.load_array(digest)
        assert back.dtype == np.float32 and np.array_equal(back, samples)
        assert rows[1]["error"] == "Traceback: boom"
        assert store.counts("toy") == {"toy": {"ok": 1, "failed": 1, "timeout": 0, "skipped": 0, "unscored": 0}}
        assert store.planned("toy") == 3
        assert store.columns()[0]["unit"] == "mm"


def test_same_array_stored_once_and_rewrite_replaces_row(tmp_path, cells):
    arr = np.ones((3, 3))
    with Store(tmp_path) as store:
        store.write(cells[0], result(cells[0].key, "failed", artifacts={"a": arr}))
        store.write(cells[0], result(cells[0].key, "ok", artifacts={"a": arr.copy()}))
        assert store.statuses() == {cells[0].key: "ok"}
        assert len(list((tmp_path / "arrays").rglob("*.npz"))) == 1
        assert array_hash(arr) != array_hash(arr.astype(np.float32))
        assert array_hash(arr) != array_hash(arr.reshape(1, 9))


def test_bad_status_rejected_and_missing_store_explained(tmp_path, cells):
    with Store(tmp_path) as store:
        with pytest.raises(ValueError, match="status must be one of"):
            store.write(cells[0], result(cells[0].key, "done"))
        with pytest.raises(sqlite3.IntegrityError):  # the schema refuses it too
            store.db.execute("INSERT INTO cells (key, suite, experiment, method, method_label, params, dataset, "
                             "shape, scenario, scenario_label, scenario_params, repetition, status, metrics, "
                             "diagnostics, artifacts, versions) VALUES ('k','s','e','m','m','{}','d','x','c','c',"
                             "'{}',0,'done','{}','{}','{}','{}')")
    with pytest.raises(FileNotFoundError, match="run `shapeuq run SUITE --results"):
        Store(tmp_path / "nothing", create=False)
    with pytest.raises(FileNotFoundError, match="not in the store"):
        Store(tmp_path).load_array("0" * 64)


# --- one runner at a time, superseded rows, killed runs, unusable paths ---------------------------
def test_second_runner_is_refused_naming_the_holder(tmp_path):
    import os

    from shapeuq.runners.store import StoreBusy

    first, second = Store(tmp_path), Store(tmp_path)
    with first.lock():
        with first.lock():  # re-entrant on the same Store
            pass
        with pytest.raises(StoreBusy) as err:
            second.acquire()
        assert f"PID {os.getpid()}" in str(err.value) and str(tmp_path) in str(err.value)
        assert "give --results another directory" in str(err.value)
    second.acquire()  # free again once the first let go
    second.release()
    first.close()
    second.close()


def test_lock_held_by_another_process(tmp_path):
    import subprocess
    import sys

    from shapeuq.runners.store import StoreBusy

    Store(tmp_path).close()
    code = ("import sys, time; from shapeuq.runners.store import Store; s = Store(sys.argv[1]); s.acquire(); "
            "print('held', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with Store(tmp_path) as store, pytest.raises(StoreBusy, match=f"PID {proc.pid} on "):
            store.acquire()
    finally:
        proc.kill()
        proc.wait()
    with Store(tmp_path) as store, store.lock():  # the kernel dropped the dead holder's lock
        pass


def _bumped(cells, version="2"):
    import dataclasses

    return [dataclasses.replace(c, method_version=version).with_key() for c in cells]


def test_superseded_rows_leave_status_and_export(tmp_path, cells):
    two = cells[:2]
    with Store(tmp_path) as store:
        store.plan("toy", two, [])
        for c in two:
            store.write(c, result(c.key))
        new = _bumped(two)  # a method version bump: same slots, new keys
        store.plan("toy", new[:1], [])  # e.g. `--methods` ran one of them first
        assert store.planned("toy") == 2
        assert store.counts("toy") == {"toy": {"ok": 1, "failed": 0, "timeout": 0, "skipped": 0, "unscored": 0}}
        store.write(new[0], result(new[0].key))
        store.plan("toy", new, [])
        store.write(new[1], result(new[1].key, "failed", metrics={}))
        assert store.counts("toy") == {"toy": {"ok": 1, "failed": 1, "timeout": 0, "skipped": 0, "unscored": 0}}
        assert [r["key"] for r in store.rows(suite="toy")] == [c.key for c in new]  # plan order kept
        assert {r["key"] for r in store.rows()} == {c.key for c in new}
        assert set(store.statuses()) == {c.key for c in two + new}  # history stays, reusable by key
        assert store.rows(suite="toy")[0]["definition"]["method_version"] == "2"
        # a complete plan (the whole suite, as `shapeuq run` records it) drops cells that left the suite
        store.plan("toy", new[1:], [], complete=True)
        assert [r["key"] for r in store.rows(suite="toy")] == [new[1].key] and store.planned("toy") == 1


def test_killed_runner_is_marked_with_its_wall_time(tmp_path):
    import subprocess
    import sys

    code = """
import os, signal, sys, time
from types import SimpleNamespace
from shapeuq.runners.result import CellResult
from shapeuq.runners.store import Store
s = Store(sys.argv[1]); s.acquire()
run = s.start_run(suite="toy", started_at="2024-01-01T00:00:00+00:00", planned=3, computed=0, outcome="running")
for i in range(2):
    time.sleep(0.2)
    cell = SimpleNamespace(key=f"k{i}", suite="toy", experiment="e", method="m", method_label="m", params={},
                           dataset="d", shape=f"s{i}", scenario="c", scenario_label="c", scenario_params={},
                           repetition=0, reference=False)
    s.write(cell, CellResult(key=cell.key, status="ok"))
time.sleep(1.0)
os.kill(os.getpid(), signal.SIGKILL)
"""
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr
    with Store(tmp_path) as store:
        (run,) = store.runs()
        assert run["outcome"] == "running"  # nobody could say otherwise yet
        with store.lock():
            (run,) = store.runs()
    assert run["outcome"] == "killed" and run["computed"] == 2
    assert 0.35 < run["wall_s"] < 1.2  # up to its last written cell, not to the kill
    assert run["finished_at"] > run["started_at"]


def test_results_path_that_is_a_file_or_read_only(tmp_path, cells, monkeypatch):
    import os

    from shapeuq.runners.store import StoreError

    path = tmp_path / "results"
    path.write_text("not a directory")
    for create in (True, False):
        with pytest.raises(StoreError, match=f"results path {path} is a file, not a directory"):
            Store(path, create=create)
    with Store(tmp_path / "ok") as store:
        store.plan("toy", cells, [])
        store.write(cells[0], result(cells[0].key))
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if mode == os.W_OK else real(p, mode))
    with pytest.raises(StoreError, match=f"results directory {tmp_path / 'new'} is not writable; make it writable"):
        Store(tmp_path / "new")
    with Store(tmp_path / "ok", create=False) as store:  # reading still works (read-only connection)
        assert store.counts("toy")["toy"]["ok"] == 1
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "results.sqlite").write_text("this is no database " * 100)
    monkeypatch.setattr(os, "access", real)
    with pytest.raises(StoreError, match="cannot open the results store .*junk/results.sqlite"):
        Store(tmp_path / "junk")


def test_store_of_an_older_version_is_migrated(tmp_path, cells):
    old_schema = """
    CREATE TABLE cells (key TEXT PRIMARY KEY, suite TEXT NOT NULL, experiment TEXT NOT NULL, method TEXT NOT NULL,
        method_label TEXT NOT NULL, params TEXT NOT NULL, dataset TEXT NOT NULL, shape TEXT NOT NULL,
        scenario TEXT NOT NULL, scenario_label TEXT NOT NULL, scenario_params TEXT NOT NULL,
        repetition INTEGER NOT NULL, status TEXT NOT NULL, metrics TEXT NOT NULL, diagnostics TEXT NOT NULL,
        artifacts TEXT NOT NULL, runtime_s REAL, error TEXT, versions TEXT NOT NULL, host TEXT, started_at TEXT,
        finished_at TEXT, reference INTEGER NOT NULL DEFAULT 0);
    CREATE TABLE suite_cells (suite TEXT NOT NULL, key TEXT NOT NULL, position INTEGER, PRIMARY KEY (suite, key));
    """
    c = cells[0]
    with sqlite3.connect(tmp_path / "results.sqlite") as db:
        db.executescript(old_schema)
        db.execute("INSERT INTO cells VALUES (?, 'toy', ?, ?, ?, '{}', ?, ?, ?, ?, '{}', ?, 'ok', '{}', '{}', '{}', "
                   "1.0, NULL, '{}', 'h', 't0', 't1', 0)", ("old", c.experiment, c.method, c.method_label, c.dataset,
                                                          c.shape, c.scenario, c.scenario_label, c.repetition))
        db.execute("INSERT INTO suite_cells VALUES ('toy', 'old', 0)")
    with Store(tmp_path) as store:
        assert store.rows(suite="toy")[0]["definition"] == {}
        store.plan("toy", [c], [])  # the same slot under the new key scheme supersedes the old row
        assert store.planned("toy") == 1 and store.rows(suite="toy") == []
