"""What every atlas benchmark starts from: its command line (its docstring's first line and `--atlas`)
and the CPU its page names."""

from __future__ import annotations

import argparse
from pathlib import Path


def atlas_parser(doc: str, atlas: str = "default") -> argparse.ArgumentParser:
    """A parser described by the first line of `doc` with `--atlas NAME_OR_PATH` (default `atlas`)."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--atlas", default=atlas, help=f"atlas name or checkpoint path (default: {atlas})")
    return p


def cpu_name() -> str:
    """The CPU's model name (/proc/cpuinfo), or "unknown"."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"
