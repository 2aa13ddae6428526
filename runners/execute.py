"""Execution: run a plan of cells on local worker processes or a Dask cluster; write the store.

Both executors run each cell in a `WorkerProcess` (one thread, hard timeout by killing it; a
worker that dies is replaced and its cell retried once; a worker whose memory mappings near the
kernel's limit is replaced between cells), so they give identical rows. Only this process
writes the store, one transaction per finished cell; Ctrl-C kills the workers and leaves
every finished cell in the store.

A cell is run again when it has no `ok` row, when a metric function that scored its row has
changed since (`result.metric_versions`, recorded in the row's versions), or when an array file of
its row is missing or truncated (`Store.damaged`). `exit_code` turns a run's counts into the
status of `shapeuq run`.
"""

from __future__ import annotations

import logging
import os
import sqlite3
import subprocess
import sys
import threading
import time
from collections import Counter
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any, Callable, Iterable

from shapeuq.core import registry as core
from shapeuq.core.status import Status
from shapeuq.runners.progress import Progress, cell_name
from shapeuq.runners.result import CellResult, metric_versions, now, stale_metrics
from shapeuq.runners.store import Store, StoreError
from shapeuq.runners.suite import Cell, canonical_json
from shapeuq.runners.worker import WorkerProcess, cpu_slots, python_path, recycle_limit

log = logging.getLogger(__name__)
OnResult = Callable[[Cell, CellResult], None]
EXIT_OK = 0
EXIT_CELLS_NOT_OK = 3  # `shapeuq run`: some cell failed or timed out (errors of the command itself exit 2)


def exit_code(counts: dict[Status, int]) -> int:
    """The exit status of a run with these counts: 3 when any cell failed or timed out, else 0
    (skipped cells were refused on purpose: the method cannot take them or is unavailable)."""
    return EXIT_CELLS_NOT_OK if counts.get(Status.FAILED, 0) or counts.get(Status.TIMEOUT, 0) else EXIT_OK


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def timeout_result(cell: Cell, worker: WorkerProcess) -> CellResult:
    """The row of a cell whose (killed) worker ran past its time limit: when it started, how long it
    ran, what it printed."""
    result = CellResult.empty(cell, Status.TIMEOUT, f"cell exceeded its time limit of {cell.timeout_s:g} s; "
                                                    "the worker was killed (raise timeout_s in the suite to allow more)",
                              started_at=worker.started_at, runtime_s=worker.elapsed())
    result.log = worker.left_log
    return result


class Attempts:
    """Which cells' workers died once, and the resulting retry policy: a cell whose worker died
    (abort, segfault, killed) runs once more in a fresh worker before it is recorded, because a
    death can come from the worker's history (e.g. exhausted memory mappings) rather than the cell.
    A timeout is not retried: the cell would most likely hit it again."""

    def __init__(self) -> None:
        self.first_death: dict[str, str] = {}

    def died(self, cell: Cell, reason: str, worker: WorkerProcess) -> CellResult | None:
        """None: retry the cell; else its final `failed` result (it died twice), with the start,
        duration and output of the second attempt in `worker` (killed)."""
        if cell.key not in self.first_death:
            self.first_death[cell.key] = reason
            log.warning("worker died running cell %s (%s); retrying it once in a fresh worker", cell.key, reason)
            return None
        result = CellResult.empty(cell, Status.FAILED, reason, started_at=worker.started_at,
                                  runtime_s=worker.elapsed())
        result.log = worker.left_log
        return self.finish(cell, result)

    def finish(self, cell: Cell, result: CellResult) -> CellResult:
        """The result to record (marked as retried if it came from a second attempt)."""
        first = self.first_death.pop(cell.key, None)
        return result if first is None else result.retried(first)


def compile_signature(cell: Cell) -> str:
    """What a fit compiles for: cells of one signature (method, settings, atlas, observation model
    and size) reuse the programs a worker compiled for the first of them."""
    return canonical_json([cell.method, cell.params, cell.atlas, cell.scenario, cell.scenario_params])


class AffinityQueue:
    """Pending cells in plan order, handed to workers so that each configuration compiles in as few
    workers as it can: a worker takes the first cell of a signature it has run, else the first
    of a signature no other worker has run, else the first cell (no worker ever waits)."""

    def __init__(self, cells: list[Cell]) -> None:
        self.cells = list(cells)
        self.seen: dict[int, set[str]] = {}  # worker slot -> signatures it has taken
        self._signatures = {c.key: compile_signature(c) for c in self.cells}

    def __bool__(self) -> bool:
        return bool(self.cells)

    def push_front(self, cell: Cell) -> None:
        self.cells.insert(0, cell)

    def peek(self, slot: int) -> int:
        """Index of the cell the worker in `slot` should take next."""
        own = self.seen.get(slot, set())
        others = set().union(*(sigs for s, sigs in self.seen.items() if s != slot))
        fresh = None
        for i, cell in enumerate(self.cells):
            sig = self._signatures[cell.key]
            if sig in own:
                return i
            if fresh is None and sig not in others:
                fresh = i
        return 0 if fresh is None else fresh

    def take(self, slot: int, index: int) -> Cell:
        cell = self.cells.pop(index)
        self.seen.setdefault(slot, set()).add(self._signatures[cell.key])
        return cell

    def forget(self, slot: int) -> None:
        """The worker in `slot` was replaced: its compiled programs are gone."""
        self.seen.pop(slot, None)


def run_local(cells: list[Cell], on_result: OnResult, jobs: int, max_maps: int | None = None,
              on_start: Callable[[Cell], None] | None = None) -> None:
    """Run cells on `jobs` persistent worker processes; call on_start(cell) when a worker takes a
    cell (optional) and on_result(cell, result) for each.

    Cells go to workers by `AffinityQueue` (a configuration's compiled programs are reused). A
    worker whose memory mappings pass `recycle_limit(max_maps)` after a cell is replaced by a
    fresh process on the same core; a cell whose worker died is retried once (see `Attempts`).
    """
    limit = recycle_limit(max_maps)
    pending = AffinityQueue(cells)
    attempts = Attempts()
    workers = [WorkerProcess(cpu) for cpu in cpu_slots(max(1, min(jobs, len(cells))))]
    try:
        while pending or any(w.busy for w in workers):
            for i, w in enumerate(workers):
                if not w.busy and pending:
                    index = pending.peek(i)
                    try:
                        w.submit(pending.cells[index])
                    except (BrokenPipeError, OSError):  # died while idle: replace it, keep the cell
                        w.kill()
                        workers[i] = WorkerProcess(w.cpu)
                        pending.forget(i)
                        continue
                    cell = pending.take(i, index)
                    if on_start is not None:
                        on_start(cell)
            busy = [w for w in workers if w.busy]
            if not busy:
                continue
            wait_s = max(0.0, min(w.deadline for w in busy) - time.monotonic())
            ready = wait([w.rx for w in busy], timeout=min(wait_s, 1.0))
            for w in busy:
                if w.rx in ready:
                    cell = w.cell
                    kind, payload = w.receive()
                    if kind == "result":
                        on_result(cell, attempts.finish(cell, payload))
                        if w.worn_out(limit):
                            pending.forget(workers.index(_recycle(workers, w, limit)))
                    elif kind == "died":
                        fresh = _replace(workers, w)
                        pending.forget(workers.index(fresh))
                        final = attempts.died(cell, payload, w)
                        if final is not None:
                            on_result(cell, final)
                            continue
                        try:
                            fresh.submit(cell)  # the retry runs in the process that replaces the dead one
                        except (BrokenPipeError, OSError):
                            fresh.cell = None
                            pending.push_front(cell)
                elif time.monotonic() >= w.deadline:
                    cell = w.cell
                    w.kill()
                    on_result(cell, attempts.finish(cell, timeout_result(cell, w)))
                    pending.forget(workers.index(_replace(workers, w)))
    finally:
        for w in workers:
            w.stop() if not w.busy else w.kill()


def _replace(workers: list[WorkerProcess], dead: WorkerProcess) -> WorkerProcess:
    dead.kill()
    fresh = workers[workers.index(dead)] = WorkerProcess(dead.cpu)
    return fresh


def _recycle(workers: list[WorkerProcess], worn: WorkerProcess, limit: int) -> WorkerProcess:
    """Stop an idle worker whose mappings passed `limit` and start a fresh one on its core."""
    log.info("recycling worker %d after %d cells: %s memory mappings > limit %d", worn.proc.pid,
             worn.cells_done, worn.maps, limit)
    worn.stop()
    fresh = workers[workers.index(worn)] = WorkerProcess(worn.cpu)
    return fresh


_THREAD = threading.local()


def _thread_worker() -> WorkerProcess:
    worker = getattr(_THREAD, "worker", None)
    if worker is None or worker.proc.poll() is not None:
        if worker is not None:
            worker.kill()
        worker = _THREAD.worker = WorkerProcess()
    return worker


def _drop_thread_worker(stop: bool = False) -> None:
    worker, _THREAD.worker = getattr(_THREAD, "worker", None), None
    if worker is not None:
        worker.stop() if stop else worker.kill()


def _attempt(cell: Cell) -> tuple[str, CellResult | str, WorkerProcess]:
    """Run the cell once in this thread's worker: ("result", CellResult), ("died", reason) or
    ("timeout", CellResult), with the worker that ran it."""
    worker = _thread_worker()
    try:
        worker.submit(cell)
    except (BrokenPipeError, OSError):  # died while idle: a fresh worker, same cell
        _drop_thread_worker()
        worker = _thread_worker()
        worker.submit(cell)
    while True:
        ready = wait([worker.rx], timeout=max(0.0, worker.deadline - time.monotonic()))
        if ready:
            kind, payload = worker.receive()
            if kind == "result":
                return "result", payload, worker
            if kind == "died":
                _drop_thread_worker()
                return "died", payload, worker
        elif time.monotonic() >= worker.deadline:
            _drop_thread_worker()
            return "timeout", timeout_result(cell, worker), worker


def run_isolated(cell: Cell, max_maps: int | None = None) -> CellResult:
    """Run one cell in this thread's persistent worker process (the Dask task body).

    As in `run_local`: a cell whose worker died runs once more in a fresh worker, and a worker whose
    memory mappings pass `recycle_limit(max_maps)` is replaced after its cell.
    """
    attempts = Attempts()
    while True:
        kind, payload, worker = _attempt(cell)
        if kind == "died":
            final = attempts.died(cell, payload, worker)
            if final is None:
                continue
            return final
        if kind == "result":
            if worker.worn_out(recycle_limit(max_maps)):
                log.info("recycling worker %d after %d cells: %s memory mappings", worker.proc.pid,
                         worker.cells_done, worker.maps)
                _drop_thread_worker(stop=True)
        return attempts.finish(cell, payload)


def run_dask(cells: list[Cell], on_result: OnResult, scheduler: str | None, jobs: int,
             max_maps: int | None = None, progress: Progress | None = None) -> None:
    """Run cells as Dask tasks (a LocalCluster of `jobs` one-thread workers without a scheduler).
    `progress` is told the dashboard's address and asks the scheduler which cells run (`dask_running`)."""
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=max(1, jobs), threads_per_worker=1, processes=True,
                               dashboard_address=None, env=_dask_worker_env())
        client = Client(cluster)
    try:
        futures = {client.submit(run_isolated, cell, max_maps, key=f"cell-{cell.key}", pure=False, retries=0): cell
                   for cell in cells}
        if progress is not None:
            progress.note(dashboard_line(client))
            by_key = {f"cell-{c.key}": c for c in cells}
            progress.poll = lambda: {by_key[k].key: cell_name(by_key[k]) for k in dask_running(client) if k in by_key}
        for future in as_completed(futures):
            cell = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. the Dask worker itself was lost
                result = CellResult.empty(cell, Status.FAILED, f"dask task failed: {exc!r}")
            on_result(cell, result)
    finally:
        if progress is not None:
            progress.poll = None
        client.close()
        if cluster is not None:
            cluster.close()


def dashboard_line(client: Any) -> str:
    """Where the Dask dashboard of `client` is, or why there is none."""
    import importlib.util

    if "dashboard" not in client.scheduler_info().get("services", {}):
        return "Dask dashboard: none (the scheduler serves none)"
    plots = "" if importlib.util.find_spec("bokeh") else " (its plots need bokeh: pip install bokeh)"
    return f"Dask dashboard: {client.dashboard_link}{plots}"


def _executing(dask_scheduler: Any) -> list[str]:
    return [ts.key for ws in dask_scheduler.workers.values() for ts in getattr(ws, "executing", ())]


def dask_running(client: Any) -> list[str]:
    """Keys of the tasks the scheduler knows to be executing on a worker now."""
    return list(client.run_on_scheduler(_executing))


def _dask_worker_env() -> dict[str, str]:
    return {"PYTHONPATH": python_path()}


def git_revision(where: Path | None = None) -> str:
    """The git revision of the package (with '+dirty' for local changes), or 'unknown'."""
    root = where or Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return (rev + ("+dirty" if dirty else "")) if rev else "unknown"


def metric_columns(cells: Iterable[Cell]) -> list[tuple]:
    """(name, unit, direction, doc, function, position) of the metric columns the cells produce."""
    out, seen = [], set()
    for cell in cells:
        for fn_name in cell.metrics:
            fn = core.METRIC_FUNCTIONS.get(fn_name)
            for spec in getattr(fn, "columns", ()):
                if spec.name not in seen:
                    seen.add(spec.name)
                    out.append((spec.name, spec.unit, spec.direction, spec.doc, fn_name, len(out)))
    return out


def run_plan(cells: list[Cell], store: Store, *, suite: str, executor: str = "local", jobs: int | None = None,
             scheduler: str | None = None, fresh: bool = False, quiet: bool = False,
             max_maps: int | None = None, planned: bool = False, gflops: float | None = None) -> dict[Status, int]:
    """Run the cells not already `ok` and current (all with fresh) and write each result; return
    status counts. Current: no metric function that scored the row changed since, and its array
    files are intact. The cells are planned in the store first, unless the caller did (`planned`,
    e.g. `shapeuq run`, which plans the whole suite once).

    Cells of unavailable methods are recorded as `skipped` with the reason, without running.
    `max_maps` overrides the memory mappings at which a worker is recycled (`worker.recycle_limit`);
    `gflops`, the machine's measured rate (`machine_rate.measure`), is stored with the run.
    """
    if executor not in ("local", "dask"):
        raise ValueError(f"unknown executor {executor!r}; choose local or dask")
    jobs = jobs or default_jobs()
    store.acquire()  # one runner per results directory (a second gets StoreBusy); released in the finally
    if not planned:
        store.plan(suite, cells, metric_columns(cells))
    code = metric_versions(sorted({m for c in cells for m in c.metrics}), core.METRIC_FUNCTIONS)
    current = {c.key: {k: code[k] for k in (f"metric.{m}" for m in c.metrics)} for c in cells}
    to_run = cells if fresh else _to_run(cells, store, suite, current)
    progress = Progress(len(to_run), quiet, already=len(cells) - len(to_run), jobs=jobs)
    t0 = time.monotonic()
    run_id = store.start_run(suite=suite, started_at=now(),
                             cores=os.cpu_count(), jobs=jobs, executor=executor, git_revision=git_revision(),
                             planned=len(cells), computed=0, outcome="running", gflops=gflops)

    def on_result(cell: Cell, result: CellResult) -> None:
        result.versions.update(current[cell.key])  # the metric code this row is scored with
        store.write(cell, result)
        progress.update(result.status, cell, result.error)

    outcome = "interrupted"
    try:
        runnable = []
        for cell in to_run:
            if cell.unavailable:
                on_result(cell, CellResult.empty(cell, Status.SKIPPED, f"method unavailable: {cell.unavailable}"))
            else:
                runnable.append(cell)
        if runnable:
            if executor == "local":
                run_local(runnable, on_result, jobs, max_maps, on_start=progress.start)
            else:
                run_dask(runnable, on_result, scheduler, jobs, max_maps, progress=progress)
        outcome = "complete"
    finally:
        progress.close()
        try:
            store.finish_run(run_id, finished_at=now(), computed=sum(progress.counts.values()),
                             wall_s=time.monotonic() - t0, outcome=outcome)
        except (sqlite3.Error, StoreError) as exc:  # e.g. the disk that stopped the run is still full
            if outcome == "complete":
                raise
            log.warning("could not record the end of run %d in %s: %s", run_id, store.path, exc)
        finally:
            store.release()
    return {s: progress.counts[s] for s in Status}


def _to_run(cells: list[Cell], store: Store, suite: str, current: dict[str, dict[str, str]]) -> list[Cell]:
    """The cells without a current settled row (`ok`, `unscored`, or `skipped` by the method's own
    refusal of the observation: `core.status.settled`): none yet, scored by metric code that has
    changed since, or with missing or truncated array files (each reason logged with its count). A reused
    row that recorded no metric fingerprints (a store of an older version) is taken as scored by
    the current code, and their fingerprints are added to it, so that later changes are seen."""
    recorded = store.settled_versions()
    damaged = store.damaged(suite=suite)
    stale: Counter[str] = Counter()
    out = []
    adopt = {}
    for c in cells:
        if c.key not in recorded:
            out.append(c)
            continue
        if any(k not in recorded[c.key] for k in current[c.key]):
            adopt[c.key] = current[c.key]
        if c.key in damaged:
            log.warning("cell %s (%s) is recomputed: %s", c.key, cell_name(c), damaged[c.key])
            out.append(c)
        elif changed := stale_metrics(recorded[c.key], current[c.key]):
            stale.update(changed)
            out.append(c)
    rerun = {c.key for c in out}
    store.adopt_versions({k: v for k, v in adopt.items() if k not in rerun})
    if stale:
        log.warning("recomputing the cells scored by metric functions whose code changed since: %s",
                    ", ".join(f"{name} ({n} cells)" for name, n in sorted(stale.items())))
    return out
