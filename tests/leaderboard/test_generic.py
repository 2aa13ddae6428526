"""The publisher is generic: what an experiment shows comes from its Presentation, so no string in
the publisher's code names an experiment or a method."""

import ast
from pathlib import Path

from shapeuq.core.registry import EXPERIMENTS, METHODS
from shapeuq.runners.discovery import discover

PUBLISHER = Path(__file__).resolve().parents[2] / "publisher"


def _strings(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}


def test_no_experiment_or_method_name_in_the_publisher():
    discover()
    names = set(EXPERIMENTS.names()) | set(METHODS.names())
    assert {"sparsity", "samplers", "nuts-numpyro", "spsr"} <= names  # the check has something to find
    bad = sorted(f"{p.name}: {s!r}" for p in PUBLISHER.glob("*.py") for s in _strings(p) & names)
    assert not bad, "experiment or method names in the publisher (declare them in the experiment's module):\n" + \
        "\n".join(bad)
