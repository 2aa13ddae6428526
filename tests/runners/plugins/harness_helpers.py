"""Helpers shared by the harness tests (importable because conftest puts this folder on sys.path)."""

import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

PLUGINS = Path(__file__).parent
TOY_SUITE = PLUGINS / "toy.toml"


def toy_suite(tmp_path: Path, methods: list[str], *, timeout_s: float = 4, reps: int = 1,
              shapes: str = '"test"', extra: str = "", name: str = "toyrun") -> Path:
    """Write a suite over the toy dataset with the given method entries (TOML inline tables)."""
    entries = "\n".join(f"[[experiments.toy.methods]]\n{m}\n" for m in methods)
    text = (f'name = "{name}"\nseed = 3\n{extra}\n[defaults]\ntimeout_s = {timeout_s}\nrepetitions = {reps}\n'
            f'dataset = "toy"\nshapes = {shapes}\n\n[experiments.toy]\n{entries}\n'
            '[[experiments.toy.scenarios]]\nscenario = "toy-points"\n')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def runner(root: Path, *args: str, plugin: str = "shapeuq_testplugin") -> subprocess.Popen:
    """Start `shapeuq run ARGS` as a subprocess writing to the store in `root`.

    SIGINT is reset to its default in the child: a test run started in the background (`make test &`)
    inherits SIGINT ignored, and Python then installs no Ctrl-C handler, so Ctrl-C tests could not work.
    """
    cmd = [sys.executable, "-m", "shapeuq.cli", "run", *args, "--plugin", plugin,
           "--results", str(root), "--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def wait_rows(root: Path, n: int, proc: subprocess.Popen, limit: float = 120) -> None:
    """Wait until the runner `proc` has written at least n rows to the store in `root`."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        assert proc.poll() is None, proc.communicate()
        try:
            with sqlite3.connect(root / "results.sqlite", timeout=5) as db:
                if db.execute("SELECT COUNT(*) FROM cells").fetchone()[0] >= n:
                    return
        except sqlite3.OperationalError:
            pass
        time.sleep(0.05)
    raise AssertionError("the runner wrote no rows in time")


def children(pid: int) -> list[int]:
    """Process ids of the children of `pid`."""
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]
