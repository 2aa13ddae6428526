"""The random streams' salts are named once (core/salts.py), distinct, and used by name."""

import re
from pathlib import Path

from shapeuq.core import salts

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ("core", "datasets", "methods", "metrics", "runners", "leaderboard")


def test_salts_are_distinct():
    assert len(set(salts.SALTS.values())) == len(salts.SALTS) >= 7


def test_no_literal_salt_in_a_seeded_stream():
    """`context.rng(<number>)` or `SeedSequence([seed, <number>, ...])` must name its salt."""
    literal = re.compile(r"\.rng\(\s*(0x[0-9a-fA-F]+|\d+)|SeedSequence\(\[[^\]]*?,\s*(0x[0-9a-fA-F]+|\d+)\s*[,\]]")
    found = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
             for layer in LAYERS for p in sorted((ROOT / layer).rglob("*.py"))
             for i, line in enumerate(p.read_text().splitlines(), 1) if literal.search(line)]
    assert not found, "name these salts in core/salts.py:\n" + "\n".join(found)
