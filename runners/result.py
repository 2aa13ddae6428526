"""The result of one cell: what a worker sends back to the runner and the store writes as a row.

A plain dataclass of picklable values (arrays only under `artifacts`), so it crosses the worker
pipe and Dask unchanged.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import inspect
import marshal
import socket
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from shapeuq.core.status import Status


def now() -> str:
    """The current UTC time as ISO text (milliseconds), as results and runs record it."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def code_fingerprint(fn: Callable) -> str:
    """A short digest of a function's own source text (its code object where no source is at hand):
    what a stored row records of each metric function that scored it, so that a run recomputes the
    rows a changed function scored. Helpers it calls are not included (a metric that wants its
    helpers' changes to count can declare `fn.version`, which is then used instead)."""
    version = getattr(fn, "version", None)
    if version is not None:
        return f"v{version}"
    try:
        text = inspect.getsource(fn).encode()
    except (OSError, TypeError):
        text = marshal.dumps(fn.__code__)
    return hashlib.sha256(text).hexdigest()[:16]


def metric_versions(names: tuple[str, ...] | list[str], functions: Any) -> dict[str, str]:
    """{"metric.<name>": code_fingerprint} of the named metric functions (looked up in `functions`,
    the METRIC_FUNCTIONS registry), as a row's `versions` holds them."""
    return {f"metric.{name}": code_fingerprint(functions.get(name)) for name in names}


def stale_metrics(recorded: dict[str, str], current: dict[str, str]) -> list[str]:
    """The metric functions whose recorded fingerprint differs from the current one (a row recorded
    without fingerprints has nothing to compare and is taken as current)."""
    return [k[len("metric."):] for k, v in current.items() if k in recorded and recorded[k] != v]


@dataclass
class CellResult:
    """One cell's outcome: status, scalar metrics and diagnostics, arrays, reason, provenance.

    `error` is the reason of a cell that is not ok (a traceback for `failed`); `diagnostics` also
    carries what the harness adds (time breakdown, worker pid and memory mappings, `retried`);
    `log` is what the cell's worker printed to its stdout while running it (the end of it).
    """

    key: str
    status: Status
    metrics: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    artifacts: dict[str, np.ndarray] = field(default_factory=dict)
    runtime_s: float | None = None
    error: str | None = None
    versions: dict[str, str] = field(default_factory=dict)
    host: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    log: str | None = None

    def __post_init__(self) -> None:
        self.status = Status(self.status)  # a string from a caller or a test; refuses unknown ones

    @classmethod
    def empty(cls, cell: Any, status: Status | str, error: str | None = None,
              started_at: str | None = None, runtime_s: float | None = None) -> CellResult:
        """A result with no metrics for `cell` (a Cell): the start of a run, or an outcome the
        parent decides (timeout, a dead worker, an unavailable method), which passes when the cell
        started and how long it ran until then."""
        stamp = now()
        return cls(key=cell.key, status=status, error=error, versions={"method": cell.method_version},
                   host=socket.gethostname(), started_at=started_at or stamp, finished_at=stamp,
                   runtime_s=runtime_s)

    @property
    def ok(self) -> bool:
        return self.status == Status.OK

    def retried(self, first_death: str) -> CellResult:
        """Mark this as the result of a second attempt, after the first worker died (`first_death`).

        The note goes into the diagnostics of every retried result (ok or not) and is appended to
        the reason of one that is not ok, so a cell that died twice is failed with both reasons.
        """
        note = f"retried after {first_death}"
        self.diagnostics["retried"] = note
        if not self.ok:
            self.error = f"{self.error} ({note})"
        return self
