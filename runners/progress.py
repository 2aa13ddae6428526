"""A run's progress on stderr: counts per status, elapsed time and the cells running now.

On a terminal one status line, redrawn on a timer (so that a run whose first cells take minutes
still shows time passing and what is running) and whenever a cell starts or ends; the bar keeps a
fixed share of the line, and what does not fit (the running cells first) is cut, never the bar.
In a log file (a batch job) plain lines: one at once, one every `every` finished cells, one per
cell that is not ok, one after `heartbeat_s` without any, and a last one.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
from collections import Counter
from typing import Any, Callable

from shapeuq.core.status import Status

BAR_MIN, BAR_MAX = 10, 30  # characters of the bar on a terminal line


def cell_name(cell: Any) -> str:
    """A cell as a reader names it: experiment/method/shape/scenario (#repetition when > 0)."""
    rep = f"#{cell.repetition}" if cell.repetition else ""
    return f"{cell.experiment}/{cell.method_label}/{cell.shape}/{cell.scenario_label}{rep}"


def clock_text(seconds: float) -> str:
    """45s, 1m18s, 2h05m: a duration as a terminal line shows it."""
    s = int(max(seconds, 0))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


class Progress:
    """Progress of a run (off when quiet). `clock` gives the time (a test passes a fake one);
    `interval` is the terminal's redraw period, run by a daemon thread unless `timer` is False
    (then `tick()` redraws); `width` fixes the terminal width (default: the terminal's)."""

    def __init__(self, total: int, quiet: bool, already: int, *, jobs: int = 1, stream: Any = None,
                 every: int | None = None, clock: Callable[[], float] = time.monotonic, interval: float = 1.0,
                 heartbeat_s: float = 60.0, timer: bool = True, width: int | None = None):
        self.counts: Counter[Status] = Counter()
        self.total, self.already = total, already
        self.running: dict[str, str] = {}
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every = every or max(1, min(10, -(-total // 20)))
        self.clock, self.heartbeat_s, self.width = clock, heartbeat_s, width
        self.t0 = self.last_line = clock()
        self.poll: Callable[[], dict[str, str] | None] | None = None  # the running cells, asked on each tick
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if quiet:
            return
        head = f"{total} cells to run" + (f" ({already} already done)" if already else "") + f" on {jobs} worker(s)"
        self.note(head)
        if self.tty:
            self._draw()
            if timer:
                self._thread = threading.Thread(target=self._redraw_every, args=(interval,), daemon=True,
                                                name="shapeuq-progress")
                self._thread.start()

    # --- what a line says ---------------------------------------------------------------
    def _done(self) -> int:
        return sum(self.counts.values())

    def _counts(self) -> str:
        return " ".join(f"{s}={self.counts[s]}" for s in Status) + f" remaining={self.total - self._done()}"

    def _running(self, limit: int = 3) -> str:
        names = list(self.running.values())
        more = f" +{len(names) - limit} more" if len(names) > limit else ""
        return ("running: " + ", ".join(names[:limit]) + more) if names else ""

    def status_line(self) -> str:
        """The terminal line: bar, done/total, elapsed and estimate, the counts that are not zero, the
        running cells; cut to the width, the bar keeping its share."""
        width = self.width or shutil.get_terminal_size((100, 24)).columns
        done, elapsed = self._done(), self.clock() - self.t0
        n = max(BAR_MIN, min(BAR_MAX, width // 5))
        filled = round(n * done / self.total) if self.total else n
        eta = f" ~{clock_text(elapsed / done * (self.total - done))} left" if 0 < done < self.total else ""
        counts = " ".join(f"{s} {self.counts[s]}" for s in Status if self.counts[s])
        names = list(self.running.values())
        run = (f"running {len(names)}: " + ", ".join(names) if names
               else "waiting for the first cell" if done == 0 else "")
        line = f"[{'#' * filled}{'.' * (n - filled)}] {done}/{self.total} {clock_text(elapsed)}{eta}"
        for part in (counts, run):
            if part:
                line += " | " + part
        return line if len(line) < width else line[: width - 2] + "…"

    # --- drawing ------------------------------------------------------------------------
    def _draw(self) -> None:
        self.stream.write("\r\x1b[K" + self.status_line())
        self.stream.flush()

    def _line(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r\x1b[K" + text + "\n")
            self._draw()
        else:
            print(text, file=self.stream, flush=True)
        self.last_line = self.clock()

    def note(self, text: str) -> None:
        """A line of its own (above the status line on a terminal), e.g. the Dask dashboard's address."""
        if not self.quiet:
            with self._lock:
                self._line(text)

    def tick(self) -> None:
        """Redraw the terminal line (elapsed time, running cells); in a log, a line after `heartbeat_s`
        without one."""
        if self.quiet:
            return
        found = self.poll() if self.poll is not None else None
        with self._lock:
            if found is not None:
                self.running = found
            if self.tty:
                self._draw()
            elif self.clock() - self.last_line >= self.heartbeat_s:
                self._log_line()

    def _redraw_every(self, interval: float) -> None:
        while not self._stop.wait(interval):
            try:
                self.tick()
            except Exception:  # noqa: BLE001 - a failing poll (e.g. a lost scheduler) must not end the run
                continue

    def _log_line(self) -> None:
        done, elapsed = self._done(), self.clock() - self.t0
        eta = f", about {elapsed / done * (self.total - done):.0f} s left" if 0 < done < self.total else ""
        run = self._running()
        self._line(f"cells {done}/{self.total} ({100 * done / max(self.total, 1):.0f}%) {self._counts()}; "
                   f"{elapsed:.0f} s{eta}" + (f"; {run}" if run else ""))

    # --- events -------------------------------------------------------------------------
    def start(self, cell: Any) -> None:
        """A worker began `cell`."""
        with self._lock:
            self.running[cell.key] = cell_name(cell)
            if self.tty and not self.quiet:
                self._draw()

    def update(self, status: Status, cell: Any = None, error: str | None = None) -> None:
        """`cell` finished with `status`."""
        with self._lock:
            self.counts[Status(status)] += 1
            if cell is not None:
                self.running.pop(cell.key, None)
            if self.quiet:
                return
            if status != Status.OK and cell is not None:
                lines = [ln.strip() for ln in (error or "").splitlines() if ln.strip()]
                self._line(f"  {status}: {cell_name(cell)} ({(lines[-1] if lines else 'no reason')[:160]})")
            if self.tty:
                self._draw()
                return
            done = self._done()
            if done % self.every == 0 or done == self.total:
                self._log_line()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.tty and not self.quiet:
            with self._lock:
                self._draw()
                self.stream.write("\n")
                self.stream.flush()
