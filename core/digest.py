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
