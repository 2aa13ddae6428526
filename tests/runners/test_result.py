"""CellResult and Status: the store's strings, pickling across the worker pipe, the retry note."""

import json
import pickle
from types import SimpleNamespace

import numpy as np
import pytest

from shapeuq.core.status import Status
from shapeuq.runners.result import CellResult

CELL = SimpleNamespace(key="k1", method_version="3")


def test_status_is_its_string_and_refuses_others():
    assert [s.value for s in Status] == ["ok", "failed", "timeout", "skipped", "unscored"]
    assert Status("ok") is Status.OK and Status.OK == "ok" and {"ok": 1}[Status.OK] == 1
    assert f"{Status.TIMEOUT:>8}" == " timeout" and str(Status.SKIPPED) == "skipped"
    assert json.dumps({Status.OK: Status.FAILED}) == '{"ok": "failed"}'
    with pytest.raises(ValueError, match="status must be one of ok, failed, timeout, skipped, unscored, got 'done'"):
        Status("done")
    with pytest.raises(ValueError, match="got 'done'"):
        CellResult("k", "done")


def test_result_pickles_and_keeps_its_arrays():
    result = CellResult("k", "ok", metrics={"m": 1.0}, artifacts={"a": np.arange(3.0)}, runtime_s=0.5)
    back = pickle.loads(pickle.dumps(result))
    assert back.status is Status.OK and back.ok and back.metrics == {"m": 1.0} and back.runtime_s == 0.5
    assert np.array_equal(back.artifacts["a"], np.arange(3.0))


def test_empty_result_and_retry_note():
    died = CellResult.empty(CELL, Status.FAILED, "worker process died with SIGSEGV")
    assert died.key == "k1" and died.versions == {"method": "3"} and died.metrics == {} and died.host
    assert died.started_at <= died.finished_at
    died.retried("worker process died with SIGABRT")
    assert died.error == "worker process died with SIGSEGV (retried after worker process died with SIGABRT)"
    assert died.diagnostics["retried"] == "retried after worker process died with SIGABRT"
    ok = CellResult("k2", Status.OK).retried("worker process died with SIGKILL")
    assert ok.error is None and ok.diagnostics["retried"].startswith("retried after")
