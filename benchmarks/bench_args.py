"""The command line every atlas benchmark starts from: its docstring's first line and `--atlas`."""

from __future__ import annotations

import argparse


def atlas_parser(doc: str, atlas: str = "default") -> argparse.ArgumentParser:
    """A parser described by the first line of `doc` with `--atlas NAME_OR_PATH` (default `atlas`)."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--atlas", default=atlas, help=f"atlas name or checkpoint path (default: {atlas})")
    return p
