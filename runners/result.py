"""The result of one cell: what a worker sends back to the runner and the store writes as a row.

A plain dataclass of picklable values (arrays only under `artifacts`), so it crosses the worker
pipe and Dask unchanged.
"""

from __future__ import annotations

import datetime as _dt
import socket
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapeuq.core.status import Status


def now() -> str:
    """The current UTC time as ISO text (milliseconds), as results and runs record it."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


@dataclass
class CellResult:
    """One cell's outcome: status, scalar metrics and diagnostics, arrays, reason, provenance.

    `error` is the reason of a cell that is not ok (a traceback for `failed`); `diagnostics` also
    carries what the harness adds (time breakdown, worker pid and memory mappings, `retried`).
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

    def __post_init__(self) -> None:
        self.status = Status(self.status)  # a string from a caller or a test; refuses unknown ones

    @classmethod
    def empty(cls, cell: Any, status: Status | str, error: str | None = None,
              started_at: str | None = None) -> CellResult:
        """A result with no metrics for `cell` (a Cell): the start of a run, or an outcome the
        parent decides (timeout, a dead worker, an unavailable method)."""
        stamp = now()
        return cls(key=cell.key, status=status, error=error, versions={"method": cell.method_version},
                   host=socket.gethostname(), started_at=started_at or stamp, finished_at=stamp)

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
