"""Reliability of the runner and the store: changed metric code recomputes its cells, `shapeuq run`
exits non-zero when cells failed, a read-only store opens, damage is detected (lost or truncated
arrays, a truncated database, a full disk, a run writing while others read), exits and non-finite
stds inside a method are the method's failure, rows record when a killed cell started and what it
printed, and suite errors point at the right place.

Faults come from `toy-fault` (tests/runners/plugins/shapeuq_faultplugin.py). A read-only directory
is a read-only bind mount when this process may mount (root ignores chmod), else chmod; a small
disk is a tmpfs mount (slow test, skipped where mounting is not allowed), and a full disk is also
simulated by an ENOSPC raised inside the array writer.
"""

from __future__ import annotations

import contextlib
import errno
import importlib
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from harness_helpers import runner, toy_suite, wait_rows

from shapeuq.cli import main
from shapeuq.core import registry as core
from shapeuq.runners.execute import EXIT_CELLS_NOT_OK, run_plan
from shapeuq.runners.result import CellResult
from shapeuq.runners.store import Store, StoreDamaged, StoreError, StoreFull
from shapeuq.runners.suite import SuiteError, load_suite

PLUGIN = "shapeuq_faultplugin"


@pytest.fixture(scope="module")
def faults(discovered):
    from shapeuq.runners.discovery import discover

    return discover((PLUGIN,))


def entry(label: str, **params) -> str:
    """A TOML method entry of toy-fault."""
    def toml(v):
        return str(v).lower() if isinstance(v, bool) else repr(v).replace("'", '"')
    inline = ", ".join(f"{k} = {toml(v)}" for k, v in params.items())
    return f'method = "toy-fault"\nlabel = "{label}"\nparams = {{ {inline} }}'


def run(root: Path, path: Path, **kw) -> tuple[dict, list[dict]]:
    suite = load_suite(str(path))
    with Store(root) as store:
        counts = run_plan(suite.cells, store, suite=suite.name, jobs=kw.pop("jobs", 1), quiet=True, **kw)
        return counts, store.rows(suite=suite.name)


def computed(counts: dict) -> int:
    return sum(counts.values())


# --- 1. a metric's code is part of what a row is current for --------------------------------------
METRIC_PLUGIN = '''
"""A plugin metric whose body the test edits."""
from shapeuq.core.registry import MetricSpec, metric
from shapeuq.experiments.base import Experiment, register


@metric("toy-ruler", columns=[MetricSpec("toy_ruler", "mm", "info", "a constant the test edits")])
def toy_ruler(shape, observation, reconstruction):
    return {{"toy_ruler": {value}}}


register(Experiment("ruler", "the metric-code test", metrics=("toy-ruler",)))
'''


@pytest.fixture
def metric_plugin(discovered, tmp_path, monkeypatch):
    """A plugin module in tmp_path (on sys.path, so workers import it); its registrations are
    removed afterwards."""
    name = "shapeuq_rulerplugin"
    path = tmp_path / "plugin" / f"{name}.py"
    path.parent.mkdir()
    monkeypatch.syspath_prepend(str(path.parent))

    def write(value: str):
        path.write_text(METRIC_PLUGIN.format(value=value))
        importlib.invalidate_caches()
        if name in sys.modules:
            return importlib.reload(sys.modules[name])
        from shapeuq.runners.discovery import discover

        discover((name,))
        return sys.modules[name]

    yield write
    sys.modules.pop(name, None)
    for reg, item in ((core.METRIC_FUNCTIONS, "toy-ruler"), (core.METRICS, "toy_ruler"), (core.EXPERIMENTS, "ruler")):
        reg.remove(item)


def test_a_changed_metric_body_recomputes_its_cells_and_keeps_their_keys(metric_plugin, tmp_path):
    metric_plugin("1.0")
    path = toy_suite(tmp_path, ['method = "toy-mean"'])
    path.write_text(path.read_text().replace("[experiments.toy]", "[experiments.ruler]")
                    .replace("experiments.toy.", "experiments.ruler."))
    root = tmp_path / "res"
    counts, first = run(root, path)
    assert computed(counts) == 2 and [r["metrics"]["toy_ruler"] for r in first] == [1.0, 1.0]
    assert all(r["versions"]["metric.toy-ruler"] for r in first)
    assert computed(run(root, path)[0]) == 0  # unchanged code: reused
    metric_plugin("2.0 + 0.5")
    counts, second = run(root, path)
    assert computed(counts) == 2 and [r["metrics"]["toy_ruler"] for r in second] == [2.5, 2.5]
    assert [r["key"] for r in second] == [r["key"] for r in first]  # same cells: keys and seeds unchanged
    assert second[0]["versions"]["metric.toy-ruler"] != first[0]["versions"]["metric.toy-ruler"]
    # a row recorded without metric fingerprints (a store of an older version) is taken as current
    # and given them, so that a later change is seen
    with Store(root) as store:
        store.db.execute("UPDATE cells SET versions = '{\"method\": \"1\"}'")
    counts, adopted = run(root, path)
    assert computed(counts) == 0
    assert [r["versions"] for r in adopted] == [{"method": "1", "metric.toy-ruler": second[0]["versions"]["metric.toy-ruler"]}] * 2
    metric_plugin("3.0")
    counts, third = run(root, path)
    assert computed(counts) == 2 and [r["metrics"]["toy_ruler"] for r in third] == [3.0, 3.0]


# --- 2, 5, 6: exit status, exits inside fit, non-finite std, what killed rows record ----------------
@pytest.fixture(scope="module")
def fault_run(faults, tmp_path_factory):
    root = tmp_path_factory.mktemp("reliability")
    entries = [entry("ok", say="hello"), entry("hang", fault="hang", say="stuck"),
               entry("exit", fault="exit", log=str(root / "exit.log")),
               entry("systemexit", fault="systemexit", log=str(root / "systemexit.log")),
               entry("nanstd", fault="nanstd"), entry("killed", fault="kill", say="dying")]
    path = toy_suite(root, entries, timeout_s=1.5, shapes='["s0"]')
    res = root / "res"
    proc = subprocess.run([sys.executable, "-m", "shapeuq.cli", "run", str(path), "--plugin", PLUGIN,
                           "--results", str(res), "--quiet", "--jobs", "2"], capture_output=True, text=True,
                          timeout=240)
    with Store(res, create=False) as store:
        rows = {r["method_label"]: r for r in store.rows(suite="toyrun")}
    return root, proc, rows


def test_a_run_with_failed_cells_exits_3_and_says_so(fault_run):
    _, proc, rows = fault_run
    assert proc.returncode == EXIT_CELLS_NOT_OK == 3, proc.stderr
    assert "5 cell(s) failed or timed out (exit status 3)" in proc.stderr
    assert {label: r["status"] for label, r in rows.items()} == {
        "ok": "ok", "hang": "timeout", "exit": "failed", "systemexit": "failed", "nanstd": "failed", "killed": "failed"}


def test_a_run_of_ok_and_skipped_cells_exits_0_and_an_empty_suite_is_an_error(faults, tmp_path, capsys):
    path = toy_suite(tmp_path, ['method = "toy-mean"', 'method = "toy-missing-dep"'], shapes='["s0"]')
    assert main(["run", str(path), "--plugin", PLUGIN, "--results", str(tmp_path / "res"), "--quiet"]) == 0
    with Store(tmp_path / "res", create=False) as store:
        assert sorted(r["status"] for r in store.rows()) == ["ok", "skipped"]
    empty = tmp_path / "empty.toml"
    empty.write_text('name = "empty"\n[defaults]\ndataset = "toy"\nshapes = "test"\n')
    capsys.readouterr()
    assert main(["run", str(empty), "--plugin", PLUGIN, "--results", str(tmp_path / "res2"), "--quiet"]) == 2
    assert f"suite 'empty' ({empty}) has no cells to run; add an [experiments.<name>] table" in capsys.readouterr().err


def test_sys_exit_inside_fit_is_a_failure_with_its_traceback_run_once(fault_run):
    root, _, rows = fault_run
    for label, last in (("exit", "SystemExit: 3"), ("systemexit", "SystemExit: toy-fault exits on purpose")):
        error = rows[label]["error"]
        assert error.startswith("Traceback") and error.strip().endswith(last), error
        assert "retried" not in rows[label]["diagnostics"] and "worker" not in error
        assert len((root / f"{label}.log").read_text().split()) == 1  # one attempt


def test_a_non_finite_std_is_refused_by_the_predictive(fault_run):
    error = fault_run[2]["nanstd"]["error"]
    assert "ToyRecon._predictive returned a non-finite std (nan) at 6 of 6 points of surface 'lv_endo'" in error
    assert "metric column" not in error


def test_killed_cells_record_their_start_duration_and_output(fault_run):
    from datetime import datetime

    _, proc, rows = fault_run
    for label, minimum in (("hang", 1.5), ("killed", 0.0)):
        row = rows[label]
        start, end = (datetime.fromisoformat(row[k]) for k in ("started_at", "finished_at"))
        assert row["runtime_s"] is not None and row["runtime_s"] >= minimum, row
        assert (end - start).total_seconds() == pytest.approx(row["runtime_s"], abs=0.5)
    assert "py:stuck" in rows["hang"]["log"] and "py:dying" in rows["killed"]["log"]
    assert rows["ok"]["log"].split() == ["py:hello", "c:hello"]  # Python's and C's stdout, in order
    assert rows["exit"]["log"] is None
    for word in ("hello", "stuck", "dying"):  # none of it reached the runner's own output
        assert word not in proc.stdout and word not in proc.stderr


# --- 3. a read-only store opens -------------------------------------------------------------------
@contextlib.contextmanager
def read_only(src: Path, view: Path):
    """`view`: the directory `src` as this process cannot write it (a read-only bind mount as root,
    a chmod copy otherwise)."""
    if os.geteuid() != 0:
        shutil.copytree(src, view)
        for p in [view, *view.rglob("*")]:
            p.chmod(p.stat().st_mode & ~0o222)
        try:
            yield view
        finally:
            for p in [view, *view.rglob("*")]:
                p.chmod(p.stat().st_mode | 0o200)
        return
    view.mkdir()
    done = subprocess.run(["mount", "--bind", "-o", "ro", str(src), str(view)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"a read-only directory needs a bind mount here (root ignores chmod): {done.stderr.strip()}")
    try:
        yield view
    finally:
        subprocess.run(["umount", str(view)], check=True)


def toy_rows(store: Store, cells, n: int) -> None:
    store.plan("toy", cells, [("toy_abs", "mm", "lower", "", "toy-error", 0)])
    for i, c in enumerate(cells[:n]):
        store.write(c, CellResult(key=c.key, status="ok", metrics={"toy_abs": float(i)},
                                  artifacts={"latent_samples": np.full((2, 3), float(i))}))


def test_status_export_and_publish_read_a_store_in_a_read_only_directory(discovered, tmp_path, capsys):
    from harness_helpers import TOY_SUITE

    cells = load_suite(str(TOY_SUITE)).cells[:3]
    src = tmp_path / "src"
    with Store(src) as store:
        toy_rows(store, cells, 2)
    assert not Path(f"{src / 'results.sqlite'}-shm").exists()  # a closed store leaves no -wal/-shm
    with read_only(src, tmp_path / "ro") as ro:
        assert not os.access(ro, os.W_OK)
        with pytest.raises(OSError):
            (ro / "probe").write_text("x")
        with Store(ro, create=False) as store:
            assert store.counts("toy")["toy"]["ok"] == 2
            assert store.load_array(store.rows("toy")[1]["artifacts"]["latent_samples"])[0, 0] == 1.0
        assert main(["status", "--results", str(ro)]) == 0
        assert "toy" in capsys.readouterr().out
        out = tmp_path / "cells.csv"
        assert main(["export", "--results", str(ro), "--format", "csv", "--out", str(out)]) == 0
        assert len(out.read_text().splitlines()) == 3
        from shapeuq.publisher.publish import publish

        assert publish(ro, tmp_path / "board", "toy", figures=False, readme=None)
        with pytest.raises(StoreError, match="is not writable"):
            Store(ro)  # a run is refused, naming the directory
    # a store of an older version (no `log` column) reads read-only too, without its migration
    db = sqlite3.connect(src / "results.sqlite")
    db.execute("ALTER TABLE cells DROP COLUMN log")
    db.close()
    with read_only(src, tmp_path / "ro-old") as ro, Store(ro, create=False) as store:
        assert [r["log"] for r in store.rows("toy")] == [None, None]
    # a log that a crashed writer left behind cannot be applied read-only: refused, with the way out
    writer = Store(tmp_path / "live")
    toy_rows(writer, cells, 3)
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    for suffix in ("", "-wal"):
        shutil.copy(f"{writer.path}{suffix}", crashed / f"results.sqlite{suffix}")
    writer.close()
    with read_only(crashed, tmp_path / "ro2") as ro:
        with pytest.raises(StoreError, match="write-ahead log .*results.sqlite-wal holds results not yet in the database"):
            Store(ro, create=False)


# --- 4. damage is detected --------------------------------------------------------------------------
def test_lost_or_truncated_arrays_are_reported_and_exactly_those_cells_recomputed(faults, tmp_path, capsys):
    path = toy_suite(tmp_path, [entry("a"), entry("b", jitter=0.5)])
    root = tmp_path / "res"
    counts, rows = run(root, path)
    assert counts["ok"] == 4
    with Store(root) as store:
        lost, cut = (store.array_path(r["artifacts"]["latent_samples"]) for r in rows[:2])
    lost.unlink()
    with open(cut, "r+b") as fh:
        fh.truncate(cut.stat().st_size // 2)
    with Store(root, create=False) as store:
        damaged = store.damaged("toyrun")
        with pytest.raises(StoreError, match=f"array file {cut} .* is damaged"):
            store.load_array(rows[1]["artifacts"]["latent_samples"])
    assert set(damaged) == {rows[0]["key"], rows[1]["key"]}
    assert "is missing" in damaged[rows[0]["key"]] and "truncated" in damaged[rows[1]["key"]]
    capsys.readouterr()
    assert main(["status", "--results", str(root)]) == 0
    out = capsys.readouterr().out
    assert "2 damaged cell(s)" in out and rows[0]["key"][:12] in out and rows[1]["key"][:12] in out
    counts, again = run(root, path)
    assert computed(counts) == 2 and counts["ok"] == 2
    with Store(root) as store:
        assert store.damaged() == {}
        assert [store.runs()[-1]["computed"]] == [2]
    for before, after in zip(rows, again):  # recomputed to the same numbers and arrays
        assert before["artifacts"] == after["artifacts"] and before["metrics"] == after["metrics"]


def test_a_truncated_database_is_refused_naming_the_file_and_the_way_back(discovered, tmp_path, capsys):
    from harness_helpers import TOY_SUITE

    cells = load_suite(str(TOY_SUITE)).cells
    with Store(tmp_path) as store:
        toy_rows(store, cells, len(cells))
        for _ in range(3):  # enough rows for several pages
            for c in cells:
                store.write(c, CellResult(key=c.key, status="failed", error="x" * 2000))
    db = tmp_path / "results.sqlite"
    size = db.stat().st_size
    assert size > 4 * 4096
    with open(db, "r+b") as fh:
        fh.truncate(size // 2)
    before = db.read_bytes()
    for create in (True, False):
        with pytest.raises(StoreDamaged) as err:
            Store(tmp_path, create=create)
        msg = str(err.value)
        assert f"results store {db} is damaged: the file has {size // 2} bytes, but its header says" in msg
        assert "nothing was written to it" in msg and ".recover" in msg and f"mv {db} {db}.damaged" in msg
    capsys.readouterr()
    assert main(["status", "--results", str(tmp_path)]) == 2
    assert "is damaged" in capsys.readouterr().err
    assert db.read_bytes() == before and not Path(f"{db}-wal").exists()  # nothing overwritten
    db.write_bytes(b"")
    with pytest.raises(StoreDamaged, match="the file is empty"):
        Store(tmp_path)


def test_a_full_disk_while_writing_an_array_leaves_no_partial_file(discovered, tmp_path, monkeypatch):
    from harness_helpers import TOY_SUITE

    cells = load_suite(str(TOY_SUITE)).cells[:2]
    store = Store(tmp_path)
    toy_rows(store, cells, 1)

    def full(fh, **arrays):
        fh.write(b"PK partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", full)
    with pytest.raises(StoreFull) as err:
        store.write(cells[1], CellResult(key=cells[1].key, status="ok", artifacts={"a": np.arange(5.0)}))
    assert f"no space left on the device of {tmp_path}" in str(err.value)
    assert f"before recording cell {cells[1].key}" in str(err.value) and "run the same command again" in str(err.value)
    assert not list((tmp_path / "arrays").rglob("*.tmp"))
    assert set(store.statuses()) == {cells[0].key}
    store.close()


@pytest.mark.slow
def test_a_disk_that_fills_up_stops_the_run_cleanly_and_resume_completes_it(faults, tmp_path, capsys):
    """A 3 MiB tmpfs: the store, then a filler that leaves about 700 kB, then 8 cells of 160 kB each."""
    disk = tmp_path / "disk"
    disk.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"a small disk needs a tmpfs mount: {done.stderr.strip()}")
    try:
        path = toy_suite(tmp_path, [entry("big", artifact_kb=160)], reps=4)
        root = disk / "res"
        Store(root).close()
        filler = disk / "filler"
        free = shutil.disk_usage(disk).free
        filler.write_bytes(b"\0" * (free - 700_000))
        assert main(["run", str(path), "--plugin", PLUGIN, "--results", str(root), "--quiet", "--jobs", "1"]) == 2
        err = capsys.readouterr().err
        assert "no space left on the device of" in err and "run the same command again to resume" in err
        assert not list(root.rglob("*.tmp"))
        with Store(root, create=False) as store:
            partial = store.rows("toyrun")
            assert 0 < len(partial) < 8 and store.damaged() == {}  # every recorded row has its arrays
            for r in partial:
                assert store.load_array(r["artifacts"]["noise"]).shape == (160 * 128,)
        filler.unlink()
        assert main(["run", str(path), "--plugin", PLUGIN, "--results", str(root), "--quiet", "--jobs", "1"]) == 0
        with Store(root, create=False) as store:
            assert store.counts("toyrun")["toy"]["ok"] == 8 and store.damaged() == {}
    finally:
        subprocess.run(["umount", str(disk)], check=True)


@pytest.mark.slow
def test_readers_see_one_snapshot_while_a_run_writes(faults, tmp_path):
    from shapeuq.publisher.publish import publish

    path = toy_suite(tmp_path, [entry("sleepy", sleep_s=0.3)], reps=6)
    root = tmp_path / "res"
    proc = runner(root, str(path), "--jobs", "1", plugin=PLUGIN)
    try:
        wait_rows(root, 2, proc)
        with Store(root, create=False) as store:
            first = store.rows("toyrun")
            wait_rows(root, len(first) + 2, proc)
            assert store.rows("toyrun") == first and store.counts("toyrun")["toy"]["ok"] == len(first)
        assert publish(root, tmp_path / "board", "toyrun", figures=False, readme=None)  # not refused, not torn
    finally:
        proc.wait(timeout=120)
    assert proc.returncode == 0, proc.stderr
    with Store(root, create=False) as store:
        assert len(store.rows("toyrun")) == 12 > len(first)


# --- 7. messages that point at the right place -------------------------------------------------------
def refused(path: Path, message: str) -> None:
    with pytest.raises(SuiteError) as err:
        load_suite(str(path))
    assert message in str(err.value), str(err.value)


def test_suite_errors_name_where_the_value_was_set(discovered, tmp_path):
    path = toy_suite(tmp_path, ['method = "toy-mean"'])
    text = path.read_text()
    path.write_text(text.replace("repetitions = 1", "repetitions = 0"))
    refused(path, "[defaults].repetitions: must be an integer >= 1, got 0")
    path.write_text(text.replace("timeout_s = 4", 'timeout_s = "long"'))
    refused(path, "[defaults].timeout_s: must be a positive number")
    path.write_text(text.replace("[experiments.toy]\n", "[experiments.toy]\nrepetitions = -1\n"))
    refused(path, "[experiments.toy].repetitions: must be an integer >= 1, got -1")
    path.write_text(text.replace('shapes = "test"', 'shapes = "tset"'))
    refused(path, "[defaults].shapes: unknown split 'tset'")
    refused(tmp_path, f"suite {tmp_path} is a directory; give the path of a suite .toml file")
    path.write_text(text.replace('scenario = "toy-points"', 'scenario = "toy-points"\nparams = { n = "six" }'))
    refused(path, "parameter 'n' of 'toy-points' must be an integer, got 'six'")


def test_an_unknown_shape_lists_the_closest_and_the_test_ids(discovered, tmp_path):
    path = toy_suite(tmp_path, ['method = "toy-mean"'], shapes='["test-1", "tset-3"]')
    path.write_text(path.read_text().replace('dataset = "toy"', 'dataset = "synthetic"'))
    with pytest.raises(SuiteError) as err:
        load_suite(str(path))
    msg = str(err.value)
    assert "[defaults].shapes: unknown shape id(s) tset-3 in dataset 'synthetic'; closest: test-3" in msg, msg
    assert "test ids: test-0, test-1, test-2" in msg and "train-00" not in msg and "86 ids in all" in msg
