"""Results store: round trip, content-addressed arrays, WAL mode, replace-by-key, counts."""

import sqlite3

import numpy as np
import pytest
from harness_helpers import TOY_SUITE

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
    return base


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
        assert store.counts("toy") == {"toy": {"ok": 1, "failed": 1, "timeout": 0, "skipped": 0}}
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
