"""The import direction of docs/design.md: core -> datasets -> methods -> metrics -> runners -> publisher
-> experiments, with the command line (`shapeuq.cli`) above them all.

Read from the source (every `import shapeuq.X` / `from shapeuq.X ...`, also inside functions, and
every string that names a shapeuq module), so a backwards import fails here before it becomes an
import cycle or drags torch into the metrics, and a dependency cannot hide in a "module:function"
string resolved at run time. The same imports make the module graph, which must hold no cycle.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ORDER = ("core", "datasets", "methods", "metrics", "runners", "publisher", "experiments")
#: Layers a layer must not import although they stand before it (CONTRIBUTING.md): the metrics
#: score any method through the Reconstruction type only.
FORBIDDEN = {"metrics": ("methods",)}
#: The one upward name: discovery imports every module of the experiments package (as it imports
#: entry points and --plugin modules), so that a new experiment needs no edit of the runners.
DISCOVERY = ("runners/discovery.py", "shapeuq.experiments")
MODULE_NAME = re.compile(r"^shapeuq(\.[A-Za-z_]\w*)+$")
MODULE_FUNCTION = re.compile(r"^shapeuq(\.[A-Za-z_]\w*)+:[A-Za-z_]\w*$")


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


def _strings(path: Path) -> list[tuple[int, str]]:
    """String constants that name a shapeuq module, or a function as "module:function"."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return [(node.lineno, node.value) for node in ast.walk(tree) if isinstance(node, ast.Constant)
            and isinstance(node.value, str) and (MODULE_NAME.match(node.value) or MODULE_FUNCTION.match(node.value))]


def _backwards(layer: str, module: str) -> str | None:
    """The layer `module` belongs to when `layer` must not reach it, else None."""
    parts = module.partition(":")[0].split(".")
    if parts[0] != "shapeuq" or len(parts) < 2 or parts[1] not in ORDER:
        return None
    target = parts[1]
    if ORDER.index(target) > ORDER.index(layer) or target in FORBIDDEN.get(layer, ()):
        return target
    return None


def _sources() -> list[Path]:
    tops = [p for p in ROOT.iterdir() if p.name != "tests" and not p.name.startswith(".")]
    return [p for top in tops for p in ([top] if top.suffix == ".py" else sorted(top.rglob("*.py")))]


def _violations() -> list[str]:
    bad = []
    for layer in ORDER:
        for path in sorted((ROOT / layer).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for line, module in _imports(path):
                target = _backwards(layer, module)
                if target:
                    bad.append(f"{rel}:{line} imports {module} ({layer} must not import {target})")
            for line, text in _strings(path):
                target = _backwards(layer, text)
                if target and (rel, text) != DISCOVERY:
                    bad.append(f"{rel}:{line} names {text!r} ({layer} must not reach {target})")
    return bad


def test_import_direction():
    bad = _violations()
    assert not bad, "backwards imports:\n" + "\n".join(bad)


def test_no_module_function_strings():
    """Code names what it calls by reference: a "module:function" string hides a dependency from
    the direction check above and fails only when it is resolved."""
    bad = [f"{path.relative_to(ROOT).as_posix()}:{line} {text!r}"
           for path in _sources() for line, text in _strings(path) if MODULE_FUNCTION.match(text)]
    assert not bad, "import the function instead of naming it in a string:\n" + "\n".join(bad)


def test_the_checks_see_strings():
    """The string checks catch what they are for (a guard against a check that can never fail)."""
    assert _backwards("runners", "shapeuq.publisher.figures:calibration_curves") == "publisher"
    assert _backwards("publisher", "shapeuq.experiments.sparsity") == "experiments"
    assert _backwards("experiments", "shapeuq.publisher.figures:pyplot") is None
    assert MODULE_FUNCTION.match("shapeuq.experiments.noise:noise_finding")
    assert not MODULE_FUNCTION.match("shapeuq.experiments.noise") and MODULE_NAME.match("shapeuq.experiments.noise")


def test_nothing_imports_the_cli():
    """The CLI is the top of the graph: only tests import `shapeuq.cli` (benchmarks and scripts run it)."""
    paths = _sources()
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


def test_leaderboard_holds_no_code():
    """`leaderboard/` is what `shapeuq publish` writes; the code that writes it is `publisher/`."""
    code = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "leaderboard").rglob("*.py"))
    assert not code, f"code in the published folder: {', '.join(code)}; put it in publisher/ or experiments/"


def _module_name(path: Path) -> str:
    parts = ["shapeuq", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _module_imports(path: Path, modules: set[str], name: str | None = None) -> set[str]:
    """The shapeuq modules that `path` (module `name`) imports anywhere in it (function-level imports
    too; relative imports resolved; `from pkg import mod` counts as importing the module `pkg.mod`)."""
    name = name or _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:  # `import shapeuq.a.b.C`: the module part
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _path_in(graph: dict[str, set[str]], component: list[str]) -> str:
    """The shortest cycle through the component's first module, as `a -> b -> a` (breadth-first)."""
    start, members = component[0], set(component)
    previous = {start: ""}
    queue = [start]
    while queue:
        v = queue.pop(0)
        if start in graph[v]:
            path = [v]
            while path[-1] != start:
                path.append(previous[path[-1]])
            return " -> ".join([*reversed(path), start])
        for w in sorted(graph[v] & members):
            if w not in previous:
                previous[w] = v
                queue.append(w)
    return " -> ".join(component)


def import_graph() -> dict[str, set[str]]:
    paths = _sources()
    modules = {_module_name(p) for p in paths}
    return {_module_name(p): _module_imports(p, modules) for p in paths}


def test_no_import_cycles():
    """No two shapeuq modules import each other, directly or through others, counting imports inside
    functions: a cycle hidden in a function-level import still ties the two modules into one."""
    graph = import_graph()
    assert "shapeuq.metrics.convergence" in graph["shapeuq.metrics.sampling"]  # a function-level import, seen
    found = _cycles(graph)
    assert not found, "import cycles (break each: move what both sides use into a module of its own):\n" + \
        "\n".join(f"{_path_in(graph, c)} (the cycle's modules: {', '.join(c)})" for c in found)


def test_the_cycle_check_sees_function_level_imports(tmp_path):
    """A guard against a check that can never fail: a cycle through a function-level import is found."""
    graph = {"shapeuq.a": {"shapeuq.b"}, "shapeuq.b": {"shapeuq.c"}, "shapeuq.c": {"shapeuq.a"}, "shapeuq.d": set()}
    assert _cycles(graph) == [["shapeuq.a", "shapeuq.b", "shapeuq.c"]]
    assert _path_in(graph, ["shapeuq.a", "shapeuq.b", "shapeuq.c"]) == "shapeuq.a -> shapeuq.b -> shapeuq.c -> shapeuq.a"
    source = tmp_path / "m.py"
    modules = {"shapeuq.metrics", "shapeuq.metrics.sampling", "shapeuq.metrics.m", "shapeuq.metrics.grid"}
    source.write_text("def f():\n    from shapeuq.metrics.sampling import cost\n    from .grid import G\n"
                      "    from shapeuq.metrics import grid\n")
    assert _module_imports(source, modules, "shapeuq.metrics.m") == {"shapeuq.metrics.sampling", "shapeuq.metrics.grid"}
