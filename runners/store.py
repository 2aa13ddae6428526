"""Results store: SQLite (WAL) with one row per cell, arrays as content-addressed .npz beside it.

Only the parent process writes. Each write is one transaction, so an interrupted run loses
at most the cells in flight. Tables: `cells` (one row per cell key), `suite_cells` (which
suite planned which cell, so one cell can serve several suites), `columns` (metric column
unit/direction for the leaderboard) and `runs` (provenance of each `shapeuq run`).
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import tempfile
from pathlib import Path
from typing import Any, Iterable

import numpy as np

STATUSES = ("ok", "failed", "timeout", "skipped")
DB_NAME = "results.sqlite"
CELL_COLUMNS = (
    "key", "suite", "experiment", "method", "method_label", "params", "dataset", "shape",
    "scenario", "scenario_label", "scenario_params", "repetition", "status", "metrics",
    "diagnostics", "artifacts", "runtime_s", "error", "versions", "host", "started_at",
    "finished_at", "reference",
)
JSON_COLUMNS = ("params", "scenario_params", "metrics", "diagnostics", "artifacts", "versions")
SCHEMA = f"""
CREATE TABLE IF NOT EXISTS cells (
    key TEXT PRIMARY KEY, suite TEXT NOT NULL, experiment TEXT NOT NULL, method TEXT NOT NULL,
    method_label TEXT NOT NULL, params TEXT NOT NULL, dataset TEXT NOT NULL, shape TEXT NOT NULL,
    scenario TEXT NOT NULL, scenario_label TEXT NOT NULL, scenario_params TEXT NOT NULL,
    repetition INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ({", ".join(repr(s) for s in STATUSES)})),
    metrics TEXT NOT NULL, diagnostics TEXT NOT NULL, artifacts TEXT NOT NULL, runtime_s REAL,
    error TEXT, versions TEXT NOT NULL, host TEXT, started_at TEXT, finished_at TEXT,
    reference INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS cells_experiment ON cells (experiment, method_label);
CREATE TABLE IF NOT EXISTS suite_cells (suite TEXT NOT NULL, key TEXT NOT NULL, position INTEGER,
    PRIMARY KEY (suite, key));
CREATE TABLE IF NOT EXISTS columns (name TEXT PRIMARY KEY, unit TEXT, direction TEXT, doc TEXT,
    function TEXT, position INTEGER);
CREATE TABLE IF NOT EXISTS runs (id INTEGER PRIMARY KEY AUTOINCREMENT, suite TEXT, started_at TEXT,
    finished_at TEXT, cores INTEGER, jobs INTEGER, executor TEXT, git_revision TEXT,
    planned INTEGER, computed INTEGER, wall_s REAL, outcome TEXT);
"""


def array_hash(arr: np.ndarray) -> str:
    """sha256 of an array's dtype, shape and bytes (independent of how the .npz is zipped)."""
    arr = np.ascontiguousarray(arr)
    h = hashlib.sha256()
    h.update(f"{arr.dtype.str}|{arr.shape}|".encode())
    h.update(arr.tobytes())
    return h.hexdigest()


class Store:
    """The results of every cell under `root` (`root/results.sqlite`, `root/arrays/`)."""

    def __init__(self, root: str | os.PathLike, *, create: bool = True):
        self.root = Path(root)
        self.path = self.root / DB_NAME
        if not self.path.exists() and not create:
            raise FileNotFoundError(
                f"no results store at {self.path}; run `shapeuq run SUITE --results {self.root}` first")
        self.root.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, timeout=60, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript(SCHEMA)

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # --- arrays -------------------------------------------------------------------------
    def array_path(self, digest: str) -> Path:
        return self.root / "arrays" / digest[:2] / f"{digest}.npz"

    def save_array(self, arr: np.ndarray) -> str:
        """Write an array once under its content hash (atomically); return the hash."""
        arr = np.asarray(arr)
        digest = array_hash(arr)
        path = self.array_path(digest)
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                np.savez_compressed(fh, array=arr)
            os.replace(tmp, path)
        return digest

    def load_array(self, digest: str) -> np.ndarray:
        path = self.array_path(digest)
        if not path.exists():
            raise FileNotFoundError(f"array {digest} is not in the store at {self.root}")
        with np.load(path, allow_pickle=False) as data:
            return data["array"]

    # --- writes -------------------------------------------------------------------------
    def write(self, cell: Any, result: dict[str, Any]) -> None:
        """Insert or replace the row of one cell (its arrays are written first)."""
        if result["status"] not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {result['status']!r}")
        artifacts = {name: self.save_array(arr) for name, arr in result.get("artifacts", {}).items()}
        row = {
            "key": cell.key, "suite": cell.suite, "experiment": cell.experiment, "method": cell.method,
            "method_label": cell.method_label, "params": cell.params, "dataset": cell.dataset,
            "shape": cell.shape, "scenario": cell.scenario, "scenario_label": cell.scenario_label,
            "scenario_params": cell.scenario_params, "repetition": cell.repetition,
            "status": result["status"], "metrics": result.get("metrics", {}),
            "diagnostics": result.get("diagnostics", {}), "artifacts": artifacts,
            "runtime_s": result.get("runtime_s"), "error": result.get("error"),
            "versions": result.get("versions", {}), "host": result.get("host"),
            "started_at": result.get("started_at"), "finished_at": result.get("finished_at"),
            "reference": int(bool(cell.reference)),
        }
        values = [json.dumps(row[c], sort_keys=True) if c in JSON_COLUMNS else row[c] for c in CELL_COLUMNS]
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(
                f"INSERT OR REPLACE INTO cells ({', '.join(CELL_COLUMNS)}) "
                f"VALUES ({', '.join('?' * len(CELL_COLUMNS))})", values)

    def plan(self, suite: str, cells: Iterable[Any], columns: Iterable[tuple]) -> None:
        """Record which cells a suite holds and the metric columns' specs (one transaction)."""
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.executemany("INSERT OR REPLACE INTO suite_cells (suite, key, position) VALUES (?, ?, ?)",
                                [(suite, c.key, i) for i, c in enumerate(cells)])
            self.db.executemany(
                "INSERT OR REPLACE INTO columns (name, unit, direction, doc, function, position) "
                "VALUES (?, ?, ?, ?, ?, ?)", list(columns))

    def start_run(self, **info: Any) -> int:
        with self.db:
            cur = self.db.execute(
                f"INSERT INTO runs ({', '.join(info)}) VALUES ({', '.join('?' * len(info))})", list(info.values()))
        return int(cur.lastrowid)

    def finish_run(self, run_id: int, **info: Any) -> None:
        with self.db:
            self.db.execute(f"UPDATE runs SET {', '.join(f'{k} = ?' for k in info)} WHERE id = ?",
                            [*info.values(), run_id])

    # --- reads --------------------------------------------------------------------------
    def statuses(self) -> dict[str, str]:
        """key -> status of every cell in the store."""
        return dict(self.db.execute("SELECT key, status FROM cells"))

    def rows(self, suite: str | None = None, experiment: str | None = None) -> list[dict[str, Any]]:
        """Rows as dicts (JSON columns decoded), in plan order when a suite is given."""
        sql = f"SELECT {', '.join('c.' + c for c in CELL_COLUMNS)} FROM cells c"
        args: list[Any] = []
        where = []
        if suite is not None:
            sql += " JOIN suite_cells s ON s.key = c.key AND s.suite = ?"
            args.append(suite)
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
            row["reference"] = bool(row["reference"])
            out.append(row)
        return out

    def counts(self, suite: str | None = None) -> dict[str, dict[str, int]]:
        """experiment -> status -> number of cells."""
        out: dict[str, dict[str, int]] = {}
        for row in self.rows(suite=suite):
            per = out.setdefault(row["experiment"], {s: 0 for s in STATUSES})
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
