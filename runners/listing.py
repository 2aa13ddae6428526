"""`shapeuq list` from a cache of the registries' listing, so that a listing imports no method.

Filling the registries imports every module (torch, JAX, SciPy: seconds). The listing of every
kind is kept in a JSON file under the user's cache folder, keyed by what could change it: the
Python interpreter, the size and modification time of every source file of the package, the
modification times of the folders on the import path (installing or removing a package changes
them) and the entry points of `shapeuq.methods`. Any change, or a `--plugin`, recomputes it.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import sys
from pathlib import Path
from typing import Any

CACHE_VERSION = 1
PACKAGE_ROOT = Path(__file__).resolve().parents[1]
NOT_SOURCE = {"tests", "results", "leaderboard", "docs", "benchmarks", "__pycache__"}


def cache_path() -> Path:
    """Where the listing is cached ($XDG_CACHE_HOME/shapeuq, default ~/.cache/shapeuq)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "shapeuq" / "listing.json"


def environment_key() -> str:
    """A digest of everything the listing depends on besides a --plugin (see the module docstring)."""
    files = []
    for folder, subdirs, names in os.walk(PACKAGE_ROOT):
        subdirs[:] = sorted(d for d in subdirs if not d.startswith(".") and d not in NOT_SOURCE)
        for name in sorted(names):
            if name.endswith((".py", ".toml")):
                st = os.stat(os.path.join(folder, name))
                files.append((os.path.relpath(os.path.join(folder, name), PACKAGE_ROOT), st.st_mtime_ns, st.st_size))
    paths = [(p, os.stat(p).st_mtime_ns) for p in sys.path if p and os.path.isdir(p)]
    entry_points = sorted((ep.name, ep.value) for ep in importlib.metadata.entry_points(group="shapeuq.methods"))
    text = json.dumps([CACHE_VERSION, sys.executable, sys.version, files, paths, entry_points])
    return hashlib.sha256(text.encode()).hexdigest()


def compute() -> dict[str, Any]:
    """Fill the registries (every module) and list every kind, with the modules that failed;
    `foreign`: whether this process imported a module besides the package's and the entry points'
    (a plugin: the listing then is not the one to cache)."""
    from shapeuq.runners.discovery import KINDS, discover, listing

    found = discover(())
    entry_modules = {ep.module for ep in importlib.metadata.entry_points(group="shapeuq.methods")}
    return {"kinds": {kind: [list(row) for row in listing(kind)] for kind in KINDS},
            "failed_modules": dict(found.failed_modules),
            "foreign": any(not m.startswith("shapeuq.") and m not in entry_modules for m in found.imported)}


def load(plugins: tuple[str, ...] = (), path: Path | None = None) -> dict[str, Any]:
    """The listing of every kind: from the cache when its key holds, else computed (and cached).
    With plugins it is always computed (a plugin module can live anywhere)."""
    if plugins:
        from shapeuq.runners.discovery import discover

        discover(plugins)
        return compute()
    path = path or cache_path()
    key = environment_key()
    try:
        held = json.loads(path.read_text())
        if held.get("key") == key:
            return held["listing"]
    except (OSError, ValueError, KeyError, AttributeError):
        pass
    out = compute()
    if out["foreign"]:
        return out
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"key": key, "listing": out}))
        tmp.replace(path)
    except OSError:  # a read-only home: list without caching
        pass
    return out
