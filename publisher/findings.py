"""The findings: claims checked on the published rows (computed, never assumed), and the README block.

Each experiment declares its checks in its `Presentation.findings`; a check returns a `Finding`:
the claim, whether our rows support it, and the numbers behind it (a check with too few cells says
so instead of guessing). `findings(rows)` collects the checks of the experiments that have rows and
gives no verdict from fewer than `MIN_HEARTS` hearts (a smoke run's one heart); `write_findings_block`
puts them into a README between two markers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

from shapeuq.metrics.convergence import is_unconverged
from shapeuq.publisher.layout import presentation


@dataclass(frozen=True)
class Finding:
    experiment: str
    claim: str
    verdict: str  # "agrees" | "partly agrees" | "disagrees" | "not enough cells" | "not enough hearts (n=k)"
    evidence: str

    def markdown(self) -> str:
        return f"- **{self.experiment}** — {self.claim}: **{self.verdict}**. {self.evidence}"


MIN_HEARTS = 3  # a verdict needs the ok cells of the declaring experiment on at least this many hearts
NO_VERDICT = ("not enough cells",)


def hearts_of(rows, experiment: str) -> list[str]:
    """The distinct hearts (shapes) of the experiment's `ok` rows, in row order."""
    return list(dict.fromkeys(r["shape"] for r in rows if r["experiment"] == experiment and r["status"] == "ok"))


def too_few_hearts(found: Finding, hearts: list[str]) -> Finding:
    """`found` without its verdict when it rests on fewer than MIN_HEARTS hearts: the verdict says
    how many there are, and the evidence keeps the numbers and what the check said of them."""
    if len(hearts) >= MIN_HEARTS or found.verdict in NO_VERDICT:
        return found
    return replace(found, verdict=f"not enough hearts (n={len(hearts)})",
                   evidence=(f"{len(hearts)} heart{'s' if len(hearts) != 1 else ''} ({', '.join(hearts) or 'none'}); "
                             f"a verdict needs {MIN_HEARTS}. On these rows alone the check reads "
                             f"'{found.verdict}': {found.evidence}"))


def findings(rows) -> list[Finding]:
    """The checks that the experiments with rows declare (their `Presentation.findings`), in row order.
    Unconverged MCMC cells (`metrics.convergence`) never enter a finding: the checks see the others.
    A check whose experiment has ok cells on fewer than MIN_HEARTS hearts gives no verdict."""
    rows = [r for r in rows if not is_unconverged(r.get("metrics") or {})]
    out = []
    for exp in dict.fromkeys(r["experiment"] for r in rows):
        show = presentation(exp)
        hearts = hearts_of(rows, exp)
        out += [too_few_hearts(check(rows), hearts) for check in (show.findings if show is not None else ())]
    return out


FINDINGS_BEGIN = "<!-- findings:begin (written by `shapeuq publish`; edits between the markers are overwritten) -->"
FINDINGS_END = "<!-- findings:end -->"


def findings_block(found: list, prov: dict, board_readme: Path, readme: Path) -> list[str]:
    """The lines between the markers: where the verdicts come from, then one line per finding."""
    link = os.path.relpath(board_readme, readme.parent).replace(os.sep, "/")
    head = (f"The paper's claims, checked on the published leaderboard ([{link}]({link}); suite "
            f"{prov['suite']}, {prov['cells']} cells, revision {prov['git_revision']}, "
            + (f"written by code sha256 {prov['code'][:12]}, " if prov.get("code") else "") + f"{prov['date']}):")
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
