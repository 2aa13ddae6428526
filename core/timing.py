"""Per-cell time breakdown: the pieces of a cell report the phase they run in, exclusively.

The harness starts a `Breakdown` for a cell (`start()`); code anywhere charges its wall time to a
named phase with `with phase("mesh"): ...`. Phases nest: time inside an inner phase is charged to
it alone (the outer phase pauses), so the phases of a cell add up to its wall time. Without a
running breakdown `phase` costs one global lookup, so library code may use it unconditionally.
"""

from __future__ import annotations

import contextlib
import functools
import time
from typing import Any, Callable, Iterator

#: The phases the harness reports (diagnostics `time.<phase>_s`); others are allowed and reported too.
#: import: the worker's imports for the cell (its first cell pays them); overhead: the harness's
#: own work (atlas load, checks, conversion of the results); the rest are the parts of the cell.
PHASES = ("import", "overhead", "scenario", "fit", "mesh", "truth", "predictive", "metrics")


class Breakdown:
    """Exclusive wall time per phase (seconds), for the phase stack entered since `start()`."""

    def __init__(self, base: str = "overhead") -> None:
        self.totals: dict[str, float] = {}
        self._stack = [base]
        self._since = time.perf_counter()

    def _switch(self) -> None:
        now = time.perf_counter()
        top = self._stack[-1]
        self.totals[top] = self.totals.get(top, 0.0) + (now - self._since)
        self._since = now

    def enter(self, name: str) -> None:
        self._switch()
        self._stack.append(name)

    def leave(self) -> None:
        self._switch()
        if len(self._stack) > 1:
            self._stack.pop()

    def add(self, name: str, seconds: float) -> None:
        """Charge time measured elsewhere (e.g. before the breakdown started) to a phase."""
        self.totals[name] = self.totals.get(name, 0.0) + float(seconds)

    def snapshot(self) -> dict[str, float]:
        """Totals so far, the running phase included."""
        self._switch()
        return dict(self.totals)

    def diagnostics(self) -> dict[str, float]:
        """`time.<phase>_s` for every phase seen (the standard ones always), and `time.total_s`."""
        totals = self.snapshot()
        out = {f"time.{name}_s": float(totals.get(name, 0.0)) for name in PHASES}
        out.update({f"time.{name}_s": float(v) for name, v in totals.items() if name not in PHASES})
        out["time.total_s"] = float(sum(totals.values()))
        return out


_CURRENT: Breakdown | None = None


def start(base: str = "overhead") -> Breakdown:
    """Start (and make current) a breakdown for this process; returns it."""
    global _CURRENT
    _CURRENT = Breakdown(base)
    return _CURRENT


def stop() -> Breakdown | None:
    """Stop recording; returns the breakdown that was current."""
    global _CURRENT
    current, _CURRENT = _CURRENT, None
    return current


def current() -> Breakdown | None:
    return _CURRENT


@contextlib.contextmanager
def phase(name: str) -> Iterator[None]:
    """Charge the wall time of the block to `name` (exclusive of phases entered inside it)."""
    b = _CURRENT
    if b is None:
        yield
        return
    b.enter(name)
    try:
        yield
    finally:
        b.leave()


def timed(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator form of `phase`."""
    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def inner(*args: Any, **kwargs: Any) -> Any:
            with phase(name):
                return fn(*args, **kwargs)
        return inner
    return wrap
