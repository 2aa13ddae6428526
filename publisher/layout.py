"""How each experiment is shown (title, headline columns, ranking column, table notes: what its
registered `Presentation` declares) and the README's findings block.

Presentation only: the CSV files keep every column. An experiment that declares no title shows all
its columns except the 20 per-level coverages and is ranked by its first column.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from shapeuq.runners.experiments import CALIBRATION_NOTE, GEOMETRY_NOTE

CI_NOTE = "Cells: mean [95% percentile-bootstrap interval] over hearts and repetitions; n = cells with status ok."


@dataclass(frozen=True)
class Layout:
    title: str
    columns: tuple[str, ...]
    rank_by: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    summary: str = ""




def presentation(experiment: str):
    """The registered experiment's `Presentation` (built-in experiments are imported here; a plugin's
    are registered by its module, which the CLI imports with --plugin), or None if it is unknown."""
    import shapeuq.runners.experiments  # noqa: F401  (registers the built-in experiments)
    from shapeuq.core.registry import EXPERIMENTS

    return EXPERIMENTS.get(experiment).show if experiment in EXPERIMENTS.names() else None


def resolve(ref):
    """A presentation reference: a callable as it is, or "module:function" imported now."""
    if callable(ref):
        return ref
    import importlib

    module, _, name = str(ref).partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"presentation reference {ref!r} names no function ({exc}); "
                         "give a callable or 'package.module:function'") from None


def layout_for(experiment: str, columns: list[str]) -> Layout:
    """The layout the experiment declares (its `Presentation`), or a generic one over the columns it has."""
    show = presentation(experiment)
    if show is not None and show.title:
        return Layout(show.title, show.columns, show.rank_by or (show.columns[0] if show.columns else "runtime_s"),
                      show.notes, show.summary)
    shown = tuple(c for c in columns if not c.startswith("ac_q"))
    return Layout(experiment, shown, shown[0] if shown else "runtime_s", (CALIBRATION_NOTE, GEOMETRY_NOTE))


FINDINGS_BEGIN = "<!-- findings:begin (written by `shapeuq publish`; edits between the markers are overwritten) -->"
FINDINGS_END = "<!-- findings:end -->"


def findings_block(found: list, prov: dict, board_readme: Path, readme: Path) -> list[str]:
    """The lines between the markers: where the verdicts come from, then one line per finding."""
    link = os.path.relpath(board_readme, readme.parent).replace(os.sep, "/")
    head = (f"The paper's claims, checked on the published leaderboard ([{link}]({link}); suite "
            f"{prov['suite']}, {prov['cells']} cells, revision {prov['git_revision']}, {prov['date']}):")
    return [head, ""] + [f.markdown() for f in found] if found else [
        head, "", "- no experiment of this suite makes one of the paper's checked claims."]


def write_findings_block(readme: Path, found: list, prov: dict, board_readme: Path) -> Path:
    """Rewrite the block between FINDINGS_BEGIN and FINDINGS_END in `readme` (everything else stays)."""
    text = readme.read_text()
    begin = next((i for i, ln in enumerate(text.splitlines()) if ln.startswith(FINDINGS_BEGIN[:20])), None)
    end = next((i for i, ln in enumerate(text.splitlines()) if ln.strip() == FINDINGS_END), None)
    if begin is None or end is None or end < begin:
        raise ValueError(f"{readme} has no findings block; put the lines {FINDINGS_BEGIN!r} and {FINDINGS_END!r} "
                         "where the findings belong, or publish with --no-readme")
    lines = text.splitlines()
    new = lines[: begin] + [FINDINGS_BEGIN] + findings_block(found, prov, board_readme, readme) + lines[end:]
    readme.write_text("\n".join(new) + ("\n" if text.endswith("\n") else ""))
    return readme
