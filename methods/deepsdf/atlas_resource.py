"""The resource "atlas": what a method whose `needs` name "atlas" gets in `Context.atlas`.

The suite's `atlas` (a shipped name or a checkpoint path) is its spec. The harness finds this class
in `core.registry.RESOURCES` (it never imports the atlas code): the suite asks for the checkpoint's
path and digest (they join every cell's key) and a worker loads the atlas once and keeps it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from shapeuq.core.digest import file_sha256
from shapeuq.core.registry import resource


@resource("atlas")
class AtlasResource:
    """A DeepSDF atlas by name ("tiny", "default", "paper") or checkpoint path."""

    @classmethod
    def path(cls, spec: str) -> Path:
        """The checkpoint file the spec stands for."""
        from shapeuq.methods.deepsdf.atlas import resolve

        return resolve(spec)

    @classmethod
    def digest(cls, spec: str) -> str:
        """sha256 of the checkpoint; "missing" for a shipped name whose file is not there (its cells then
        say how to train it); ValueError for anything else that is no checkpoint."""
        from shapeuq.methods.deepsdf.atlas import CHECKPOINT_DIR, NAMED

        path = cls.path(spec)
        if not path.is_file():
            if spec in NAMED:
                return "missing"
            raise ValueError(f"unknown atlas {spec!r}: no checkpoint file at {path}; allowed: "
                             f"{', '.join(NAMED)} (shipped in {CHECKPOINT_DIR}) or the path of a "
                             ".safetensors file written by `shapeuq train-atlas`")
        return file_sha256(path)

    @classmethod
    def load(cls, spec: str) -> Any:
        """The atlas (MethodUnavailable, naming the command that trains it, when it is missing)."""
        from shapeuq.methods.deepsdf.atlas import load_atlas

        return load_atlas(spec)
