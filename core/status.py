"""The status of a cell: one of five strings, shared by the runner, the store and the leaderboard."""

from __future__ import annotations

import enum
from typing import Any


class Status(str, enum.Enum):
    """How a cell ended. The values are the strings the store holds (its schema checks them), so a
    Status compares, hashes, formats and serialises as its value: `Status.OK == "ok"`."""

    OK = "ok"  # fitted and scored
    FAILED = "failed"  # raised, died twice, or its result could not be sent back (the reason says which)
    TIMEOUT = "timeout"  # killed past its time limit
    SKIPPED = "skipped"  # refused before any work: the method cannot take the observation or is unavailable
    UNSCORED = "unscored"  # fitted, but no metric could score the result (the reason names each function's cause)

    def __str__(self) -> str:
        return self.value

    @classmethod
    def _missing_(cls, value: Any) -> Status:
        raise ValueError(f"status must be one of {', '.join(s.value for s in cls)}, got {value!r}")


def settled(status: Status | str, diagnostics: dict[str, Any] | None = None) -> bool:
    """Whether a stored cell needs no rerun on resume: the same key gives the same outcome again.

    `ok` and `unscored` are settled (a cell's numbers are a function of its key); a `skipped` cell
    only when the method refused the observation itself (`refusal` = "observation" in its
    diagnostics): a skip for a missing package or resource may end once it is installed."""
    status = Status(status)
    if status in (Status.OK, Status.UNSCORED):
        return True
    return status == Status.SKIPPED and (diagnostics or {}).get("refusal") == "observation"
