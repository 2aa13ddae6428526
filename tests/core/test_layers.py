"""The import direction of docs/design.md: core -> datasets -> methods -> metrics -> runners -> leaderboard.

Read from the source (every `import shapeuq.X` / `from shapeuq.X ...`, also inside functions), so a
backwards import fails here before it becomes an import cycle or drags torch into the metrics.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ORDER = ("core", "datasets", "methods", "metrics", "runners", "leaderboard")
#: Layers a layer must not import although they stand before it (CONTRIBUTING.md): the metrics
#: score any method through the Reconstruction type only.
FORBIDDEN = {"metrics": ("methods",)}
#: Known backwards imports, each with why it is allowed for now.
ALLOWED = {
    ("runners/cli.py", "leaderboard"): "the CLI's `publish` command; the CLI belongs at the top of the graph",
}


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
    return found


def _violations() -> list[str]:
    bad = []
    for layer in ORDER:
        for path in sorted((ROOT / layer).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for line, module in _imports(path):
                parts = module.split(".")
                if parts[0] != "shapeuq" or len(parts) < 2 or parts[1] not in ORDER:
                    continue
                target = parts[1]
                backwards = ORDER.index(target) > ORDER.index(layer)
                if (backwards or target in FORBIDDEN.get(layer, ())) and (rel, target) not in ALLOWED:
                    bad.append(f"{rel}:{line} imports {module} ({layer} must not import {target})")
    return bad


def test_import_direction():
    bad = _violations()
    assert not bad, "backwards imports:\n" + "\n".join(bad)


def test_allowed_exceptions_still_exist():
    """An exception that is no longer needed is removed from ALLOWED (so it cannot hide a new one)."""
    for rel, target in ALLOWED:
        modules = [m for _, m in _imports(ROOT / rel)]
        assert any(m.startswith(f"shapeuq.{target}") for m in modules), f"{rel} no longer imports {target}"


def test_core_imports_only_core():
    for path in sorted((ROOT / "core").rglob("*.py")):
        for line, module in _imports(path):
            assert not module.startswith("shapeuq.") or module.startswith("shapeuq.core"), \
                f"{path.name}:{line} imports {module}; core/ imports nothing else of shapeuq"
