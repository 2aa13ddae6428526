"""`shapeuq list` reads a cached listing while nothing it depends on changed, and recomputes it when
a source file, the import path's folders or a plugin change it."""

import os

from shapeuq.cli import main
from shapeuq.runners import listing
from shapeuq.runners.discovery import _STATE
from shapeuq.runners.discovery import listing as registry_listing


def test_the_cached_listing_is_the_computed_one_until_a_source_changes(tmp_path, monkeypatch):
    monkeypatch.setattr(_STATE, "imported", [m for m in _STATE.imported if m.startswith("shapeuq.")])  # no plugin
    root = tmp_path / "pkg"
    root.mkdir()
    (root / "mod.py").write_text("x = 1\n")
    monkeypatch.setattr(listing, "PACKAGE_ROOT", root)
    calls = []
    real = listing.compute
    monkeypatch.setattr(listing, "compute", lambda: calls.append(1) or real())
    cache = tmp_path / "cache" / "listing.json"
    first = listing.load(path=cache)
    assert listing.load(path=cache) == first and len(calls) == 1  # the second came from the cache
    assert first["kinds"]["methods"] == [list(r) for r in registry_listing("methods")]
    st = os.stat(root / "mod.py")
    os.utime(root / "mod.py", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # an edited source file
    assert listing.load(path=cache) == first and len(calls) == 2
    cache.write_text("{not json")  # a damaged cache is recomputed, never an error
    assert listing.load(path=cache) == first and len(calls) == 3
    listing.load(("shapeuq_testplugin",), path=cache)  # a plugin: always computed
    assert len(calls) == 4


def test_list_prints_the_same_from_the_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(_STATE, "imported", [m for m in _STATE.imported if m.startswith("shapeuq.")])
    assert main(["list", "methods"]) == 0
    computed = capsys.readouterr().out
    assert (tmp_path / "shapeuq" / "listing.json").is_file()
    assert main(["list", "methods"]) == 0
    assert capsys.readouterr().out == computed and "nuts-numpyro " in computed


def test_a_process_with_a_plugin_imported_does_not_cache_its_listing(tmp_path, discovered):
    cache = tmp_path / "listing.json"
    out = listing.load(path=cache)  # the test plugin is imported in this process
    assert out["foreign"] and "toy-mean" in {r[0] for r in out["kinds"]["methods"]} and not cache.exists()
