"""sha256 of a file, read once per process for each version of the file.

Cells' keys hold the digests of the files their methods read (the atlas checkpoint, a misfit
model); the suite and every worker ask for them often, so the digest is cached by the file's
identity (resolved path, inode, size, modification and change times): a rewritten file is read again.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_DIGESTS: dict[tuple, str] = {}


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of the file's bytes (FileNotFoundError if it does not exist)."""
    p = Path(path)
    stat = p.stat()
    ident = (str(p.resolve()), stat.st_ino, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns)
    if ident not in _DIGESTS:
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        _DIGESTS[ident] = h.hexdigest()
    return _DIGESTS[ident]


def code_digest(root: str | os.PathLike, parts: tuple[str, ...]) -> str:
    """Hex sha256 over the Python sources of `parts` (files or folders, relative to `root`): each file's
    relative path and bytes, in sorted order. A generated file records the digest of the code that
    wrote it, so that a test can tell when that code has changed since (`tests/leaderboard/test_fresh.py`)."""
    base = Path(root)
    files = sorted({f for part in parts for f in ([base / part] if (base / part).is_file()
                                                  else (base / part).rglob("*.py"))
                    if "__pycache__" not in f.parts})
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(base).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()
