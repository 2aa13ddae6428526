"""Worker processes: one persistent child per slot, pinned to one thread, killed with its parent.

The parent starts `python -m shapeuq.runners.worker RFD WFD` with two pipes (not stdout, so a
method's prints do not corrupt the protocol). The worker's stdout is a file of its own, never the
runner's: what a cell prints there becomes that cell's `log` (the end of it, `LOG_LIMIT` bytes),
also when the cell times out or kills its worker. Protocol: parent sends a Cell (or None to stop);
the child answers ("started", key) once the cell's modules are imported and then
("result", CellResult). A plain subprocess (not multiprocessing) so that Dask's daemonic worker
processes can start one too.

Each result carries the worker's count of memory mappings (`diagnostics["worker_maps"]`, lines of
/proc/self/maps after the cell). XLA's compiled programs add mappings that are never returned (about
1,800 per NumPyro fit were measured), and at the kernel's vm.max_map_count a compile fails with
"Cannot allocate memory" and XLA's error path segfaults; the parent therefore replaces a worker whose
count passes `recycle_limit()` before that happens.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import time
from multiprocessing.connection import Connection
from typing import Any

THREAD_ENV = {
    "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
    "TF_NUM_INTRAOP_THREADS": "1", "TF_NUM_INTEROP_THREADS": "1",
}
CPU_ENV = "SHAPEUQ_WORKER_CPU"  # the core a local worker pins itself to (set by the parent)
MAX_MAPS_ENV = "SHAPEUQ_WORKER_MAX_MAPS"  # overrides the recycle limit (a number of mappings)
RECYCLE_FRACTION = 0.5  # recycle a worker once its mappings pass this fraction of vm.max_map_count
DEFAULT_MAX_MAP_COUNT = 65530  # the kernel's default vm.max_map_count


def map_count() -> int | None:
    """Number of memory mappings of this process (lines of /proc/self/maps), None where unknown."""
    try:
        with open("/proc/self/maps", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return None


def max_map_count() -> int:
    """The kernel's per-process limit on memory mappings (vm.max_map_count)."""
    try:
        with open("/proc/sys/vm/max_map_count") as fh:
            return int(fh.read().strip())
    except (OSError, ValueError):
        return DEFAULT_MAX_MAP_COUNT


def recycle_limit(max_maps: int | None = None) -> int:
    """Mappings above which a worker is replaced: `max_maps`, else $SHAPEUQ_WORKER_MAX_MAPS, else
    RECYCLE_FRACTION of vm.max_map_count (half leaves room for the next cell's compiles)."""
    if max_maps is None and os.environ.get(MAX_MAPS_ENV):
        try:
            max_maps = int(os.environ[MAX_MAPS_ENV])
        except ValueError:
            raise ValueError(f"{MAX_MAPS_ENV} must be a whole number of memory mappings, "
                             f"got {os.environ[MAX_MAPS_ENV]!r}") from None
    if max_maps is None:
        return int(RECYCLE_FRACTION * max_map_count())
    if max_maps < 1:
        raise ValueError(f"the worker recycle limit must be at least 1 mapping, got {max_maps}")
    return int(max_maps)


def cpu_slots(jobs: int) -> list[int | None]:
    """The core of each of `jobs` local workers: one core each while there are enough, else None.

    Pinning is what actually keeps XLA to one core (its thread pool is sized by the affinity mask;
    XLA_FLAGS alone do not stop it from using every core) and keeps two workers off each other's core.
    """
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return [None] * jobs
    return [cpus[i] for i in range(jobs)] if jobs <= len(cpus) else [None] * jobs


def pin_to_cpu() -> None:
    """Restrict this process to the core named by the parent (before jax or torch start threads)."""
    cpu = os.environ.get(CPU_ENV)
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {int(cpu)})
        except OSError:  # the core went away (cgroup change): run unpinned
            pass
IMPORT_GRACE_S = 300.0  # time allowed for a cell's imports before its own timeout starts
LOG_LIMIT = 20_000  # bytes of a cell's stdout kept in its row (the end of it)


def _stdout_file() -> int:
    """An unnamed file in append mode for a worker's stdout (append: after the parent empties it,
    the worker writes from its start again)."""
    fd, path = tempfile.mkstemp(prefix="shapeuq-worker-", suffix=".out")
    os.unlink(path)
    fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_APPEND)
    return fd


def worker_env(cpu: int | None = None) -> dict[str, str]:
    """The parent's environment plus one-thread pinning (and the core, if any) and the parent's sys.path."""
    env = dict(os.environ)
    env.update(THREAD_ENV)
    env.pop(CPU_ENV, None)
    if cpu is not None:
        env[CPU_ENV] = str(cpu)
    if "XLA_FLAGS" in os.environ and "xla_cpu_multi_thread_eigen" not in os.environ["XLA_FLAGS"]:
        env["XLA_FLAGS"] = f"{os.environ['XLA_FLAGS']} {THREAD_ENV['XLA_FLAGS']}"
    env["PYTHONPATH"] = python_path()
    return env


def python_path() -> str:
    """This process's sys.path as a PYTHONPATH (existing folders, in order, each once), so that a
    child process (a worker, a Dask worker) imports the same modules, plugins included."""
    return os.pathsep.join(dict.fromkeys(p for p in sys.path if p and os.path.isdir(p)))


class WorkerProcess:
    """A child process that runs cells one at a time; the parent enforces timeouts by killing it."""

    def __init__(self, cpu: int | None = None) -> None:
        from shapeuq.runners.result import now

        self._now = now
        self.cpu = cpu
        c_read, p_write = os.pipe()
        p_read, c_write = os.pipe()
        self.out_fd = _stdout_file()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "shapeuq.runners.worker", str(c_read), str(c_write)],
            pass_fds=(c_read, c_write), env=worker_env(cpu), stdin=subprocess.DEVNULL, stdout=self.out_fd,
        )
        os.close(c_read)
        os.close(c_write)
        self.tx = Connection(p_write, readable=False)
        self.rx = Connection(p_read, writable=False)
        self.cell: Any = None
        self.started_at: str | None = None  # when the current cell started (its imports done, if they are)
        self.left_log: str | None = None  # set by kill(): the output not yet taken
        self._t_start = 0.0
        self.deadline = float("inf")
        self.cells_done = 0  # results received from this process
        self.maps: int | None = None  # its memory mappings after the last cell, as it reported

    def worn_out(self, limit: int) -> bool:
        """Whether this idle worker's mappings passed `limit` (then replace it: see the module doc)."""
        return not self.busy and self.maps is not None and self.maps > limit

    @property
    def busy(self) -> bool:
        return self.cell is not None

    def submit(self, cell: Any) -> None:
        self.cell = cell
        self._started()
        self.deadline = time.monotonic() + cell.timeout_s + IMPORT_GRACE_S
        self.tx.send(cell)

    def _started(self) -> None:
        self.started_at, self._t_start = self._now(), time.monotonic()

    def elapsed(self) -> float:
        """Seconds since the current cell started."""
        return time.monotonic() - self._t_start

    def take_log(self) -> str | None:
        """What the worker printed since the last call (its last LOG_LIMIT bytes), None if nothing;
        the file is emptied."""
        try:
            size = os.fstat(self.out_fd).st_size
            data = os.pread(self.out_fd, min(size, LOG_LIMIT), max(0, size - LOG_LIMIT))
            os.ftruncate(self.out_fd, 0)
        except OSError:
            return None
        if not data:
            return None
        text = data.decode("utf-8", errors="replace")
        return text if size <= LOG_LIMIT else f"[... first {size - LOG_LIMIT} bytes left out]\n{text}"

    def receive(self) -> tuple[str, Any]:
        """Read one message: ("started", key), ("result", CellResult) or ("died", reason)."""
        try:
            kind, payload = self.rx.recv()
        except (EOFError, OSError, ConnectionResetError):
            return "died", self._death_reason()
        if kind == "started":
            self._started()
            self.deadline = time.monotonic() + self.cell.timeout_s
        elif kind == "result":
            self.cell = None
            self.deadline = float("inf")
            self.cells_done += 1
            self.maps = payload.diagnostics.get("worker_maps")
            payload.log = self.take_log()
        return kind, payload

    def _death_reason(self) -> str:
        try:
            code = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.kill()
            code = self.proc.returncode
        if code is not None and code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            hint = " (out of memory?)" if -code == signal.SIGKILL else ""
            return f"worker process died with {name}{hint}"
        return f"worker process exited with code {code}"

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for conn in (self.tx, self.rx):
            try:
                conn.close()
            except OSError:
                pass
        if self.out_fd >= 0:
            self.left_log = self.take_log()  # what the cell it was running printed (timeout, death)
            os.close(self.out_fd)
            self.out_fd = -1

    def stop(self) -> None:
        """Ask the worker to exit, then make sure it has."""
        try:
            self.tx.send(None)
            self.proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired, BrokenPipeError):
            pass
        self.kill()


def _die_with_parent() -> None:
    """Linux: the kernel sends SIGKILL to this process when its parent (thread) exits."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        return


def _flush_stdout() -> None:
    """Flush Python's and C's stdout buffers (a method may print from either)."""
    try:
        sys.stdout.flush()
        ctypes.CDLL(None).fflush(None)
    except (OSError, ValueError, AttributeError):
        pass


def main(read_fd: int, write_fd: int) -> None:
    pin_to_cpu()
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    rx = Connection(read_fd, writable=False)
    tx = Connection(write_fd, readable=False)
    t_import = time.perf_counter()
    from shapeuq.core.status import Status
    from shapeuq.runners.cell import prepare, run_cell
    from shapeuq.runners.result import CellResult

    startup_s = time.perf_counter() - t_import  # the harness's own imports, charged to the first cell
    done = 0
    while True:
        try:
            cell = rx.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if cell is None:
            return
        t0 = time.perf_counter()
        try:
            prepare(cell)
        except (Exception, SystemExit):  # noqa: BLE001 - run_cell imports again and records the traceback
            pass
        import_s = time.perf_counter() - t0 + startup_s  # the first cell of a worker pays its imports
        startup_s = 0.0
        tx.send(("started", cell.key))
        result = run_cell(cell, import_s=import_s)
        done += 1
        worker = {"worker_maps": map_count(), "worker_pid": os.getpid(), "worker_cell": done}
        result.diagnostics.update(worker)
        _flush_stdout()  # the cell's prints reach its log before the parent reads it
        try:
            tx.send(("result", result))
        except Exception as exc:  # noqa: BLE001 - e.g. a diagnostic that does not pickle
            failed = CellResult.empty(cell, Status.FAILED, f"the cell's result could not be sent back: {exc!r}")
            failed.diagnostics.update(worker)
            tx.send(("result", failed))


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
