"""Discovery: built-in modules that fail, entry points, --plugin modules, unavailable methods."""

import sys
import textwrap

import pytest

from shapeuq.core.registry import METHODS
from shapeuq.runners import discovery
from shapeuq.cli import main

PLUGIN_METHOD = '''
from dataclasses import dataclass
from shapeuq.core.registry import method
from shapeuq.core.types import Method

@method("{name}")
class M(Method):
    """{doc}"""
    @dataclass(frozen=True)
    class Params:
        pass
    requires = {requires!r}
    def fit(self, observation, context):
        raise RuntimeError("not run here")
'''


@pytest.fixture
def pkgdir(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for name in [n for n in METHODS.names() if n.startswith("regtest-")]:
        METHODS.remove(name)
    for mod in [m for m in sys.modules if m.startswith("regtest_")]:
        del sys.modules[mod]
    for key in [k for k in discovery._STATE.failed_modules if "regtest_" in k]:
        del discovery._STATE.failed_modules[key]


def write(pkgdir, module, name, doc="a plugin method", requires=()):
    (pkgdir / f"{module}.py").write_text(PLUGIN_METHOD.format(name=name, doc=doc, requires=tuple(requires)))


def test_failing_builtin_modules_are_reported_not_raised(pkgdir, monkeypatch, capsys):
    (pkgdir / "regtest_broken.py").write_text("raise RuntimeError('boom at import')\n")
    monkeypatch.setattr(discovery, "BUILTIN_MODULES", ("regtest_broken", "regtest_absent"))
    found = discovery.discover()
    assert found.failed_modules["regtest_broken"] == "RuntimeError: boom at import"
    assert found.failed_modules["regtest_absent"] == "module not found: regtest_absent"
    assert main(["list", "methods"]) == 0
    out = capsys.readouterr()
    assert "regtest_broken" in out.err and "boom at import" in out.err


def test_plugin_method_and_unavailable_method(pkgdir, capsys):
    write(pkgdir, "regtest_plug", "regtest-plug", doc="fits nothing")
    write(pkgdir, "regtest_needy", "regtest-needy", requires=("regtest_not_installed_mod",))
    assert main(["list", "methods", "--plugin", "regtest_plug", "--plugin", "regtest_needy"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert lines["regtest-plug"].split()[1] == "ok" and "fits nothing" in lines["regtest-plug"]
    assert lines["regtest-needy"].split()[1] == "unavailable"
    assert "missing optional dependency: regtest_not_installed_mod" in lines["regtest-needy"]
    assert discovery.origin("methods", "regtest-plug") == "regtest_plug"
    assert discovery.method_unavailable("regtest-plug") is None


def test_missing_plugin_is_a_clear_error(pkgdir, capsys):
    assert main(["list", "--plugin", "regtest_nowhere"]) == 2
    assert "--plugin 'regtest_nowhere' could not be imported: module not found" in capsys.readouterr().err


def test_duplicate_name_across_plugins_names_both_places(pkgdir):
    write(pkgdir, "regtest_dup_a", "regtest-dup")
    write(pkgdir, "regtest_dup_b", "regtest-dup")
    with pytest.raises(ImportError) as err:
        discovery.discover(("regtest_dup_a", "regtest_dup_b"), builtins=False)
    msg = str(err.value)
    assert "duplicate method name 'regtest-dup'" in msg
    assert "regtest_dup_a.py:" in msg and "regtest_dup_b.py:" in msg


def test_entry_points_are_loaded_and_broken_ones_reported(pkgdir):
    write(pkgdir, "regtest_ep", "regtest-ep")
    dist = pkgdir / "regtest_ep_dist-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: regtest-ep-dist\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent("""
        [shapeuq.methods]
        good = regtest_ep
        bad = regtest_ep_missing_module
    """))
    found = discovery.discover(builtins=False)
    assert "regtest-ep" in METHODS and discovery.origin("methods", "regtest-ep") == "regtest_ep"
    bad = [k for k in found.failed_modules if "regtest_ep_missing_module" in k]
    assert bad and "entry point 'bad'" in bad[0]
