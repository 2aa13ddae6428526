"""The status of a cell: one of four strings, shared by the runner, the store and the leaderboard."""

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

    def __str__(self) -> str:
        return self.value

    @classmethod
    def _missing_(cls, value: Any) -> Status:
        raise ValueError(f"status must be one of {', '.join(s.value for s in cls)}, got {value!r}")
