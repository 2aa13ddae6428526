"""The import direction of docs/design.md: core -> datasets -> methods -> metrics -> runners -> leaderboard,
with the command line (`shapeuq.cli`) above them all.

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


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            if node.module == "shapeuq":  # `from shapeuq import cli` imports shapeuq.cli
                found += [(node.lineno, f"shapeuq.{alias.name}") for alias in node.names]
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
                if backwards or target in FORBIDDEN.get(layer, ()):
                    bad.append(f"{rel}:{line} imports {module} ({layer} must not import {target})")
    return bad


def test_import_direction():
    bad = _violations()
    assert not bad, "backwards imports:\n" + "\n".join(bad)


def test_nothing_imports_the_cli():
    """The CLI is the top of the graph: only tests import `shapeuq.cli` (benchmarks and scripts run it)."""
    tops = [p for p in ROOT.iterdir() if p.name != "tests" and not p.name.startswith(".")]
    paths = [p for top in tops for p in ([top] if top.suffix == ".py" else sorted(top.rglob("*.py")))]
    assert ROOT / "runners" / "cell.py" in paths
    bad = [f"{path.relative_to(ROOT).as_posix()}:{line} imports {module}"
           for path in paths for line, module in _imports(path)
           if module == "shapeuq.cli" or module.startswith("shapeuq.cli.")]
    assert not bad, "only tests may import the CLI:\n" + "\n".join(bad)


def test_core_imports_only_core():
    for path in sorted((ROOT / "core").rglob("*.py")):
        for line, module in _imports(path):
            assert not module.startswith("shapeuq.") or module.startswith("shapeuq.core"), \
                f"{path.name}:{line} imports {module}; core/ imports nothing else of shapeuq"
