"""Results store: SQLite (WAL) with one row per cell, arrays as content-addressed .npz beside it.

Only the parent process writes, and only one runner at a time: `Store.lock()` holds an
exclusive flock on `run.lock` for the length of a run. Each write is one transaction, so an
interrupted run loses at most the cells in flight. Tables: `cells` (one row per cell key,
with its readable definition), `suite_cells` (which suite plans which cell in which slot, so
one cell can serve several suites; a cell that replaces another in the same slot, e.g. after a
method version bump, drops the old one from the plan), `columns` (metric column unit/direction
for the leaderboard) and `runs` (provenance of each `shapeuq run`; a run whose process died
is marked `killed` with the wall time up to its last written cell).

A store opened for reading (`create=False`: status, export, publish) sees one snapshot, taken when
it opens, however long it reads while a run writes; in a directory it cannot write it opens
immutable. Damage is reported, never papered over: a truncated database is refused on opening,
before anything is written (`StoreDamaged`), array files that are missing or truncated are named
by `damaged()` (a rerun recomputes those cells), and a disk that fills up stops the run with
`StoreFull`, leaving no half-written row or array behind.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import socket
import sqlite3
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from shapeuq.core.status import Status, settled
from shapeuq.runners.result import CellResult, now

DB_NAME = "results.sqlite"
LOCK_NAME = "run.lock"
CELL_COLUMNS = (
    "key", "suite", "experiment", "method", "method_label", "params", "dataset", "shape",
    "scenario", "scenario_label", "scenario_params", "repetition", "status", "metrics",
    "diagnostics", "artifacts", "runtime_s", "error", "versions", "host", "started_at",
    "finished_at", "reference", "definition", "log",
)
QUOTED_EMPTY = "'{}'"  # an empty JSON object as an SQL literal
JSON_COLUMNS = ("params", "scenario_params", "metrics", "diagnostics", "artifacts", "versions", "definition")
SCHEMA = f"""
CREATE TABLE IF NOT EXISTS cells (
    key TEXT PRIMARY KEY, suite TEXT NOT NULL, experiment TEXT NOT NULL, method TEXT NOT NULL,
    method_label TEXT NOT NULL, params TEXT NOT NULL, dataset TEXT NOT NULL, shape TEXT NOT NULL,
    scenario TEXT NOT NULL, scenario_label TEXT NOT NULL, scenario_params TEXT NOT NULL,
    repetition INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ({", ".join(repr(s.value) for s in Status)})),
    metrics TEXT NOT NULL, diagnostics TEXT NOT NULL, artifacts TEXT NOT NULL, runtime_s REAL,
    error TEXT, versions TEXT NOT NULL, host TEXT, started_at TEXT, finished_at TEXT,
    reference INTEGER NOT NULL DEFAULT 0, definition TEXT NOT NULL DEFAULT '{{}}', log TEXT
);
CREATE INDEX IF NOT EXISTS cells_experiment ON cells (experiment, method_label);
CREATE TABLE IF NOT EXISTS suite_cells (suite TEXT NOT NULL, key TEXT NOT NULL, position INTEGER,
    slot TEXT, PRIMARY KEY (suite, key));
CREATE TABLE IF NOT EXISTS columns (name TEXT PRIMARY KEY, unit TEXT, direction TEXT, doc TEXT,
    function TEXT, position INTEGER);
CREATE TABLE IF NOT EXISTS runs (id INTEGER PRIMARY KEY AUTOINCREMENT, suite TEXT, started_at TEXT,
    finished_at TEXT, cores INTEGER, jobs INTEGER, executor TEXT, git_revision TEXT,
    planned INTEGER, computed INTEGER, wall_s REAL, outcome TEXT, gflops REAL);
"""


def array_hash(arr: np.ndarray) -> str:
    """sha256 of an array's dtype, shape and bytes (independent of how the .npz is zipped)."""
    arr = np.ascontiguousarray(arr)
    h = hashlib.sha256()
    h.update(f"{arr.dtype.str}|{arr.shape}|".encode())
    h.update(arr.tobytes())
    return h.hexdigest()


class StoreError(RuntimeError):
    """The results store cannot be used as asked; the message names the path and the fix."""


class StoreBusy(StoreError):
    """Another runner holds the results directory."""


class StoreDamaged(StoreError):
    """The database file is damaged (e.g. truncated); nothing was written to it."""


class StoreFull(StoreError):
    """The disk of the results directory filled up; the run stopped before recording the cell."""


SQLITE_MAGIC = b"SQLite format 3\x00"
DISK_FULL = (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC))


def database_problem(path: Path) -> str | None:
    """Why the SQLite file at `path` is truncated (its header's page count says it is longer than it
    is, or it is shorter than a header), or None. Reads 100 bytes; no SQLite involved."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(100)
    if size == 0:
        return "the file is empty (0 bytes)"
    if not head.startswith(SQLITE_MAGIC[:len(head)]):
        return None  # not an SQLite file at all: the open reports that
    if len(head) < 100:
        return f"the file has {size} bytes, less than an SQLite header"
    page_size = int.from_bytes(head[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    pages = int.from_bytes(head[28:32], "big")
    header_valid = head[24:28] == head[92:96] and pages > 0  # the in-header size is trusted only then
    if header_valid and size < pages * page_size:
        return f"the file has {size} bytes, but its header says {pages} pages of {page_size} bytes ({pages * page_size} bytes)"
    return None


def array_problem(path: Path) -> str | None:
    """Why the array file at `path` cannot be read (missing, or not a complete .npz), or None. Reads the
    zip directory at the end of the file only, so that a check of every array stays cheap."""
    if not path.is_file():
        return f"array file {path} is missing"
    try:
        with zipfile.ZipFile(path) as zf:
            if "array.npy" not in zf.namelist():
                return f"array file {path} holds no array"
    except (zipfile.BadZipFile, OSError) as exc:
        return f"array file {path} is truncated or damaged ({exc})"
    return None


def _disk_full(exc: BaseException) -> bool:
    if isinstance(exc, OSError):
        return exc.errno in DISK_FULL
    return isinstance(exc, sqlite3.OperationalError) and "full" in str(exc).lower()


def cell_slot(experiment: str, method_label: str, shape: str, scenario_label: str, repetition: int) -> str:
    """A cell's place in a suite's grid; a new key in the same slot supersedes the old one."""
    return json.dumps([experiment, method_label, shape, scenario_label, int(repetition)], separators=(",", ":"))


class Store:
    """The results of every cell under `root` (`root/results.sqlite`, `root/arrays/`)."""

    def __init__(self, root: str | os.PathLike, *, create: bool = True):
        self.root = Path(root)
        self.path = self.root / DB_NAME
        self._lock_fd: int | None = None
        self._lock_depth = 0
        self._run: tuple[int, float] | None = None  # (run id, monotonic start) while a run writes
        if self.root.exists() and not self.root.is_dir():
            raise StoreError(f"results path {self.root} is a file, not a directory; give --results a "
                             "directory (it is created if missing) or move the file away")
        if not self.path.exists() and not create:
            raise FileNotFoundError(
                f"no results store at {self.path}; run `shapeuq run SUITE --results {self.root}` first")
        if create:
            try:
                self.root.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(f"cannot create the results directory {self.root} ({exc.strerror}); "
                                 "give --results a directory you can write to") from None
        writable = os.access(self.root, os.W_OK) and (not self.path.exists() or os.access(self.path, os.W_OK))
        if create and not writable:
            raise StoreError(f"results directory {self.root} is not writable; make it writable "
                             f"(chmod u+w {self.root}) or give --results a directory you can write to")
        if self.path.exists():
            problem = database_problem(self.path)
            if problem is not None:
                raise self._damaged(problem)
        try:
            if writable:
                self.db = sqlite3.connect(self.path, timeout=60, isolation_level=None)
                self.db.execute("PRAGMA journal_mode=WAL")
                self.db.execute("PRAGMA synchronous=NORMAL")
                self.db.executescript(SCHEMA)
                self._migrate()
            else:  # reading a store in a directory this process cannot write (status, export, publish)
                self.db = self._open_read_only()
            if not create:  # a reader: every read below sees the store as it is now (one snapshot)
                self.db.execute("BEGIN")
                self.db.execute("SELECT COUNT(*) FROM cells").fetchone()
        except (sqlite3.DatabaseError, StoreError) as exc:
            if getattr(self, "db", None) is not None:
                self.db.close()
            if isinstance(exc, StoreError):
                raise
            if "malformed" in str(exc) or "corrupt" in str(exc):
                raise self._damaged(str(exc)) from None
            raise StoreError(f"cannot open the results store {self.path} ({exc}); check that it is a "
                             "shapeuq results.sqlite and that its directory is writable, or give "
                             "--results another directory") from None

    def _damaged(self, problem: str) -> StoreDamaged:
        p = self.path
        return StoreDamaged(
            f"results store {p} is damaged: {problem}; nothing was written to it. To recover: restore it "
            f"from a backup; or salvage its rows with `sqlite3 {p} .recover | sqlite3 {p}.recovered` and put "
            f"{p}.recovered in its place; or move it away (`mv {p} {p}.damaged`) and run the suite again "
            f"(every cell is recomputed; the arrays under {self.root / 'arrays'} are reused)")

    def _open_read_only(self) -> sqlite3.Connection:
        """A read-only connection for a directory this process cannot write. SQLite reads a WAL
        database read-only only while its -shm file exists (it cannot create one here), so without
        it the file is opened immutable, which is exact once no log is left to apply (a run that
        closed normally leaves none)."""
        uri = self.path.resolve().as_uri()
        wal = Path(f"{self.path}-wal")
        db = None
        try:
            db = sqlite3.connect(f"{uri}?mode=ro", uri=True, timeout=60, isolation_level=None)
            db.execute("SELECT COUNT(*) FROM cells").fetchone()
            return db
        except sqlite3.OperationalError:
            if db is not None:
                db.close()
            if wal.exists() and wal.stat().st_size > 0:
                raise StoreError(
                    f"cannot read the results store {self.path} read-only: its write-ahead log {wal} holds "
                    "results not yet in the database, and this directory cannot be written to apply them; "
                    f"open it once with write access (e.g. `shapeuq status --results {self.root}` as its "
                    "owner) or copy the directory somewhere writable") from None
        db = sqlite3.connect(f"{uri}?mode=ro&immutable=1", uri=True, isolation_level=None)
        db.execute("SELECT COUNT(*) FROM cells").fetchone()
        return db

    def _migrate(self) -> None:
        """Add the columns and statuses of newer versions to a store written by an older one."""
        (sql,) = self.db.execute("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = 'cells'").fetchone()
        if any(repr(s.value) not in sql for s in Status):  # the status CHECK predates a status: rebuild the table
            cols = ", ".join(r[1] for r in self.db.execute("PRAGMA table_info(cells)"))
            with self.db:
                self.db.execute("BEGIN IMMEDIATE")
                self.db.execute("ALTER TABLE cells RENAME TO cells_before_migration")
                self.db.execute(SCHEMA.split(";")[0])
                self.db.execute(f"INSERT INTO cells ({cols}) SELECT {cols} FROM cells_before_migration")
                self.db.execute("DROP TABLE cells_before_migration")
                self.db.execute(SCHEMA.split(";")[1])
        for table, column, decl in (("cells", "definition", "TEXT NOT NULL DEFAULT '{}'"),
                                    ("cells", "log", "TEXT"), ("suite_cells", "slot", "TEXT"),
                                    ("runs", "gflops", "REAL")):
            have = {r[1] for r in self.db.execute(f"PRAGMA table_info({table})")}
            if column not in have:
                self.db.execute(f"ALTER TABLE {table} ADD COLUMN {column} {decl}")
        missing = self.db.execute(
            "SELECT s.suite, s.key, c.experiment, c.method_label, c.shape, c.scenario_label, c.repetition "
            "FROM suite_cells s JOIN cells c ON c.key = s.key WHERE s.slot IS NULL").fetchall()
        if missing:
            with self.db:
                self.db.executemany("UPDATE suite_cells SET slot = ? WHERE suite = ? AND key = ?",
                                    [(cell_slot(*r[2:]), r[0], r[1]) for r in missing])

    def close(self) -> None:
        self._lock_depth = min(self._lock_depth, 1)
        self.release()
        if self.db.in_transaction:  # a reader's snapshot
            self.db.execute("ROLLBACK")
        self.db.close()

    # --- one runner at a time -----------------------------------------------------------
    def acquire(self) -> None:
        """Take the results directory exclusively for a run (re-entrant: counted per Store).

        Another holder (a second `shapeuq run` on the same directory, or another Store here)
        raises StoreBusy naming its PID. The kernel drops the lock when its process dies, so on
        taking it every run still `running` belongs to a dead process: it is marked `killed`.
        """
        if self._lock_fd is not None:
            self._lock_depth += 1
            return
        path = self.root / LOCK_NAME
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StoreError(f"cannot create the lock file {path} ({exc.strerror}); "
                             "give --results a directory you can write to") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 512, 0).decode(errors="replace").strip() or "a process that is starting"
            os.close(fd)
            raise StoreBusy(f"results directory {self.root} is in use by another run ({holder}; lock file "
                            f"{path}); wait for it to finish or stop it, or give --results another "
                            "directory") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"PID {os.getpid()} on {socket.gethostname()}, since {now()}\n".encode(), 0)
        self._lock_fd, self._lock_depth = fd, 1
        self.mark_killed_runs()

    def release(self) -> None:
        """Undo one `acquire`; the last one frees the directory for the next runner."""
        if self._lock_fd is None:
            return
        self._lock_depth -= 1
        if self._lock_depth > 0:
            return
        fd, self._lock_fd = self._lock_fd, None
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """`acquire` ... `release` as a with-block."""
        self.acquire()
        try:
            yield
        finally:
            self.release()

    def mark_killed_runs(self) -> int:
        """Mark runs left `running` by a dead process as `killed` (call while holding the lock);
        their wall time and cell count stay as of their last written cell. Returns how many."""
        with self.db:
            cur = self.db.execute("UPDATE runs SET outcome = 'killed', wall_s = COALESCE(wall_s, 0), "
                                  "finished_at = COALESCE(finished_at, started_at) WHERE outcome = 'running'")
        return cur.rowcount

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # --- arrays -------------------------------------------------------------------------
    def array_path(self, digest: str) -> Path:
        return self.root / "arrays" / digest[:2] / f"{digest}.npz"

    def save_array(self, arr: np.ndarray) -> str:
        """Write an array once under its content hash (atomically; a damaged file of that hash is
        rewritten); return the hash. A full disk raises StoreFull and leaves no partial file."""
        arr = np.asarray(arr)
        digest = array_hash(arr)
        path = self.array_path(digest)
        if array_problem(path) is None:
            return digest
        tmp = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                np.savez_compressed(fh, array=arr)
            os.replace(tmp, path)
        except OSError as exc:
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)
            if _disk_full(exc):
                raise StoreFull(f"no space left on the device of {self.root} while writing array {path.name}") from None
            raise
        return digest

    def load_array(self, digest: str) -> np.ndarray:
        path = self.array_path(digest)
        if not path.exists():
            raise FileNotFoundError(f"array {digest} is not in the store at {self.root} (file {path} is missing); "
                                    "`shapeuq status` counts the damaged cells and `shapeuq run SUITE` recomputes them")
        try:
            with np.load(path, allow_pickle=False) as data:
                return data["array"]
        except (zipfile.BadZipFile, ValueError, EOFError, OSError, KeyError) as exc:
            raise StoreError(f"array file {path} of the store at {self.root} is damaged ({exc}); `shapeuq status` "
                             "counts the damaged cells and `shapeuq run SUITE` recomputes them") from None

    def damaged(self, suite: str | None = None) -> dict[str, str]:
        """key -> what is wrong, for every `ok` cell (of `suite`'s plan, or of any plan) whose array
        files are missing or truncated. Such a cell is recomputed by the next run."""
        sql = "SELECT c.key, c.artifacts FROM cells c WHERE c.status = 'ok' AND c.artifacts != '{}' AND "
        if suite is None:
            rows = self.db.execute(sql + "c.key IN (SELECT key FROM suite_cells)")
        else:
            rows = self.db.execute(sql + "c.key IN (SELECT key FROM suite_cells WHERE suite = ?)", (suite,))
        seen: dict[str, str | None] = {}
        out = {}
        for key, artifacts in rows:
            for name, digest in json.loads(artifacts).items():
                if digest not in seen:
                    seen[digest] = array_problem(self.array_path(digest))
                if seen[digest] is not None:
                    out[key] = f"artifact {name!r}: {seen[digest]}"
                    break
        return out

    # --- writes -------------------------------------------------------------------------
    def write(self, cell: Any, result: CellResult) -> None:
        """Insert or replace the row of one cell (its arrays are written first). A full disk raises
        StoreFull naming the cell; the row is then not written (the transaction rolls back)."""
        try:
            self._write(cell, result)
        except StoreFull as exc:
            raise StoreFull(f"{exc}; the run stopped before recording cell {cell.key} (every cell recorded "
                            "before it is kept); free some space and run the same command again to resume") from None
        except sqlite3.OperationalError as exc:
            if not _disk_full(exc):
                raise
            raise StoreFull(f"no space left on the device of {self.root} while writing the row of cell "
                            f"{cell.key} ({exc}); the run stopped before recording it (every cell recorded "
                            "before it is kept); free some space and run the same command again to resume") from None

    def _write(self, cell: Any, result: CellResult) -> None:
        artifacts = {name: self.save_array(arr) for name, arr in result.artifacts.items()}
        row = {
            "key": cell.key, "suite": cell.suite, "experiment": cell.experiment, "method": cell.method,
            "method_label": cell.method_label, "params": cell.params, "dataset": cell.dataset,
            "shape": cell.shape, "scenario": cell.scenario, "scenario_label": cell.scenario_label,
            "scenario_params": cell.scenario_params, "repetition": cell.repetition,
            "status": Status(result.status).value, "metrics": result.metrics,
            "diagnostics": result.diagnostics, "artifacts": artifacts,
            "runtime_s": result.runtime_s, "error": result.error,
            "versions": result.versions, "host": result.host,
            "started_at": result.started_at, "finished_at": result.finished_at,
            "reference": int(bool(cell.reference)),
            "definition": cell.definition() if hasattr(cell, "definition") else {},
            "log": result.log,
        }
        values = [json.dumps(row[c], sort_keys=True) if c in JSON_COLUMNS else row[c] for c in CELL_COLUMNS]
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(
                f"INSERT OR REPLACE INTO cells ({', '.join(CELL_COLUMNS)}) "
                f"VALUES ({', '.join('?' * len(CELL_COLUMNS))})", values)
            if self._run is not None:  # the run's row says how far it got, should its process die
                run_id, t0 = self._run
                self.db.execute("UPDATE runs SET computed = COALESCE(computed, 0) + 1, wall_s = ?, "
                                "finished_at = ? WHERE id = ?", (time.monotonic() - t0, now(), run_id))

    def plan(self, suite: str, cells: Iterable[Any], columns: Iterable[tuple], *, complete: bool = False) -> None:
        """Record which cells a suite holds and the metric columns' specs (one transaction).

        A cell whose slot (experiment, method label, shape, scenario label, repetition) the
        suite held under another key replaces it in the plan, so status, export and publish see
        only the current cells; with `complete`, `cells` is the whole suite and every other
        cell leaves its plan. The superseded rows stay in `cells` (reused if their key returns).
        """
        cells = list(cells)
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            old = {key: (slot, pos) for key, slot, pos in self.db.execute(
                "SELECT key, slot, position FROM suite_cells WHERE suite = ?", (suite,))}
            by_slot = {slot: key for key, (slot, _) in old.items() if slot is not None}
            keys = {c.key for c in cells}
            drop = set(old) - keys if complete else set()
            rows = []
            next_pos = max((pos for _, pos in old.values() if pos is not None), default=-1) + 1
            for i, c in enumerate(cells):
                slot = cell_slot(c.experiment, c.method_label, c.shape, c.scenario_label, c.repetition)
                replaced = by_slot.get(slot)
                if replaced is not None and replaced != c.key and replaced not in keys:
                    drop.add(replaced)
                if complete:
                    pos = i
                elif c.key in old:
                    pos = old[c.key][1]
                elif replaced is not None and replaced not in keys:
                    pos = old[replaced][1]
                else:
                    pos, next_pos = next_pos, next_pos + 1
                rows.append((suite, c.key, pos, slot))
            self.db.executemany("DELETE FROM suite_cells WHERE suite = ? AND key = ?",
                                [(suite, k) for k in drop])
            self.db.executemany("INSERT OR REPLACE INTO suite_cells (suite, key, position, slot) "
                                "VALUES (?, ?, ?, ?)", rows)
            self.db.executemany(
                "INSERT OR REPLACE INTO columns (name, unit, direction, doc, function, position) "
                "VALUES (?, ?, ?, ?, ?, ?)", list(columns))

    def start_run(self, **info: Any) -> int:
        """Insert a run row; the cells written until `finish_run` update its count and wall time."""
        with self.db:
            cur = self.db.execute(
                f"INSERT INTO runs ({', '.join(info)}) VALUES ({', '.join('?' * len(info))})", list(info.values()))
        self._run = (int(cur.lastrowid), time.monotonic())
        return int(cur.lastrowid)

    def finish_run(self, run_id: int, **info: Any) -> None:
        if self._run is not None and self._run[0] == run_id:
            self._run = None
        with self.db:
            self.db.execute(f"UPDATE runs SET {', '.join(f'{k} = ?' for k in info)} WHERE id = ?",
                            [*info.values(), run_id])

    # --- reads --------------------------------------------------------------------------
    def statuses(self) -> dict[str, Status]:
        """key -> status of every cell in the store."""
        return {key: Status(status) for key, status in self.db.execute("SELECT key, status FROM cells")}

    def adopt_versions(self, versions: dict[str, dict[str, str]]) -> None:
        """Add code versions to rows that lack them (key -> versions; those a row holds stay), e.g.
        the metric code fingerprints of rows written before they were recorded."""
        if not versions:
            return
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            for key, extra in versions.items():
                (held,) = self.db.execute("SELECT versions FROM cells WHERE key = ?", (key,)).fetchone()
                merged = {**extra, **json.loads(held)}
                self.db.execute("UPDATE cells SET versions = ? WHERE key = ?", (json.dumps(merged, sort_keys=True), key))

    def settled_versions(self) -> dict[str, dict[str, str]]:
        """key -> the code versions of every cell a resume keeps (`core.status.settled`)."""
        cur = self.db.execute("SELECT key, status, versions, CASE WHEN status = 'skipped' THEN diagnostics END "
                              "FROM cells")
        return {key: json.loads(versions) for key, status, versions, diag in cur
                if settled(status, json.loads(diag) if diag else None)}

    def versions(self, status: Status = Status.OK) -> dict[str, dict[str, str]]:
        """key -> the code versions recorded with each cell of `status` (method, packages, metric code)."""
        cur = self.db.execute("SELECT key, versions FROM cells WHERE status = ?", (Status(status).value,))
        return {key: json.loads(versions) for key, versions in cur}

    def rows(self, suite: str | None = None, experiment: str | None = None) -> list[dict[str, Any]]:
        """Rows as dicts (JSON columns decoded, `status` a Status), in plan order when a suite is given."""
        have = {r[1] for r in self.db.execute("PRAGMA table_info(cells)")}  # an older store read read-only lacks some
        select = [f"c.{c}" if c in have else f"{QUOTED_EMPTY if c in JSON_COLUMNS else 'NULL'} AS {c}" for c in CELL_COLUMNS]
        sql = f"SELECT {', '.join(select)} FROM cells c"
        args: list[Any] = []
        where = []
        if suite is not None:
            sql += " JOIN suite_cells s ON s.key = c.key AND s.suite = ?"
            args.append(suite)
        else:  # the cells some suite plans now (superseded rows are history, not results)
            where.append("c.key IN (SELECT key FROM suite_cells)")
        if experiment is not None:
            where.append("c.experiment = ?")
            args.append(experiment)
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += (" ORDER BY s.position" if suite is not None
                else " ORDER BY c.experiment, c.method_label, c.shape, c.scenario_label, c.repetition")
        out = []
        for values in self.db.execute(sql, args):
            row = dict(zip(CELL_COLUMNS, values))
            for col in JSON_COLUMNS:
                row[col] = json.loads(row[col])
            row["status"] = Status(row["status"])
            row["reference"] = bool(row["reference"])
            out.append(row)
        return out

    def counts(self, suite: str | None = None) -> dict[str, dict[Status, int]]:
        """experiment -> status -> number of cells."""
        out: dict[str, dict[Status, int]] = {}
        for row in self.rows(suite=suite):
            per = out.setdefault(row["experiment"], {s: 0 for s in Status})
            per[row["status"]] += 1
        return out

    def planned(self, suite: str) -> int:
        return self.db.execute("SELECT COUNT(*) FROM suite_cells WHERE suite = ?", (suite,)).fetchone()[0]

    def suites(self) -> list[str]:
        return [r[0] for r in self.db.execute("SELECT DISTINCT suite FROM suite_cells ORDER BY suite")]

    def columns(self) -> list[dict[str, Any]]:
        """Metric column specs in registration order."""
        cur = self.db.execute("SELECT name, unit, direction, doc, function FROM columns ORDER BY position, name")
        return [dict(zip(("name", "unit", "direction", "doc", "function"), r)) for r in cur]

    def runs(self, suite: str | None = None) -> list[dict[str, Any]]:
        cur = self.db.execute("SELECT * FROM runs" + (" WHERE suite = ?" if suite else "") + " ORDER BY id",
                              (suite,) if suite else ())
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r)) for r in cur]
